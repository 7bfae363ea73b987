"""``auto``, the default backend: ``riccati``, then PIQP, then Clarabel, each only when the one
before gave up.

:class:`AutoBackend` runs :class:`~superr.qp.riccati.RiccatiBackend` on every stage-wise QP
(:class:`~superr.qp.stagewise.StageQP`) and keeps its answer when it solved or certified
infeasibility (a Farkas test on the diverging multipliers); a QP it stopped on (iteration
cap, lost factorisation) goes to the persistent PIQP path on its CSC rendering, as do CSC
matrices given directly. When PIQP does not solve it
either and Clarabel is installed (the ``solvers`` extra), Clarabel gets the QP last: on
synthetic ill-conditioned, badly scaled QPs (:mod:`superr.qp.hard`) it solves some that
both interior points before it give up on or wrongly call infeasible. The answer returned is
the last solver's, its words followed by the verdicts before it; PIQP's "infeasible" stands
when Clarabel does not solve the QP either. Clarabel's "solved" is checked on the QP itself
(:data:`LAST_TOL`): it stops on its own scaled problem's residuals, and an answer it calls
solved can violate a badly scaled row.

Without numba, and in a process that runs the NumPy reference while superr's kernels compile
in the background (the tiered start of :mod:`superr.kernels`), ``auto`` is PIQP, then
Clarabel: the Riccati interior point is a compiled kernel, left out rather than waited for.
"""

from __future__ import annotations

from .base import QPBackend, QPResult, kkt_residuals
from .riccati import RiccatiBackend

#: the largest constraint violation (relative to ``1 + |b_i|``, ``1 + |h_i|``) accepted from
#: Clarabel, the last resort (the survey of :mod:`superr.qp.hard` judges by the same)
LAST_TOL = 1e-5


def _clarabel_installed() -> bool:
    from importlib.util import find_spec

    return find_spec("clarabel") is not None


class AutoBackend(QPBackend):
    """``riccati`` where it applies, PIQP for every QP it did not solve, Clarabel (if
    installed) for every QP PIQP stopped on (the default backend; see the module docstring).
    Options are ``riccati``'s."""

    name = "auto"
    persistent = True

    def __init__(self, **options):
        super().__init__(**options)
        from ..kernels import in_background, numba_available
        from .piqp import PiqpBackend

        # without numba (a broken install), or while the kernels compile in the background
        # (superr.kernels: the tiered start), auto is PIQP (then Clarabel) alone
        compiled = numba_available() and not in_background()
        self.fast = RiccatiBackend(**options) if compiled else None
        self.fallback = PiqpBackend()
        self.last = None  # Clarabel, made at its first use
        self._has_last = _clarabel_installed()
        self._structure = None
        self.fallbacks = 0  # QPs riccati passed on
        self.last_resorts = 0  # QPs PIQP passed on to Clarabel

    def configure(self, structure):
        """Every solver learns the structure."""
        self._structure = structure
        if self.fast is not None:
            self.fast.configure(structure)
        self.fallback.configure(structure)
        if self.last is not None:
            self.last.configure(structure)

    def reset(self):
        """Every solver starts afresh."""
        if self.fast is not None:
            self.fast.reset()
        self.fallback.reset()
        if self.last is not None:
            self.last.reset()

    def stage(self, structure, lin, dx0, backoffs):
        """``riccati``'s load of the stage-wise QP (None without numba)."""
        return None if self.fast is None else self.fast.stage(structure, lin, dx0, backoffs)

    def solve_staged(self, staged, warm=None) -> QPResult:
        """``riccati`` on the stage-wise QP first; PIQP (then Clarabel) on its CSC rendering,
        made then, when that neither solved nor certified infeasibility."""
        if self.fast is None:
            return self.solve(*staged.matrices(), warm=warm)
        return self._or_fallback(self.fast.solve_staged(staged, warm), staged.matrices, warm)

    def solve(self, P, q, A, b, G, h, warm=None) -> QPResult:
        """CSC matrices (``riccati`` reads stage-wise QPs only): PIQP, then Clarabel when
        PIQP neither solved nor certified infeasibility."""
        return self._or_last(self.fallback.solve(P, q, A, b, G, h, warm),
                             lambda: (P, q, A, b, G, h))

    def _or_fallback(self, res, matrices, warm) -> QPResult:
        """``riccati``'s answer when it solved or certified infeasibility (a Farkas
        certificate), else PIQP's (or Clarabel's) on ``matrices()`` with every verdict in
        its words."""
        if res.ok or res.status == "infeasible":
            return res
        self.fallbacks += 1
        out = self.fallback.solve(*matrices(), warm=warm)
        out.info = f"{out.info or 'piqp: ' + out.status} (after {res.info})"
        out.solve_time += res.solve_time
        return self._or_last(out, matrices)

    def _or_last(self, res, matrices) -> QPResult:
        """PIQP's answer when it solved, else Clarabel's (when installed) with PIQP's words
        after its own; PIQP's infeasibility verdict stands unless Clarabel solved the QP."""
        if res.ok or not self._has_last:
            return res
        if self.last is None:
            from .clarabel import ClarabelBackend

            self.last = ClarabelBackend()
            if self._structure is not None:
                self.last.configure(self._structure)
        self.last_resorts += 1
        mats = matrices()
        out = self.last.solve(*mats)
        if out.ok:  # Clarabel's tolerances are its scaled problem's: checked on ours
            prim = kkt_residuals(*mats, out.x, out.y, out.z)[0]
            if not prim <= LAST_TOL:
                out = QPResult("failed", iterations=out.iterations, solve_time=out.solve_time,
                               info=f"{out.info}, but a constraint is off by {prim:.1e}")
        if res.status == "infeasible" and not out.ok:
            res.info = f"{res.info} (then {out.info})"
            res.solve_time += out.solve_time
            return res
        out.info = f"{out.info} (after {res.info})"
        out.solve_time += res.solve_time
        return out
