"""Quickstart: the paper's 2-D toy (§VII-A) built with superr's public API, D-TO vs SuperR-TO.

A point with uncertain input matrix (eq. 28) goes from (0, 0.1) to (1, 0.1) inside the
corridor 0 ≤ y ≤ 0.2, past a circular obstacle at (0.5, 0.2) of radius 0.175, with |u| ≤ 6.
D-TO ignores the uncertainty; SuperR-TO propagates three sources (initial state, parameters,
process noise) and tightens every constraint to a risk δ = 0.1. A short Monte Carlo run
(open-loop rollouts with sampled x0, p and noise) shows what the back-offs buy.

Run ``python examples/toy_quickstart.py`` (``--fast``: fewer rollouts).
"""

from __future__ import annotations

import argparse

import numpy as np

import superr
from superr.actions import LinearToyModel
from superr.constraints import HalfSpace, InputBounds, SphereObstacle
from superr.costs import QuadraticCost
from superr.uncertainty import Parameters, ProcessNoise, StateEstimate

X0, TARGET = np.array([0.0, 0.1]), np.array([1.0, 0.1])    # [m]
OBSTACLE, RADIUS = np.array([0.5, 0.2]), 0.175              # [m]
SX0, SP, SQ = 2e-5, 2e-3, 2e-6                              # covariances (times I)


def build(qp="piqp"):
    model = LinearToyModel(dt=0.01)                                   # [s]
    constraints = [HalfSpace([[0, 1], [0, -1]], [0.2, 0.0], name="corridor"),   # 0 ≤ y ≤ 0.2
                   SphereObstacle(OBSTACLE, RADIUS, name="obstacle"),
                   InputBounds(-6.0, 6.0, name="inputs")]                       # [m/s]
    cost = QuadraticCost(R=5e-3, QT=500.0, x_ref=TARGET)
    problem = superr.ShootingProblem(model, N=20, cost=cost, constraints=constraints)
    sources = [StateEstimate(SX0), Parameters(SP), ProcessNoise(SQ)]
    return problem, superr.Solver(problem, qp=qp), sources


def success_rate(problem, us, n, rng):
    """Fraction of ``n`` perturbed open-loop rollouts that stay feasible at every knot."""
    model, ok = problem.model, 0
    for _ in range(n):
        x = rng.multivariate_normal(X0, SX0 * np.eye(2))
        p = rng.multivariate_normal(model.p_nominal, SP * np.eye(2))
        xs = [x]
        for u in us:
            x = model.step(x, u, p) + rng.multivariate_normal(np.zeros(2), SQ * np.eye(2))
            xs.append(x)
        xs = np.array(xs)
        inside = np.all((xs[:, 1] >= 0.0) & (xs[:, 1] <= 0.2))
        ok += inside and np.min(np.linalg.norm(xs - OBSTACLE, axis=1)) >= RADIUS
    return ok / n


def main(fast=False, qp="piqp", seed=0):
    problem, solver, sources = build(qp)
    det = solver.solve(X0)                                                   # D-TO
    rob = solver.solve(X0, sources=sources, delta=0.1, xs=det.xs, us=det.us)  # SuperR-TO
    n = 200 if fast else 1000
    out = {}
    for label, plan in (("D-TO", det), ("SuperR-TO", rob)):
        rate = success_rate(problem, plan.us, n, np.random.default_rng(seed))
        out[label] = dict(status=plan.status, cost=plan.cost, iterations=plan.iterations,
                          success=rate, plan=plan)
        print(f"{label:10s} delta {plan.delta:4.2f}  status {plan.status:8s} "
              f"iterations {plan.iterations:2d}  cost {plan.cost:8.4f}  "
              f"success {100 * rate:5.1f}% of {n}")
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--fast", action="store_true", help="200 rollouts instead of 1000")
    ap.add_argument("--qp", default="piqp", help="QP backend (see `superr backends`)")
    a = ap.parse_args()
    main(fast=a.fast, qp=a.qp)
