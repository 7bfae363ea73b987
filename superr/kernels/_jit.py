"""``jit``: numba's ``njit`` for superr's kernels, cached once per machine.

What it adds to ``numba.njit(cache=True)``:

- **One specialisation per argument type.** numba types a constant passed from one kernel to
  another (``_v2(F, fm, 3)``, ``lyapunov(Fx, SQ, False, out)``) as a literal of that one
  value and compiles the callee again for each value; superr's dispatcher types it as the
  plain ``int64`` / ``bool`` (every kernel reads such arguments at run time anyway).
- **Inlining in numba's IR** for ``jit(inline=True)`` helpers (numba's ``inline="always"``,
  as before): the 16-wide loops of :mod:`superr.kernels._dense` are specialised to their
  callers' constant strides that way. (LLVM's ``alwaysinline``, numba's ``forceinline``,
  compiles the toy's kernels 1.5 times faster but made the Riccati interior point and the
  sensitivities 40-50 % slower per step: measured, not taken.)
- **LLVM's SLP vectoriser** for ``jit(slp=True)`` kernels only (numba switched it off for every
  function in 0.57 after miscompilations, numba PR #8852): the generated row products of
  :mod:`superr.kernels._rows` are written out for it, and run at half the time of the
  loop-vectorised form with it (the Riccati factorisation's two products on the racetrack's
  N 80 stages: 31 against 64 µs). It is on only while such a kernel compiles (under numba's
  compiler lock), so no other function, superr's or a user's, is compiled with it.
- **A content-addressed cache** in ``$SUPERR_KERNEL_CACHE`` or ``$XDG_CACHE_HOME/superr/numba``
  (default ``~/.cache``): one directory per kernel file, named by the hash of that file, of
  the kernel files it imports (a callee is compiled into its caller) and of this one, so a
  fresh clone, a new venv or a wheel install of the same kernels loads what another one
  compiled. When that directory is not writable, numba's own locations are tried
  (``__pycache__`` beside the source, numba's user-wide cache; ``NUMBA_CACHE_DIR`` when set
  takes precedence over all of these); where nothing is writable the kernels are compiled once
  per process, and :mod:`superr.kernels._notice` warns once.

The compile notice (one line on stderr while a cold cache compiles) is
:mod:`superr.kernels._notice`; ``python -m superr.kernels`` compiles everything ahead of time.
"""

from __future__ import annotations

import hashlib
import os
import re
import sys

import numba
from numba.core import config as nbconfig
from numba.core import types as nbtypes
from numba.core.compiler_lock import global_compiler_lock
from numba.core.registry import CPUDispatcher

from . import _notice

# fastmath stays off unless asked for: the kernels reproduce the NumPy reference to rounding;
# forceinline is set off on every kernel (numba would otherwise inherit it from the caller)
_OPTS = {"nogil": True, "error_model": "numpy", "boundscheck": False}
_HERE = os.path.dirname(os.path.abspath(__file__))
_DIGESTS: dict[str, str] = {}


def cache_root() -> str:
    """The directory superr's compiled kernels are cached in (see the module docstring)."""
    root = os.environ.get("SUPERR_KERNEL_CACHE")
    if not root:
        base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"),
                                                                  ".cache")
        root = os.path.join(base, "superr", "numba")
    return root


def _sources(py_file: str) -> list[str]:
    """A kernel file and the sibling kernel files it imports (``from .x import``), at any
    depth: numba compiles a called kernel into its caller's machine code, so a caller's
    cache is stale when a callee's file changes."""
    seen, todo = [], [os.path.abspath(py_file)]
    while todo:
        path = todo.pop()
        if path in seen or not os.path.isfile(path):
            continue
        seen.append(path)
        with open(path, encoding="utf-8") as f:
            for name in re.findall(r"^from \.(\w+) import", f.read(), re.MULTILINE):
                todo.append(os.path.join(os.path.dirname(path), f"{name}.py"))
    return seen


def _digest(py_file: str) -> str:
    """sha256 of a kernel file, of the kernel files it imports and of this file (the compile
    options), 20 hex digits."""
    if py_file not in _DIGESTS:
        h = hashlib.sha256()
        for path in sorted(set(_sources(py_file)) | {os.path.abspath(__file__)}):
            with open(path, "rb") as f:
                h.update(f.read())
        _DIGESTS[py_file] = h.hexdigest()[:20]
    return _DIGESTS[py_file]


