"""Checks for extension authors: an action model's analytic Jacobians against finite differences.

:func:`check_derivatives` evaluates ``calc_diff`` at one ``(x, u, p)`` and compares
``data.Fx`` (ndx × ndx, tangent space), ``data.Fu`` and ``data.Fp`` with central differences
of ``calc`` on the model's manifold (:class:`~superr.actions.ActionModelNumDiff`:
``x ⊕ ε e_i`` through ``state.integrate``, results compared by ``state.difference``). It
also checks that ``calc_diff`` fills the same ``xnext`` as ``calc``. The answer is a
:class:`DerivativeReport` that prints as a small table; ``raise_on_failure=True`` raises
:class:`DerivativeCheckError` (a :class:`superr.SuperrError`) carrying it.

An entry passes when ``|analytic − numeric| ≤ atol + rtol·|numeric|`` (``numpy.allclose``).
Finite differences of step ``ε`` are accurate to about ``ε²`` (truncation) plus
``1e-16 / ε`` (round-off) relative to the model's scale: the defaults suit smooth models in
SI units; loosen ``atol`` for models with large state values.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .actions.base import ActionModelAbstract
from .actions.numdiff import ActionModelNumDiff
from .exceptions import InputError, SuperrError
from .validation import as_vector

__all__ = ["BlockError", "DerivativeCheckError", "DerivativeReport", "check_derivatives"]

BLOCKS = ("Fx", "Fu", "Fp")


@dataclass(frozen=True)
class BlockError:
    """How far one Jacobian block is from its finite-difference twin.

    Attributes
    ----------
    name : ``"Fx"``, ``"Fu"`` or ``"Fp"`` (or ``"xnext"`` for the value check).
    shape : the block's shape, e.g. ``(ndx, nu)``.
    max_abs : largest ``|analytic − numeric|`` over the block (inf if not finite).
    max_rel : largest ``|analytic − numeric| / |numeric|`` over entries with
        ``|numeric| > atol`` (0 if there are none).
    worst : ``(row, column)`` of the entry furthest outside the tolerance, relative to it,
        or None for an empty block.
    analytic, numeric : the two values at ``worst``.
    ok : every entry within ``atol + rtol·|numeric|``.
    """

    name: str
    shape: tuple[int, ...]
    max_abs: float
    max_rel: float
    worst: tuple[int, int] | None
    analytic: float
    numeric: float
    ok: bool


class DerivativeCheckError(SuperrError):
    """A model's analytic Jacobians disagree with finite differences; ``.report`` says where."""

    def __init__(self, report: DerivativeReport):
        self.report = report
        bad = ", ".join(b.name for b in report.blocks if not b.ok)
        super().__init__(f"{report.model}: derivatives disagree with finite differences "
                         f"in {bad}\n{report}")


@dataclass(frozen=True)
class DerivativeReport:
    """Result of :func:`check_derivatives`: one :class:`BlockError` per checked block.

    ``report.ok`` is True when every block passes; ``report["Fu"]`` is one block. Printing
    the report gives one line per block (shape, max errors, worst entry).
    """

    model: str
    blocks: tuple[BlockError, ...]
    eps: float
    rtol: float
    atol: float

    @property
    def ok(self) -> bool:
        """True when every block is within tolerance."""
        return all(b.ok for b in self.blocks)

    @property
    def failed(self) -> tuple[str, ...]:
        """Names of the blocks that fail."""
        return tuple(b.name for b in self.blocks if not b.ok)

    def __getitem__(self, name: str) -> BlockError:
        """The block called ``name`` (``"xnext"``, ``"Fx"``, ``"Fu"``, ``"Fp"``)."""
        for b in self.blocks:
            if b.name == name:
                return b
        raise KeyError(name)

    def __bool__(self) -> bool:
        """``report.ok``."""
        return self.ok

    def __str__(self) -> str:
        """A header line, then one line per block: shape, max errors, worst entry."""
        head = (f"check_derivatives({self.model}): {'ok' if self.ok else 'FAILED'} "
                f"(eps {self.eps:g}, rtol {self.rtol:g}, atol {self.atol:g})")
        rows = [head, f"  {'block':6s}{'shape':10s}{'max abs':>10s}{'max rel':>10s}  "
                      f"{'worst (row, col)':18s}{'analytic':>12s}{'numeric':>12s}"]
        for b in self.blocks:
            where = "-" if b.worst is None else f"({b.worst[0]}, {b.worst[1]})"
            rows.append(f"  {b.name:6s}{str(b.shape):10s}{b.max_abs:10.2e}{b.max_rel:10.2e}  "
                        f"{where:18s}{b.analytic:12.5g}{b.numeric:12.5g}"
                        f"{'' if b.ok else '  <- FAIL'}")
        return "\n".join(rows)


