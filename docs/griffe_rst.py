"""griffe extension: Sphinx roles in superr's docstrings become mkdocs cross-references.

superr's numpy-style docstrings use Sphinx roles (``:class:`~superr.exceptions.InputError```,
``:meth:`create_data```, ``:mod:`.campaign```). Once the package is loaded, each role whose
target resolves to a public object with documentation becomes an autorefs link
``[`InputError`][superr.exceptions.InputError]`` (``~`` shows the last name only); any other
role becomes inline code. A link that resolves here but not on the site is a warning, so
``mkdocs build --strict`` still fails on a broken reference.
"""

from __future__ import annotations

import re

import griffe

ROLE = re.compile(r":(?:py:)?(?:class|func|meth|mod|attr|exc|data|obj|const):`(~?)([^`]+)`")


def _lookup(collection, path: str):
    try:
        return collection.get_member(path)
    except (KeyError, ValueError, AttributeError):
        return None


def _documented(obj) -> bool:
    try:
        target = obj.final_target if obj.is_alias else obj
    except griffe.AliasResolutionError:
        return False
    return target.is_module or target.is_class or bool(target.docstring)


def _resolve(obj, target: str, collection) -> str | None:
    """The path ``target`` names as seen from ``obj`` (class, module, package, superr)."""
    name = target.lstrip(".")
    scopes = []
    node = obj
    while node is not None:
        scopes.append(node.path)
        node = node.parent
    candidates = [name] if name.startswith("superr") else [f"{s}.{name}" for s in scopes]
    for path in candidates:
        if any(part.startswith("_") for part in path.split(".")):
            continue
        found = _lookup(collection, path)
        if found is not None and _documented(found):
            return path
    return None


class RstRoles(griffe.Extension):
    """Rewrite the Sphinx roles of every docstring of the loaded package."""

    def on_package(self, *, pkg, loader, **kwargs) -> None:
        collection = loader.modules_collection
        for obj in _walk(pkg):
            if obj.docstring is None:
                continue

            def link(m, obj=obj):
                tilde, target = m.groups()
                target = target.strip()
                shown = target.rsplit(".", 1)[-1] if tilde else target.lstrip(".")
                path = _resolve(obj, target.rstrip("()"), collection)
                return f"[`{shown}`][{path}]" if path else f"`{shown}`"

            obj.docstring.value = ROLE.sub(link, obj.docstring.value)


def _walk(obj):
    yield obj
    for member in obj.members.values():
        if not member.is_alias:
            yield from _walk(member)
