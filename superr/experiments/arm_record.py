"""The arm trial's replay record (``superr arm --record``): what :mod:`superr.viz.arm_replay`
draws, one JSON file per trial at ``OUT/arm/METHOD/trial_NNNN.json``.

The record is :mod:`superr.viz.replay`'s format (``experiment``, ``method``, ``trial``,
``t``, ``x``, ``plans``, ``scene``) with ``"model": "panda"``: ``x`` (T, 14) are the true
joint states (q, v) every control step, ``x_est`` the filter's; every ``plan_every``-th
step the plan's joint states ``plans.xs`` (P, N+1, 14) and the world positions and
position covariances of the hand's and the payload's sphere centres along it
(``plans.hand``, ``plans.Sx_pos`` (P, N+1, 3, 3) [m²], ``plans.payload``,
``plans.Sx_payload``), ``J Σx Jᵀ`` with the frames' translation Jacobians and the plan's
state covariances ``Σx`` (zero for D-MPC). The scene holds the table's height, the
obstacle's true centres (T, 3) and the tracker's centre covariance (T, 3, 3).
"""

from __future__ import annotations

import json
import os

import numpy as np
import pinocchio as pin

from .arm_setup import HAND, PAYLOAD

__all__ = ["ArmRecorder", "write_record"]


class ArmRecorder:
    """Hook of the arm's ClosedLoop: the replay record (see the module docstring).

    Parameters
    ----------
    pin_model : the Panda's Pinocchio model (kinematics only are used).
    obstacle : the trial's :class:`~superr.experiments.arm_trial.ArmObstacle` (its tracker's
        covariance is recorded; the true centre comes from ``center(t)``).
    center : ``center(t) -> (3,)`` the true obstacle centre [m].
    plan_every : keep every ``plan_every``-th plan.
    """

    def __init__(self, pin_model, obstacle, center, plan_every=5):
        self.pm, self.d = pin_model, pin_model.createData()
        self.fids = [pin_model.getFrameId(f) for f in (HAND, PAYLOAD)]
        self.obstacle, self.center, self.plan_every = obstacle, center, int(plan_every)
        self.rec = {"t": [], "x": [], "x_est": [], "obstacle_centers": [], "obstacle_cov": [],
                    "plans": {"k": [], "xs": [], "hand": [], "Sx_pos": [], "payload": [],
                              "Sx_payload": []}}

    def frames(self, q, Sq=None):
        """World positions (2, 3) [m] of the hand's and payload's sphere centres at ``q``
        and, given the joint covariance ``Sq`` (7, 7), their covariances (2, 3, 3) [m²]."""
        pm, d = self.pm, self.d
        pin.computeJointJacobians(pm, d, q)
        pin.updateFramePlacements(pm, d)
        P = np.array([d.oMf[f].translation for f in self.fids])
        if Sq is None:
            return P, None
        S = []
        for f in self.fids:
            J = pin.getFrameJacobian(pm, d, f, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)[:3]
            S.append(J @ Sq @ J.T)
        return P, np.array(S)

    def step(self, loop, info) -> None:
        """Record one control instant (a ClosedLoop hook)."""
        rec, res = self.rec, info.result
        i = len(rec["t"])
        rec["t"].append(float(info.t))
        rec["x"].append(np.round(info.x_true, 6).tolist())
        rec["x_est"].append(np.round(info.estimate.x, 6).tolist())
        rec["obstacle_centers"].append(np.asarray(self.center(info.t), float).tolist())
        rec["obstacle_cov"].append(np.round(self.obstacle.tracker.position_cov, 10).tolist())
        if i % self.plan_every:
            return
        pl, nq = rec["plans"], self.pm.nq
        pl["k"].append(i)
        pl["xs"].append(np.round(res.xs, 5).tolist())
        hand, Sh, pay, Sp = [], [], [], []
        for k, x in enumerate(res.xs):
            Sq = (np.zeros((nq, nq)) if res.Sx is None
                  else np.asarray(res.Sx[k], float)[:nq, :nq])
            P, S = self.frames(np.asarray(x, float)[:nq], Sq)
            hand.append(P[0]), pay.append(P[1]), Sh.append(S[0]), Sp.append(S[1])
        pl["hand"].append(np.round(hand, 5).tolist())
        pl["payload"].append(np.round(pay, 5).tolist())
        pl["Sx_pos"].append(np.round(Sh, 10).tolist())
        pl["Sx_payload"].append(np.round(Sp, 10).tolist())


def write_record(recorder, spec, s, result, experiment="arm") -> str:
    """Write ``recorder``'s record of the trial ``spec`` (settings ``s``, outcome ``result``)
    to ``spec["out"]/experiment/METHOD/trial_NNNN.json``; its path."""
    rec = dict(recorder.rec)
    obstacle = {"radius": s["radius"], "shape": "sphere",
                "centers": rec.pop("obstacle_centers"), "cov": rec.pop("obstacle_cov")}
    rec.update(experiment=experiment, method=spec["method"], trial=spec["index"],
               model="panda", dt=s["control_dt"], delta=s["delta"],
               success=result["success"], outcome=result["outcome"],
               p_true=result["p_true"], settings={k: s[k] for k in (
                   "z_table", "r_hand", "r_payload", "start", "goal", "radius")},
               scene={"obstacles": [obstacle], "table": {"z": s["z_table"]},
                      "waypoints": [list(s["start"]), list(s["goal"])]})
    path = os.path.join(spec["out"], experiment, spec["method"],
                        f"trial_{spec['index']:04d}.json")
    os.makedirs(os.path.dirname(path), exist_ok=True)
    with open(path, "w") as f:
        json.dump(rec, f)
    return path
