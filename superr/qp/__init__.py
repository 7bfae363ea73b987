"""QP backends: persistent fast paths (``piqp``, ``proxsuite``) and every ``qpsolvers`` solver.

``make_backend("piqp")`` gives the persistent PIQP path (the default); ``"proxsuite"`` the
persistent ProxQP path; ``"osqp"`` the persistent OSQP path; ``"daqp"`` the scaled dense DAQP
path, ``"clarabel"`` Clarabel's own API; any other name in :func:`available_backends` goes through
``qpsolvers`` (``"qpsolvers:piqp"`` forces the generic path for a solver with a fast path).
"""

from __future__ import annotations

from ..exceptions import UnknownNameError
from .base import QPBackend, QPResult, StagedQP
from .structure import QPStructure

#: the backend used when none is named (``qp=`` of every solver, MPC, experiment and command)
DEFAULT_QP = "auto"

#: fast-path name -> (module, class, qpsolvers name of the same solver)
_FAST = {"piqp": ("piqp_fast", "PiqpBackend", "piqp"),
         "proxsuite": ("proxsuite_fast", "ProxsuiteBackend", "proxqp"),
         "osqp": ("osqp_fast", "OsqpBackend", "osqp"),
         "daqp": ("daqp_dense", "DaqpBackend", "daqp"),
         "clarabel": ("clarabel_direct", "ClarabelBackend", "clarabel")}


def qpsolvers_names() -> list[str]:
    import qpsolvers

    return sorted(qpsolvers.available_solvers)


#: superr's own backends: name -> (module, class)
_OWN = {"auto": ("auto", "AutoBackend"), "riccati": ("riccati", "RiccatiBackend")}


def available_backends() -> list[str]:
    """Names accepted by ``qp=``: superr's own (``auto``, ``riccati``), the fast paths, then
    every installed qpsolvers solver."""
    from ..kernels import numba_available

    names = qpsolvers_names()
    fast = [n for n, (_, _, solver) in _FAST.items() if solver in names]
    own = list(_OWN) if numba_available() else ["auto"]  # riccati is compiled with numba
    return own + fast + [n for n in names if n not in fast]


def _generic_names() -> list[str]:
    """``qpsolvers:NAME`` for each installed solver that also has a fast path."""
    names = qpsolvers_names()
    return [f"qpsolvers:{solver}" for _, _, solver in _FAST.values() if solver in names]


def make_backend(name, **options) -> QPBackend:
    """A backend object for ``name`` (or pass a :class:`QPBackend` instance through)."""
    if isinstance(name, QPBackend):
        return name
    if not isinstance(name, str):
        raise UnknownNameError("qp", repr(name), available_backends())
    if name in _OWN and name in available_backends():
        import importlib

        mod, cls = _OWN[name]
        return getattr(importlib.import_module(f"{__name__}.{mod}"), cls)(**options)
    generic = name.startswith("qpsolvers:")
    base = name.split(":", 1)[1] if generic else name
    if not generic and base in _FAST and base in available_backends():
        import importlib

        mod, cls, _ = _FAST[base]
        return getattr(importlib.import_module(f"{__name__}.{mod}"), cls)(**options)
    if base in qpsolvers_names():
        from .generic import QpsolversBackend

        return QpsolversBackend(base, **options)
    raise UnknownNameError("qp", name, available_backends() + _generic_names())


__all__ = ["DEFAULT_QP", "QPBackend", "QPResult", "QPStructure", "StagedQP", "available_backends",
           "make_backend"]
