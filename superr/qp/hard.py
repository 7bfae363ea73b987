"""Synthetic hard stage-wise QPs, and how each backend fares on them (not timed).

:func:`hard_qp` draws one multiple-shooting QP of the shape the solver writes
(:class:`~superr.qp.QPStructure`: per knot a Hessian block, dynamics ``[F_x F_u]`` with
gaps, input boxes ``lb ≤ u ≤ ub`` and state half-spaces, optionally with the ℓ1 slacks of
``soft="state"``), made hard in one of four ways:

- ``"ill"``: Hessians with eigenvalues spread over 6 to 10 decades;
- ``"scaled"``: inputs in units 1e-3 … 1e3 of the states' (rotor speeds in rpm) and
  inequality rows scaled by 1e-3 … 1e3;
- ``"equal"``: some inputs pinned, ``lb = ub``, at some knots;
- ``"mixed"``: all three at once;

with stable (spectral radius 0.5-0.99) or unstable (1.05-1.5) dynamics. Each QP is
feasible by construction: the constraints hold, with random margins (some zero), along a
rollout of inputs inside the boxes. :func:`survey` counts, per backend, the QPs it solved,
the ones it did not and the ones it called solved with a worse objective or a violated
constraint than the best answer (``wrong``). Run ``python -m superr.qp.hard --help``.
"""

from __future__ import annotations

import argparse
from types import SimpleNamespace

import numpy as np

from .base import kkt_residuals
from .stagewise import StageQP
from .structure import QPStructure

KINDS = ("ill", "scaled", "equal", "mixed")


def _spd(rng, n, decades):
    """A random SPD matrix with eigenvalues log-uniform over ``decades``."""
    U = np.linalg.qr(rng.standard_normal((n, n)))[0]
    ev = 10.0 ** rng.uniform(-decades, 0.0, n)
    ev[rng.integers(n)] = 1.0
    M = (U * ev) @ U.T
    return 0.5 * (M + M.T)


def _dynamics(rng, n, unstable):
    """``F_x`` with a spectral radius in (0.5, 0.99) or (1.05, 1.5)."""
    A = rng.standard_normal((n, n))
    rho = rng.uniform(1.05, 1.5) if unstable else rng.uniform(0.5, 0.99)
    return A * (rho / max(np.abs(np.linalg.eigvals(A))))


def _problem(N, nx, nu, mx):
    """The duck-typed problem a :class:`QPStructure` reads: input boxes, state rows."""
    box = SimpleNamespace(uses_input=True)
    half = SimpleNamespace(uses_input=False)
    dbox = SimpleNamespace(knots=np.arange(N), nrows=2 * nu, support=np.zeros(0, dtype=int))
    dhalf = SimpleNamespace(knots=np.arange(1, N + 1), nrows=mx, support=np.arange(nx))
    return SimpleNamespace(model=SimpleNamespace(ndx=nx, nu=nu), N=N, constraints=[box, half],
                           constraint_data=[dbox, dhalf])


def hard_qp(rng: np.random.Generator, kind: str = "mixed", unstable: bool = False,
            soft: bool = False):
    """One hard QP: ``(structure, StageQP)`` (see the module docstring).

    Parameters
    ----------
    rng : the generator every draw comes from.
    kind : one of :data:`KINDS`.
    unstable : dynamics with a spectral radius above 1.
    soft : the state rows get the ℓ1 slacks of ``QPStructure(soft="state")``.
    """
    N, nx, nu, mx = int(rng.integers(8, 25)), int(rng.integers(3, 9)), int(rng.integers(1, 5)), 2
    ill, scaled, equal = kind in ("ill", "mixed"), kind in ("scaled", "mixed"), \
        kind in ("equal", "mixed")
    dec = rng.uniform(6.0, 10.0) if ill else 1.0
    su = 10.0 ** rng.uniform(-3.0, 3.0, nu) if scaled else np.ones(nu)  # input units
    Fx = np.stack([_dynamics(rng, nx, unstable) for _ in range(N)])
    Fu = rng.standard_normal((N, nx, nu)) * 0.5 / su
    Hxx = np.stack([_spd(rng, nx, dec) for _ in range(N + 1)])
    Hxx[-1] *= 10.0
    Huu = np.stack([_spd(rng, nu, dec) * 0.1 for _ in range(N)]) * np.outer(su, su)
    ub = rng.uniform(0.5, 2.0, (N, nu)) * su
    lb = -rng.uniform(0.5, 2.0, (N, nu)) * su
    u = rng.uniform(lb, ub)
    if equal:  # pinned inputs: lb = ub at a quarter of the (knot, input) pairs
        pin = rng.random((N, nu)) < 0.25
        lb[pin] = ub[pin] = u[pin]
    gaps = rng.standard_normal((N, nx)) * 0.1
    xs = [rng.standard_normal(nx)]
    for k in range(N):
        xs.append(Fx[k] @ xs[k] + Fu[k] @ u[k] + gaps[k])
    xs = np.array(xs)
    Gx = rng.standard_normal((N, mx, nx))
    if scaled:
        Gx *= 10.0 ** rng.uniform(-3.0, 3.0, (N, mx, 1))
    margin = np.where(rng.random((N, mx)) < 0.3, 0.0, rng.uniform(0.0, 1.0, (N, mx)))
    hx = np.einsum("kij,kj->ki", Gx, xs[1:]) + margin * np.abs(Gx).sum(axis=2)
    eye = np.eye(nu)
    box = SimpleNamespace(g=-np.hstack([ub, -lb]), Gx=np.zeros((N, 2 * nu, nx)),
                          Gu=np.ascontiguousarray(np.broadcast_to(np.vstack([eye, -eye]),
                                                                  (N, 2 * nu, nu))))
    half = SimpleNamespace(g=-hx, Gx=Gx, Gu=None)
    # a cost that pulls away from the feasible rollout (so constraints are active)
    gx = rng.standard_normal((N + 1, nx)) * 3.0
    gu = rng.standard_normal((N, nu)) * 3.0 * su
    lin = SimpleNamespace(Hxx=Hxx, Huu=Huu, Fx=Fx, Fu=Fu, gx=gx, gu=gu, gaps=gaps,
                          cons=[box, half])
    st = QPStructure(_problem(N, nx, nu, mx), soft="state" if soft else False)
    backoffs = [np.zeros((N, 2 * nu)), np.zeros((N, mx))]
    return st, StageQP(st, lin, xs[0], backoffs)


