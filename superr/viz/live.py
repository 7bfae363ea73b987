"""``--viz``: watch closed-loop trials live in meshcat (server on 127.0.0.1 only).

:func:`make_live_hook` returns a hook for :func:`superr.experiments.closed_loop.set_live_hook`:
at each trial's start it draws the walls and waypoints, then every ``every`` MPC steps the
robot, its executed path, the plan with its chance-constraint ellipsoids and every uncertain
obstacle at its predicted position. A viewer error disables the viewer, never the loop.
"""

from __future__ import annotations

import numpy as np

from .meshcat import LiveViewer, MeshcatScene


def make_live_hook(every: int = 5, scene: MeshcatScene | None = None):
    """``(hook, scene)``: install ``hook`` with ``set_live_hook`` and open ``scene.url()``."""
    scene = scene or MeshcatScene()
    state = {"viewer": None}

    def hook(event, **info):
        mpc = info["mpc"]
        if event == "start":
            sc = info.get("scene") or {}
            if sc.get("walls"):
                scene.add_walls(sc["walls"])
            if sc.get("waypoints"):
                scene.add_waypoints(sc["waypoints"])
            state["viewer"] = LiveViewer(scene, every=every, delta=mpc.delta)
            state["obstacles"] = [c for c in mpc.problem.constraints
                                  if getattr(c, "ne", 0) and c.name.startswith("obstacle")]
            return
        res, obs = info["res"], []
        for c in state["obstacles"]:
            ctr = np.asarray(c.centers(np.array([0])))[0]
            z = info["x"][2]
            obs.append({"center": np.r_[ctr, z][:3], "radius": c.radius})
        Sx = None if res.Sx is None else res.Sx[:, :3, :3]
        state["viewer"].update(info["x"], res.xs, Sx, obs)

    hook.state = state  # the viewer, for inspection
    return hook, scene
