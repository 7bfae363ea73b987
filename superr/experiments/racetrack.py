"""The racetrack (§VII-B1, Fig. 4): D-MPC vs PS-MPC vs SuperR-MPC, closed loop with a UKF
(and, beyond the paper, Adaptive-SuperR-MPC with a joint state–parameter UKF).

Setting (paper): 100 Hz control, N 20, Δt 0.025 s, δ 0.02, Table I weights, start
(0, 0, 1), waypoints (0, 2, 1), (2, 2, 1), (2, 0, 1) one per second, then back to the start;
cylindrical walls of radius 0.55 (inner) and 1.65 (outer) around the track centre (1, 1);
UKF with measurement noise 5e-3 I; Σp 5e-4 I not estimated; 10 parameter sets × 10 noise
seeds per method.

Choices (fixed for all methods): the waypoints lie on the circle of radius √2 about the
track centre, so the reference runs along that circle at constant angular speed (one
waypoint per second, clockwise), then holds the start position; reference velocities are
the circle's; walls act on the geometric centre; the run lasts 5 s. True parameters are
drawn from N(p̂, Σp) per parameter set (mass and CoM offset). See ``closed_loop.py``.
``settings={"closed_loop_sources": True}`` propagates SuperR-MPC's state-estimate and
process-noise sources through the feedback (default: the paper's open-loop model).
"""

from __future__ import annotations

import os

import numpy as np

from ..constraints import CylinderWall
from ..exceptions import InputError
from ..qp import DEFAULT_QP
from .campaign import run_campaign, trial_seeds
from .closed_loop import (
    ALL_METHODS,
    P_NOMINAL,
    hover_state,
    in_process,
    run_trial,
    uses_superr_sources,
)

PAPER = {"D-MPC": 0.52, "PS-MPC": 0.70, "SuperR-MPC": 0.93, "iteration_ms": 8.48,
         "sensitivity_ms": 4.21, "platform": "C++, Intel i7"}
CENTER = np.array([1.0, 1.0])
R_TRACK = np.sqrt(2.0)
SETTINGS = dict(N=20, dt=0.025, control_dt=0.01, delta=0.02, Sp=5e-4, T=5.0, lap=4.0,
                inner=0.55, outer=1.65, z=1.0, closed_loop_sources=False)
WAYPOINTS = [[0, 0, 1], [0, 2, 1], [2, 2, 1], [2, 0, 1], [0, 0, 1]]


def reference_state(t, s=SETTINGS):
    """Reference state at time ``t`` [s]: along the circle, then at rest at the start."""
    w = -2 * np.pi / s["lap"]                           # [rad/s] clockwise
    th0 = np.arctan2(-CENTER[1], -CENTER[0])            # start (0, 0)
    tt = min(max(t, 0.0), s["lap"])
    th = th0 + w * tt
    x = hover_state([CENTER[0] + R_TRACK * np.cos(th), CENTER[1] + R_TRACK * np.sin(th), s["z"]])
    if 0.0 <= t < s["lap"]:
        x[3:5] = R_TRACK * w * np.array([-np.sin(th), np.cos(th)])
    return x


def make_reference(N, dt, s=SETTINGS):
    """Reference callback ``ref(t)`` → (N+1, 13) states of :func:`reference_state` every ``dt``."""

    def ref(t):
        return np.stack([reference_state(t + k * dt, s) for k in range(N + 1)])
    return ref


def walls(s=SETTINGS):
    """The track's inner and outer cylindrical walls about ``CENTER`` (radii from ``s``)."""
    return [CylinderWall(CENTER, s["inner"], side="outside", name="inner_wall"),
            CylinderWall(CENTER, s["outer"], side="inside", name="outer_wall")]