def sample(seed: int, count: int, unstable: bool):
    """``count`` hard QPs from ``np.random.default_rng(seed)``: the kinds in turn, every
    other one soft."""
    rng = np.random.default_rng(seed)
    return [hard_qp(rng, KINDS[i % len(KINDS)], unstable, soft=bool((i // len(KINDS)) % 2))
            for i in range(count)]


def objective(P, q, x) -> float:
    """``½ xᵀPx + qᵀx`` with ``P`` stored as its upper triangle."""
    return float(0.5 * x @ (P @ x + P.T @ x - P.diagonal() * x) + q @ x)


def judge(mats, results, tol=1e-5):
    """Per backend ``"solved"``, ``"failed"`` (any other verdict) or ``"wrong"``: solved with
    a constraint violated by more than ``tol`` (relative, :func:`kkt_residuals`) or an
    objective more than ``tol`` (relative to ``1 + |f|``) above the best solved answer."""
    P, q, A, b, G, h = mats
    best, verdict, f = np.inf, {}, {}
    for name, res in results.items():
        if not res.ok:
            verdict[name] = "failed"
            continue
        prim = kkt_residuals(P, q, A, b, G, h, res.x, res.y, res.z)[0]
        f[name] = objective(P, q, res.x)
        verdict[name] = "solved" if prim <= tol else "wrong"
        if prim <= tol:
            best = min(best, f[name])
    for name, fv in f.items():
        if verdict[name] == "solved" and fv - best > tol * (1.0 + abs(best)):
            verdict[name] = "wrong"
    return verdict


def survey(qps, backends=("riccati", "auto", "piqp", "clarabel")):
    """Counts ``{backend: {"solved": n, "failed": n, "wrong": n}}`` over ``qps``, and the
    per-QP verdicts (each backend made once per QP, configured with its structure)."""
    from . import available_backends, make_backend

    names = [b for b in backends if b in available_backends()]
    counts = {b: {"solved": 0, "failed": 0, "wrong": 0} for b in names}
    rows = []
    for st, qp in qps:
        results = {}
        for name in names:
            be = make_backend(name)
            be.configure(st)
            results[name] = be.solve_staged(qp)
        mats = qp.matrices()
        v = judge(mats, results)
        rows.append((v, results))
        for name in names:
            counts[name][v[name]] += 1
    return counts, rows


def main(argv=None) -> None:
    """Print the survey's counts for stable and unstable samples."""
    ap = argparse.ArgumentParser(prog="python -m superr.qp.hard", description=__doc__.split(
        "\n")[0])
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--count", type=int, default=156, help="QPs per dynamics kind")
    args = ap.parse_args(argv)
    for unstable in (False, True):
        counts, _ = survey(sample(args.seed + unstable, args.count, unstable))
        label = "unstable" if unstable else "stable"
        for name, c in counts.items():
            print(f"{label:8s} {name:9s} solved {c['solved']:4d}  failed {c['failed']:4d}  "
                  f"wrong {c['wrong']:4d}  of {args.count}")


if __name__ == "__main__":
    main()
