"""QP backends: superr's Riccati interior point, persistent paths, every ``qpsolvers`` solver.

Each backend module is named as the ``qp=`` name it serves: ``superr.qp.riccati``
(``"riccati"``), ``superr.qp.auto`` (``"auto"``, the default), ``superr.qp.piqp``,
``superr.qp.proxsuite``, ``superr.qp.osqp``, ``superr.qp.daqp``, ``superr.qp.clarabel``
(each a persistent path through the solver's own API) and ``superr.qp.qpsolvers`` (any
other installed solver by its qpsolvers name; ``"qpsolvers:piqp"`` forces that path for a
solver with its own module).
:func:`formulation` says which form of the QP each one reads (stage-wise, sparse CSC, or
condensed and dense).
"""

from __future__ import annotations

from ..exceptions import UnknownNameError
from .base import QPBackend, QPResult
from .stagewise import StageLayout, StageQP, StageRows
from .structure import QPStructure

#: the backend used when none is named (``qp=`` of every solver, MPC, experiment and command)
DEFAULT_QP = "auto"

#: a persistent path's name -> (module, class, qpsolvers name of the same solver, formulation)
_FAST = {"piqp": ("piqp", "PiqpBackend", "piqp", "sparse (CSC), interior point"),
         "proxsuite": ("proxsuite", "ProxsuiteBackend", "proxqp",
                       "sparse (CSC), proximal augmented Lagrangian"),
         "osqp": ("osqp", "OsqpBackend", "osqp", "sparse (CSC), ADMM"),
         "daqp": ("daqp", "DaqpBackend", "daqp", "condensed, dense (dual active set)"),
         "clarabel": ("clarabel", "ClarabelBackend", "clarabel", "sparse (CSC), interior point")}

#: superr's own backends: name -> (module, class, formulation)
_OWN = {"auto": ("auto", "AutoBackend",
                 "stage-wise, Riccati interior point (PIQP, then Clarabel, for the QPs it "
                 "leaves)"),
        "riccati": ("riccati", "RiccatiBackend", "stage-wise, Riccati interior point")}


def qpsolvers_names() -> list[str]:
    """The solvers qpsolvers finds installed, sorted."""
    import qpsolvers

    return sorted(qpsolvers.available_solvers)


def available_backends() -> list[str]:
    """Names accepted by ``qp=``: superr's own (``auto``, ``riccati``), the persistent
    paths, then every installed qpsolvers solver."""
    from ..kernels import numba_available

    names = qpsolvers_names()
    fast = [n for n, entry in _FAST.items() if entry[2] in names]
    own = list(_OWN) if numba_available() else ["auto"]  # riccati is compiled with numba
    return own + fast + [n for n in names if n not in fast]


def formulation(name: str) -> str:
    """The form of the QP that backend ``name`` (a ``qp=`` name) reads, e.g. ``"daqp"``:
    ``"condensed, dense (dual active set)"``."""
    if name in _OWN:
        return _OWN[name][2]
    if name in _FAST:
        return _FAST[name][3]
    base = name.split(":", 1)[1] if name.startswith("qpsolvers:") else name
    if base in qpsolvers_names():
        import qpsolvers

        kind = "sparse (CSC)" if base in qpsolvers.sparse_solvers else "dense"
        return f"{kind}, through qpsolvers"
    raise UnknownNameError("qp", name, available_backends() + _generic_names())


def _generic_names() -> list[str]:
    """``qpsolvers:NAME`` for each installed solver that also has a persistent path."""
    names = qpsolvers_names()
    return [f"qpsolvers:{entry[2]}" for entry in _FAST.values() if entry[2] in names]


def make_backend(name, **options) -> QPBackend:
    """A backend object for ``name`` (or pass a :class:`QPBackend` instance through)."""
    import importlib

    if isinstance(name, QPBackend):
        return name
    if not isinstance(name, str):
        raise UnknownNameError("qp", repr(name), available_backends())
    if name in _OWN and name in available_backends():
        mod, cls, _ = _OWN[name]
        return getattr(importlib.import_module(f"{__name__}.{mod}"), cls)(**options)
    generic = name.startswith("qpsolvers:")
    base = name.split(":", 1)[1] if generic else name
    if not generic and base in _FAST and base in available_backends():
        mod, cls = _FAST[base][:2]
        return getattr(importlib.import_module(f"{__name__}.{mod}"), cls)(**options)
    if base in qpsolvers_names():
        from .qpsolvers import QpsolversBackend

        return QpsolversBackend(base, **options)
    raise UnknownNameError("qp", name, available_backends() + _generic_names())


__all__ = ["DEFAULT_QP", "QPBackend", "QPResult", "QPStructure", "StageLayout", "StageQP",
           "StageRows", "available_backends", "formulation", "make_backend"]
