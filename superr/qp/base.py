"""QP backend interface: a persistent object set up once per problem and updated per solve.

``solve(P, q, A, b, G, h, warm)`` takes the problem's CSC matrices (``P`` upper triangle,
same pattern every call) and returns a :class:`QPResult`. A failed solve returns a result
whose ``status`` says why; the SQP decides what to do (an MPC never crashes on it).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np


@dataclass
class QPResult:
    """A backend's answer. ``x`` primal, ``y`` equality duals, ``z`` inequality duals (≥ 0)."""

    status: str                 # "solved", "infeasible", "max_iter", "failed"
    x: np.ndarray | None = None
    y: np.ndarray | None = None
    z: np.ndarray | None = None
    iterations: int = 0
    solve_time: float = 0.0
    info: str = ""

    @property
    def ok(self) -> bool:
        return self.status == "solved" and self.x is not None and bool(np.all(np.isfinite(self.x)))


class QPBackend(ABC):
    """A QP solver kept between solves. ``options`` pass through to the solver unchanged."""

    name: str = ""
    persistent: bool = False

    def __init__(self, **options):
        self.options = dict(options)

    @abstractmethod
    def solve(self, P, q, A, b, G, h, warm=None) -> QPResult:
        """Solve; ``warm`` is an optional previous :class:`QPResult` for warm starting."""

    def configure(self, structure) -> None:
        """Learn the QP's structure (a :class:`~superr.qp.QPStructure`) before the first
        solve; backends may pick solver settings from it. Default: nothing."""

    def reset(self) -> None:
        """Forget the persistent set-up (the next solve sets up again)."""

    def __repr__(self):
        return f"{type(self).__name__}({self.name!r})"


def full_symmetric(P_upper):
    """The symmetric matrix whose upper triangle is stored in ``P_upper``."""
    import scipy.sparse as sp

    return (P_upper + sp.triu(P_upper, 1).T).tocsc()
