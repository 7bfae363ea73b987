"""A small named-plugin registry with lazily read entry points (xarray-backend style).

Entry points of the group are read on the first lookup, never at ``import superr``. Each
bad entry point warns once (:class:`superr.warnings.PluginWarning`, naming the plugin, its
distribution and why) and is skipped, and every other one still loads: a name that is no
identifier, a name taken by another object (built in or an earlier plugin), a module that
raises anything at import (``sys.exit`` included), or an object the registry's ``check``
refuses (for the uncertainty sources: anything but a concrete
:class:`~superr.uncertainty.UncertaintySource` subclass). Registering two different objects
under one name *in code* is a :class:`superr.exceptions.RegistryError`; an unknown name
raises :class:`superr.exceptions.UnknownNameError` listing what is available.
"""

from __future__ import annotations

import warnings
from importlib import metadata

from .exceptions import RegistryError, UnknownNameError
from .warnings import PluginWarning


class Registry:
    """Names to objects, filled by code and, lazily, by an entry-point group.

    Parameters
    ----------
    kind : what the objects are, for messages (``"uncertainty source"``).
    group : the entry-point group read on the first lookup (None: none).
    check : ``check(obj) -> None or str``: why ``obj`` (an entry point's object) cannot be
        registered, or None if it can (None: accept anything).
    """

    def __init__(self, kind: str, group: str | None = None, check=None):
        self.kind = kind
        self.group = group
        self.check = check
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
            dist = getattr(ep, "dist", None)
            origin = f"entry point {ep.value}" + (f" of {dist.name}" if dist else "")
            why, obj = self._refuse(ep)
            if why is not None:
                warnings.warn(f"skipping {self.kind} plugin {ep.name!r} ({origin}): {why}",
                              PluginWarning, stacklevel=3)
                continue
            if self._items.get(ep.name) is not obj:
                self.register(ep.name, obj, origin=origin)

    def _refuse(self, ep):
        """``(why, None)`` if entry point ``ep`` cannot be registered, else ``(None, obj)``."""
        name = ep.name
        if not (isinstance(name, str) and name.isidentifier()):
            return "its name is not an identifier", None
        try:
            obj = ep.load()
        except (Exception, SystemExit) as exc:  # a broken plugin must not break superr
            kind = "called sys.exit" if isinstance(exc, SystemExit) else "raised"
            return f"loading it {kind}: {exc!r}", None
        existing = self._items.get(name)
        if existing is not None and existing is not obj:
            return (f"the name is taken by {self._origin[name]} (rename the entry point or "
                    "uninstall one of them)"), None
        try:
            why = self.check(obj) if self.check is not None else None
        except Exception as exc:  # noqa: BLE001 - e.g. an object whose repr raises
            why = f"checking it raised {exc!r}"
        return (why, None) if why is not None else (None, obj)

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
