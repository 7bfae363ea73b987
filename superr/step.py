"""What one MPC step returns (:class:`StepResult`) and the checks of its inputs.

The checks of :mod:`superr.mpc`'s step contract that need no MPC: the hard input bounds a
command must respect, the step's time, the plausibility gate on an estimate (norms beyond
:data:`IMPLAUSIBLE` ``× (1 + s)`` of the last plan's scale ``s``), and where an exception
from a step's maths came from.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .exceptions import InputError

#: an estimate's entry, standard deviation or time jump beyond this factor of the last plan's
#: scale is implausible (see the step contract in :mod:`superr.mpc`)
IMPLAUSIBLE = 1e6


def hard_input_bounds(problem):
    """``(lower, upper)`` (nu,) the commands must respect: the model's ``u_min``/``u_max``
    (if it has them) intersected with every input-bounds constraint acting at knot 0; or
    ``(None, None)`` when nothing bounds the inputs."""
    nu = problem.model.nu
    lo, hi = np.full(nu, -np.inf), np.full(nu, np.inf)
    m = problem.model
    if getattr(m, "u_min", None) is not None and getattr(m, "u_max", None) is not None:
        lo, hi = np.maximum(lo, m.u_min), np.minimum(hi, m.u_max)
    for c, d in zip(problem.constraints, problem.constraint_data, strict=True):
        if hasattr(c, "limits") and c.uses_input and 0 in d.knots:
            a, b = c.limits(nu)
            lo, hi = np.maximum(lo, a), np.minimum(hi, b)
    if not (np.any(np.isfinite(lo)) or np.any(np.isfinite(hi))):
        return None, None
    return lo, hi  # an unbounded side stays ±inf


def check_time(t, last, horizon: float = np.inf):
    """A finite time [s], not before ``last`` nor more than :data:`IMPLAUSIBLE` ``horizon``
    [s] after it."""
    try:
        t = float(t)
    except (TypeError, ValueError):
        raise InputError("t", "a finite time [s]", repr(t)) from None
    if not np.isfinite(t):
        raise InputError("t", "a finite time [s]", repr(t))
    if last is not None and t < last - 1e-9:
        raise InputError("t", f"a time not before the last step's t={last:.6g} s", repr(t))
    if last is not None and t - last > IMPLAUSIBLE * horizon:
        raise InputError("t", f"a time within {IMPLAUSIBLE:.0e} horizons ({horizon:g} s) of "
                         f"the last step's t={last:.6g} s", repr(t))
    return t


def gate(x0, x_pred: list, p, vx: float, vp: float, scale) -> bool:
    """The step contract's plausibility gate: whether ``x0`` is far from the warm start's
    first knot ``x_pred`` (a list: ``‖x0 − x_pred‖ > 1 + s``); raises for an implausible
    estimate (``‖x0‖`` or the largest standard deviation ``√vx`` beyond
    :data:`IMPLAUSIBLE` ``(1 + s)``, and ``p``'s the same against the last parameters'
    norm). ``scale`` is ``(s, s_p)``; the norms are Euclidean (``math.dist`` on lists: the
    gate costs a step nothing measurable).
    """
    s, sp = scale
    lim = 1.0 + s
    x = x0.tolist()
    far = not math.dist(x, x_pred) <= lim  # (NaN: far)
    if far and math.hypot(*x) > IMPLAUSIBLE * lim:  # ‖x0‖ ≤ ‖x0 − x_pred‖ + ‖x_pred‖
        raise _implausible("estimate.x", x0, s, "the norm of the last plan's state for now")
    if vx > IMPLAUSIBLE * lim * IMPLAUSIBLE * lim:  # (a product: inf, never OverflowError)
        raise _too_wide("estimate.Sx", vx, s, "the norm of the last plan's state for now")
    lim = IMPLAUSIBLE * (1.0 + sp)
    if p is not None and math.hypot(*p.tolist()) > lim:
        raise _implausible("estimate.p", p, sp, "the last parameters' norm")
    if vp > lim * lim:
        raise _too_wide("estimate.Sp", vp, sp, "the last parameters' norm")
    return far


def _implausible(name: str, value: np.ndarray, scale: float, what: str) -> InputError:
    i = int(np.argmax(np.abs(value)))
    return InputError(name, f"a plausible value: a norm within {IMPLAUSIBLE:.0e} × (1 + "
                      f"{scale:.3g}, {what})", f"norm {float(np.linalg.norm(value)):.3g} "
                      f"({float(value.flat[i]):.3g} at entry {i})")


def _too_wide(name: str, v: float, scale: float, what: str) -> InputError:
    return InputError(name, f"standard deviations within {IMPLAUSIBLE:.0e} × (1 + {scale:.3g}, "
                      f"{what})", f"a variance of {v:.3g}")


def cause(exc: BaseException) -> str:
    """Where in superr (or the user's code) ``exc`` was raised, and what it says."""
    tb, where = exc.__traceback__, "?"
    while tb is not None:
        code = tb.tb_frame.f_code
        where = f"{tb.tb_frame.f_globals.get('__name__', '?')}.{code.co_name}"
        tb = tb.tb_next
    return f"{type(exc).__name__} in {where}: {exc}"


def blame(exc, solver, xs, us, p) -> str:
    """Why the estimate is to blame for ``exc``, raised by a step at the fresh warm start
    ``(xs, us)`` (None: there is none), or "" (then the error, e.g. a source's own, names
    its cause): its rollout is not finite, or the linearisation of the fresh plan or its
    feedback gains are not, or its sensitivities overflow (``Ψ_k`` of eq. 14 grows as
    ``max|F|^k``: beyond 10¹⁵⁰ at the horizon, the covariances, its squares, leave double
    precision). Made only when a step failed."""
    if isinstance(exc, InputError) and exc.argument == "xs/us":  # the fresh rollout
        return "one whose rollout (the fresh solve's start) is not finite"
    if xs is None:
        return ""
    what, N = "", solver.problem.N
    try:
        lin = solver.linearize(xs, us, p)
        big = max(float(np.abs(F).max(initial=0.0)) for F in (lin.Fx, lin.Fu, lin.Fp))
        if not big < math.inf:
            what = "linearisation is not finite"
        elif N * math.log10(max(big, 1.0)) > 150.0:
            what = f"sensitivities overflow (|F| up to {big:.3g}, {N} knots)"
        elif solver.feedback and not np.isfinite(solver.gains(lin, None,
                                                              solver.structure)).all():
            what = "feedback gains are not finite"
    except Exception:
        what = "linearisation raises"
    return f"one at which the fresh plan's {what} ({cause(exc)})" if what else ""


#: step statuses: what the command came from
STATUSES = ("converged", "rti", "soft", "soft_inputs", "shifted", "projected")


@dataclass
class StepResult:
    """What one MPC step did. ``u`` is the command.

    ``status`` is

    - ``"rti"``: the step's ``sqp_iter`` real-time SQP iteration(s) ran, every QP solved, no
      slack used (the normal case);
    - ``"converged"``: the SQP converged within ``sqp_iter`` iterations;
    - ``"soft"``: the exact-penalty QP had to relax state constraints (slack > 0);
    - ``"soft_inputs"``: input back-offs were given up too (never the input limits);
    - ``"shifted"``: no QP had a solution; the shifted previous plan was used;
    - ``"projected"``: the command (from any of the above, see ``plan_status``) left the hard
      input bounds and was projected onto them.

    ``plan_status`` is the status before projection; ``qp_status`` the first QP's own status
    and ``qp_reason`` its backend's words (a backend that raised: the exception);
    ``backoffs`` one array per constraint.
    """

    u: np.ndarray
    status: str
    qp_status: str
    iterations: int
    xs: np.ndarray
    us: np.ndarray
    Sx: np.ndarray | None
    Su: np.ndarray | None
    backoffs: list
    timings: dict = field(default_factory=dict)
    plan_status: str = ""
    _qp: object = field(default=None, repr=False)  # the first QP's result (its words, lazily)

    def __array__(self, dtype=None, copy=None):
        """The command: ``u = mpc.step(estimate)`` can be sent as it is (``np.asarray``)."""
        return np.array(self.u, dtype=dtype, copy=True)

    @property
    def qp_reason(self) -> str:
        """The first QP's backend's words (a backend that raised: the exception), made when
        asked (formatting them every step would cost a step's time)."""
        return "" if self._qp is None else (getattr(self._qp, "info", "") or "")

    @property
    def fallback(self) -> bool:
        """No QP of this step had a solution: the shifted previous plan was used."""
        return (self.plan_status or self.status) == "shifted"

    @property
    def relaxed(self) -> bool:
        """The step's QP needed slack (back-offs or state constraints given up somewhere)."""
        return (self.plan_status or self.status) in ("soft", "soft_inputs")

    @property
    def projected(self) -> bool:
        """The command was projected onto the hard input bounds."""
        return self.status == "projected"