def _register_locator() -> None:
    """Put a content-addressed locator for this package's kernels first in numba's list
    (numba's caching internals: skipped silently if they change)."""
    try:
        from numba.core import caching
        from numba.core import config as nb_config

        base_cls = caching._CacheLocator
        mixin = caching._SourceFileBackedLocatorMixin
        impl = caching.CacheImpl
    except (ImportError, AttributeError):
        return

    class SuperrKernelLocator(mixin, base_cls):
        """``<cache root>/<python>-<kernel file>-<digest>``: one directory per kernel
        source, whatever path the package is installed at; the digest is also the index's
        freshness stamp (not the file's modification time, which a clone changes)."""

        def __init__(self, py_func, py_file):
            self._py_file = py_file
            self._lineno = py_func.__code__.co_firstlineno
            tag = f"py{sys.version_info[0]}{sys.version_info[1]}"
            name = os.path.splitext(os.path.basename(py_file))[0]
            self._cache_path = os.path.join(cache_root(), f"{tag}-{name}-{_digest(py_file)}")

        def get_cache_path(self):
            return self._cache_path

        def get_source_stamp(self):
            return _digest(self._py_file)

        @classmethod
        def from_function(cls, py_func, py_file):
            if nb_config.CACHE_DIR or os.path.dirname(os.path.abspath(py_file)) != _HERE:
                return None  # NUMBA_CACHE_DIR set, or not one of superr's kernels
            return super().from_function(py_func, py_file)

    classes = impl._locator_classes
    if not any(c.__name__ == "SuperrKernelLocator" for c in classes):
        classes.insert(0, SuperrKernelLocator)


_register_locator()
_notice.listen()


class _Dispatcher(CPUDispatcher):
    """numba's CPU dispatcher, typing a call from another kernel by its arguments' plain
    types: ``Literal[int](3)`` is ``int64``, ``Literal[bool](False)`` is ``bool``."""

    def get_call_template(self, args, kws):
        args = tuple(nbtypes.unliteral(a) for a in args)
        kws = {k: nbtypes.unliteral(v) for k, v in kws.items()}
        return super().get_call_template(args, kws)


class _SLPDispatcher(_Dispatcher):
    """:class:`_Dispatcher` compiling with LLVM's SLP vectoriser on (``jit(slp=True)``)."""

    def compile(self, sig):
        with global_compiler_lock:  # (re-entrant: a callee compiled meanwhile is inside it)
            old = nbconfig.SLP_VECTORIZE
            nbconfig.SLP_VECTORIZE = 1
            try:
                return super().compile(sig)
            finally:
                nbconfig.SLP_VECTORIZE = old


def jit(fn=None, *, inline: bool = False, fastmath=False, slp: bool = False):
    """``numba.njit(fn, cache=True)`` through superr's dispatcher (see the module docstring).

    Parameters
    ----------
    fn : function, optional
        The kernel; without it, a decorator with these options.
    inline : bool
        Inline ``fn`` into its callers' numba IR (a small helper of hot loops).
    fastmath : bool or set of str
        numba's ``fastmath`` flags (off: the kernels reproduce the NumPy reference).
    slp : bool
        Compile ``fn`` with LLVM's SLP vectoriser (written-out rows; not with ``inline``,
        whose body is compiled with its caller).
    """
    if fn is None:
        return lambda f: jit(f, inline=inline, fastmath=fastmath, slp=slp)
    if numba.config.DISABLE_JIT:
        return fn
    opts = dict(_OPTS, nopython=True, forceinline=False, fastmath=fastmath)
    if inline:
        opts["inline"] = "always"
    if slp and inline:
        raise ValueError("jit: slp=True compiles a function of its own, not an inlined one")
    disp = (_SLPDispatcher if slp else _Dispatcher)(py_func=fn, locals={}, targetoptions=opts)
    try:
        disp.enable_caching()
    except RuntimeError:  # "cannot cache function ...: no locator available"
        _notice.cache_unwritable(cache_root())
    return disp
