"""A small named-plugin registry with lazily read entry points (xarray-backend style).

Entry points of the group are read on the first lookup, never at ``import superr``. A plugin
that fails to load warns (:class:`superr.warnings.PluginWarning`) and is skipped; two
different objects under one name are a :class:`superr.exceptions.RegistryError`; an unknown
name raises :class:`superr.exceptions.UnknownNameError` listing what is available.
"""

from __future__ import annotations

import warnings
from importlib import metadata

from .exceptions import RegistryError, UnknownNameError
from .warnings import PluginWarning


class Registry:
    """Names to objects, filled by code and, lazily, by an entry-point group."""

    def __init__(self, kind: str, group: str | None = None):
        self.kind = kind
        self.group = group
        self._items: dict[str, object] = {}
        self._origin: dict[str, str] = {}
        self._entry_points_loaded = group is None

    def register(self, name: str, obj, *, origin: str = "code", replace: bool = False):
        """Register ``obj`` under ``name`` (an identifier) and return ``obj``.

        Registering a different object under a taken name raises :class:`RegistryError`
        unless ``replace=True``; ``origin`` is recorded for error messages.
        """
        if not isinstance(name, str) or not name.isidentifier():
            raise RegistryError(f"{self.kind} name must be an identifier, got {name!r}")
        old = self._items.get(name)
        if old is not None and old is not obj and not replace:
            raise RegistryError(
                f"{self.kind} {name!r} is already registered (by {self._origin[name]}); "
                "pass replace=True to override it"
            )
        self._items[name] = obj
        self._origin[name] = origin
        return obj

    def unregister(self, name: str) -> None:
        """Remove ``name`` (no error if it is not registered)."""
        self._items.pop(name, None)
        self._origin.pop(name, None)

    def _load_entry_points(self) -> None:
        if self._entry_points_loaded:
            return
        self._entry_points_loaded = True
        for ep in metadata.entry_points(group=self.group):
            try:
                obj = ep.load()
            except Exception as exc:  # a broken plugin must not break superr
                warnings.warn(
                    f"skipping {self.kind} plugin {ep.name!r} ({ep.value}): {exc!r}",
                    PluginWarning,
                    stacklevel=3,
                )
                continue
            dist = getattr(ep, "dist", None)
            origin = f"entry point {ep.value}" + (f" of {dist.name}" if dist else "")
            existing = self._items.get(ep.name)
            if existing is obj:
                continue
            if existing is not None:
                raise RegistryError(
                    f"{self.kind} {ep.name!r} from {origin} clashes with the one "
                    f"registered by {self._origin[ep.name]}"
                )
            self.register(ep.name, obj, origin=origin)

    def get(self, name: str, argument: str = "name"):
        """The object registered under ``name``.

        An unknown name raises :class:`UnknownNameError` naming ``argument`` and listing the
        registered names.
        """
        self._load_entry_points()
        try:
            return self._items[name]
        except (KeyError, TypeError):
            raise UnknownNameError(argument, name, self._items) from None

    def names(self) -> list[str]:
        """Every registered name, sorted (entry points included)."""
        self._load_entry_points()
        return sorted(self._items)

    def origin(self, name: str) -> str:
        """Where ``name`` came from: its ``origin`` (``"code"`` by default) or its entry point."""
        self.get(name)
        return self._origin[name]

    def __contains__(self, name) -> bool:
        self._load_entry_points()
        return name in self._items
