"""griffe extension: superr's reStructuredText-flavoured numpydoc, as mkdocstrings renders it.

Three rewrites of every docstring of the loaded package: Sphinx roles become cross-references
(below); ``name : description`` items become numpydoc's ``name`` + description
(:func:`item_lines`); ``.. math::`` blocks and ``:math:`` roles become arithmatex maths
(:func:`math_blocks`).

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

            obj.docstring.value = math_blocks(item_lines(ROLE.sub(link, obj.docstring.value)))


def _walk(obj):
    yield obj
    for member in obj.members.values():
        if not member.is_alias:
            yield from _walk(member)


# -- numpydoc items written ``name : description`` on one line -----------------------------------
SECTIONS = {"parameters", "other parameters", "attributes", "returns", "yields", "receives",
            "raises", "warns"}
TUPLE = re.compile(r"^(?P<indent>[ \t]*)(?P<name>\([\w, ]+\)) : (?P<type>.+)$")
ITEM = re.compile(r"^(?P<indent>[ \t]*)(?P<name>\*{0,2}[A-Za-z_][\w, *]*?) : (?P<rest>.+)$")


def _is_description(text: str) -> bool:
    """Whether the text after ``name :`` is a sentence rather than a type: it ends as one,
    holds markup (code, a cross-reference) or runs to more than four words."""
    t = text.strip()
    return (t.endswith((".", ":", ";", ")")) and len(t.split()) > 1 or "`" in t or "[" in t
            and "][" in t or len(t.split()) > 4)


def item_lines(text: str) -> str:
    """numpydoc sections in the form the renderer reads: a ``name : description`` line
    becomes ``name`` + the indented description (the type then comes from the signature), so
    that the description lands in the table's description column, not in the monospace type
    column; a returned tuple ``(lo, hi) : type`` keeps its type and names its parts in the
    description; prose after a blank line at the items' indentation (not an item) is moved
    into a Notes section instead of being read as one more item."""
    lines = text.split("\n")
    out, section, indent = [], None, None
    for i, line in enumerate(lines):
        nxt = lines[i + 1] if i + 1 < len(lines) else ""
        head = line.strip().lower()
        if head and re.fullmatch(r"\s*-{3,}\s*", nxt):
            section, indent = (head if head in SECTIONS else None), None
            out.append(line)
            continue
        if re.fullmatch(r"\s*-{3,}\s*", line):  # a section's underline
            out.append(line)
            continue
        depth = len(line) - len(line.lstrip())
        if section and line.strip() and indent is not None and depth < indent:
            section = None  # dedented below the items: the section is over
        m = ITEM.match(line) if section else None
        if section and indent is not None and depth == indent and not m and out \
                and not out[-1].strip():
            out += [f"{line[:depth]}Notes", f"{line[:depth]}-----"]
            section = None
        elif m and (indent is None or len(m["indent"]) == indent):
            indent = len(m["indent"])
            if _is_description(m["rest"]):
                out += [f"{m['indent']}{m['name']}", f"{m['indent']}    {m['rest'].strip()}"]
                continue
        elif section and line.strip() and indent is None:
            indent = depth
            t = TUPLE.match(line)
            if t:
                out += [f"{t['indent']}{t['type']}", f"{t['indent']}    `{t['name']}`:"]
                continue
        out.append(line)
    return "\n".join(out)


# -- .. math:: blocks and :math: roles -> arithmatex (MathJax on the site) -----------------------
MATH_ROLE = re.compile(r":math:`([^`]+)`")


def math_blocks(text: str) -> str:
    """``.. math:: expr`` (on its line, or indented below it) becomes a ``$$ … $$`` block and
    ``:math:`expr``` an inline ``$expr$``: pymdownx.arithmatex hands both to MathJax."""
    lines = text.split("\n")
    out, i = [], 0
    while i < len(lines):
        line = lines[i]
        m = re.match(r"^(\s*)\.\. math::\s*(.*)$", line)
        if not m:
            out.append(MATH_ROLE.sub(lambda r: f"${r.group(1)}$", line))
            i += 1
            continue
        indent, body = m.group(1), [m.group(2)] if m.group(2).strip() else []
        i += 1
        while i < len(lines) and (not lines[i].strip() or
                                  len(lines[i]) - len(lines[i].lstrip()) > len(indent)):
            if lines[i].strip() or body:
                body.append(lines[i].strip())
            i += 1
        while body and not body[-1]:
            body.pop()
        out += [f"{indent}$$", *(f"{indent}{b}" for b in body), f"{indent}$$", ""]
    return "\n".join(out)