def _compare(name, analytic, numeric, rtol, atol) -> BlockError:
    a = np.atleast_2d(np.asarray(analytic, float))
    n = np.atleast_2d(np.asarray(numeric, float))
    shape = tuple(np.shape(analytic))
    if a.size == 0:
        return BlockError(name, shape, 0.0, 0.0, None, 0.0, 0.0, True)
    err = np.abs(a - n)
    err = np.where(np.isfinite(err), err, np.inf)
    ratio = err / (atol + rtol * np.abs(n))
    big = np.abs(n) > atol
    i, j = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
    worst = (int(i), int(j)) if len(shape) == 2 else (int(j), 0)
    return BlockError(
        name=name, shape=shape, max_abs=float(err.max()),
        max_rel=float((err[big] / np.abs(n[big])).max()) if big.any() else 0.0,
        worst=worst, analytic=float(a[i, j]), numeric=float(n[i, j]),
        ok=bool(ratio.max() <= 1.0))


def _tolerance(name, value) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise InputError(name, "a positive float", repr(value)) from None
    if not (v > 0 and np.isfinite(v)):
        raise InputError(name, "a positive float", repr(value))
    return v


def check_derivatives(model: ActionModelAbstract, x, u, p=None, *, eps: float = 1e-6,
                      rtol: float = 1e-5, atol: float = 1e-7,
                      raise_on_failure: bool = False) -> DerivativeReport:
    """Compare ``model.calc_diff``'s Jacobians with central finite differences of ``calc``.

    .. math::
        F_x e_i \\approx \\frac{(f(x \\oplus \\varepsilon e_i) \\ominus f(x))
        - (f(x \\oplus (-\\varepsilon e_i)) \\ominus f(x))}{2 \\varepsilon}

    and likewise for ``u`` and ``p`` (steps ``ε·max(1, |u_i|)``, ``ε·max(1, |p_i|)``).

    Parameters
    ----------
    model : an :class:`~superr.actions.ActionModelAbstract` (e.g. an integrated
        differential model); it is not changed.
    x : (nx,) state (on the manifold, e.g. a unit quaternion).
    u : (nu,) input.
    p : (npar,) parameters; None means ``model.p_nominal``.
    eps : finite-difference step (tangent space, scaled by ``max(1, |·|)`` for u and p).
    rtol, atol : an entry passes when ``|analytic − numeric| ≤ atol + rtol·|numeric|``.
    raise_on_failure : raise :class:`DerivativeCheckError` instead of returning a failed
        report.

    Returns
    -------
    DerivativeReport
        Blocks ``xnext`` (``calc_diff``'s ``xnext`` against ``calc``'s, as a tangent
        difference), ``Fx`` (ndx, ndx), ``Fu`` (ndx, nu), ``Fp`` (ndx, npar).

    Raises
    ------
    InputError / ShapeError
        A wrongly shaped or non-finite ``x``, ``u``, ``p``, a non-positive tolerance, or a
        ``model`` that is not an action model (the message names the argument).
    DerivativeCheckError
        With ``raise_on_failure=True``, when a block fails.
    """
    if not isinstance(model, ActionModelAbstract):
        raise InputError("model", "an ActionModelAbstract (e.g. IntegratedActionModelRK4"
                         "(differential, dt))", type(model).__name__)
    x = as_vector("x", x, model.nx)
    u = as_vector("u", u, model.nu)
    p = model.p_nominal if p is None else as_vector("p", p, model.npar)
    eps, rtol, atol = (_tolerance(n, v) for n, v in (("eps", eps), ("rtol", rtol),
                                                     ("atol", atol)))
    x, u, p = x.copy(), u.copy(), p.copy()  # a model that writes into its inputs hurts no one
    exact, value = model.create_data(), model.create_data()
    model.calc_diff(exact, x.copy(), u.copy(), p.copy())
    model.calc(value, x.copy(), u.copy(), p.copy())
    num = ActionModelNumDiff(model, h=eps)
    numeric = num.create_data()
    num.calc_diff(numeric, x, u, p)
    dx = np.asarray(model.state.difference(value.xnext, exact.xnext), float)
    blocks = [_compare("xnext", dx, np.zeros_like(dx), rtol, atol)]
    blocks += [_compare(name, getattr(exact, name), getattr(numeric, name), rtol, atol)
               for name in BLOCKS]
    report = DerivativeReport(type(model).__name__, tuple(blocks), eps, rtol, atol)
    if raise_on_failure and not report.ok:
        raise DerivativeCheckError(report)
    return report