def trial(spec: dict, hooks=()) -> dict:
    """Campaign trial: one method, one parameter set, one noise seed; ``hooks`` are
    :class:`~superr.sim.ClosedLoop` hooks (in-process runs only)."""
    s = {**SETTINGS, **spec.get("settings", {})}
    prng = np.random.default_rng(spec["param_seed"])
    p_true = prng.multivariate_normal(P_NOMINAL, s["Sp"] * np.eye(4))
    nominal = bool(spec.get("nominal"))
    if nominal:  # the bold run of Fig. 4: perfect model, (almost) no measurement noise
        p_true = P_NOMINAL.copy()
    rng = np.random.default_rng(spec["noise_seed"])
    x0 = hover_state([0.0, 0.0, s["z"]])
    ws = walls(s)

    def keepout(x, t):
        d = np.linalg.norm(x[:2] - CENTER)
        return "wall" if (d < s["inner"] or d > s["outer"]) else None

    scene = {"walls": [{"center": CENTER.tolist(), "radius": s["inner"], "side": "outside",
                        "height": 2.0},
                       {"center": CENTER.tolist(), "radius": s["outer"], "side": "inside",
                        "height": 2.0}],
             "obstacles": [], "robot_radius": 0.35, "waypoints": WAYPOINTS}
    extra = (extra_sources(spec.get("sources", ())) if uses_superr_sources(spec["method"])
             else ())
    out = run_trial(method=spec["method"], reference=make_reference(s["N"], s["dt"], s),
                    keepout=keepout, scene=scene, T=s["T"], N=s["N"], dt=s["dt"],
                    control_dt=s["control_dt"], delta=s["delta"], Sp=s["Sp"] * np.eye(4),
                    p_true=p_true, x0=x0, rng=rng, qp=spec.get("qp", DEFAULT_QP), constraints=ws,
                    record=bool(spec.get("out")), extra_sources=extra,
                    meas_cov=1e-10 if nominal else 5e-3, hooks=hooks,
                    closed_loop_sources=bool(s["closed_loop_sources"]))
    out["p_true"] = p_true.tolist()
    if spec.get("out"):
        import json

        rec = out.pop("record")
        rec.update(experiment="racetrack", trial=spec["index"], success=out["success"],
                   outcome=out["outcome"], nominal=nominal)
        name = "nominal" if nominal else f"trial_{spec['index']:04d}"
        path = os.path.join(spec["out"], "racetrack", spec["method"], f"{name}.json")
        os.makedirs(os.path.dirname(path), exist_ok=True)
        with open(path, "w") as f:
            json.dump(rec, f)
        out["record_path"] = path
    return out


def extra_sources(names):
    """Instances of registered sources from ``NAME`` or ``NAME:ARG`` strings (``--source``):
    ``cls(float(ARG))`` or ``cls()``; added to SuperR-MPC's (and Adaptive-SuperR-MPC's)
    list."""
    from ..uncertainty import get_source

    out = []
    for item in names:
        name, _, arg = str(item).partition(":")
        cls = get_source(name)
        try:
            out.append(cls(float(arg)) if arg else cls())
        except Exception as exc:  # noqa: BLE001 - a plugin's constructor is user code
            raise InputError("source", f"NAME or NAME:NUMBER that {name} accepts ({exc!r})",
                             repr(item)) from None
    return out


def specs(trials=100, seed=0, methods=ALL_METHODS, qp=DEFAULT_QP, out=None, settings=None,
          sources=()):
    """10 parameter sets × 10 noise seeds (``trials`` split as evenly as possible).

    Parameter seeds and noise seeds come from the two children of
    ``np.random.SeedSequence(seed)``: no seed of one stream is ever one of the other's
    (whatever the base seeds of two campaigns)."""
    n_par = max(1, min(10, int(round(np.sqrt(trials)))))
    n_noise = int(np.ceil(trials / n_par))
    param_seq, noise_seq = np.random.SeedSequence(seed).spawn(2)  # disjoint streams
    pseeds = trial_seeds(param_seq, n_par)
    nseeds = trial_seeds(noise_seq, n_par * n_noise)
    out_specs = []
    for m in methods:
        for i in range(trials):
            a, b = divmod(i, n_noise)
            out_specs.append({"key": f"{m}/{i}", "method": m, "index": i, "param_set": a,
                              "param_seed": pseeds[a], "noise_seed": nseeds[a * n_noise + b],
                              "qp": qp, "out": out, "settings": settings or {},
                              "sources": list(sources)})
        if out:  # one run under perfect estimation per method, for the figure only
            out_specs.append({"key": f"{m}/nominal", "method": m, "index": -1, "nominal": True,
                              "param_set": None, "param_seed": 0, "noise_seed": 0, "qp": qp,
                              "out": out, "settings": settings or {},
                              "sources": list(sources)})
    return out_specs


def run(trials=100, seed=0, workers=None, qp=DEFAULT_QP, progress=True, out=None,
        results_path=None, methods=ALL_METHODS, settings=None, scheduler=None, sources=(),
        hooks=()):
    """Run the campaign; returns the campaign records (``{"key", "spec", "result"}``).

    ``hooks`` (:class:`~superr.sim.ClosedLoop` hooks, e.g. the live viewer) run every
    trial in this process (``workers`` None or 1, no ``scheduler``)."""
    extra_sources(sources)  # fail fast on an unknown name, before any worker starts
    fn, workers = in_process(trial, hooks, workers, scheduler)
    return run_campaign(fn, specs(trials, seed, methods, qp, out, settings, sources),
                        results_path, workers=workers, progress=progress, desc="racetrack",
                        scheduler=scheduler)
