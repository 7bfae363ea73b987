"""``--viz``: watch closed-loop trials live in meshcat (server on 127.0.0.1 only).

:class:`LiveHook` is a :class:`superr.sim.ClosedLoop` hook: at each loop's start it draws
the scene's walls and waypoints (``loop.scene``), then every ``every`` MPC steps the robot
(placed by the problem's model, ``model.pose(x)``), its executed path, the plan with its
chance-constraint ellipsoids and every uncertain obstacle at the centre the plan predicted
for it (``problem.predicted_centers``). Drawing goes through
:class:`superr.viz.meshcat.LiveViewer`. A viewer error disables the viewer (warned once),
never the loop: unlike other hooks, this one swallows its own exceptions.

>>> hook = LiveHook(every=5)            # doctest: +SKIP
>>> print(hook.scene.url())             # doctest: +SKIP
>>> racetrack.run(trials=2, workers=1, hooks=[hook])   # doctest: +SKIP
"""

from __future__ import annotations

import inspect
import warnings

import numpy as np

from ..warnings import SuperrWarning
from .meshcat import LiveViewer, MeshcatScene


def _is_obstacle(c) -> bool:
    return bool(getattr(c, "ne", 0)) and str(getattr(c, "name", "")).startswith("obstacle")


class LiveHook:
    """Draw a :class:`~superr.sim.ClosedLoop` into a meshcat scene.

    Parameters
    ----------
    every : draw on every ``every``-th step only (≥ 1).
    scene : the :class:`~superr.viz.meshcat.MeshcatScene` to draw into (None: start one;
        open ``hook.scene.url()``).

    Attributes
    ----------
    viewer : the :class:`~superr.viz.meshcat.LiveViewer` of the current loop (None before
        the first ``start``); ``failed`` : a viewer error disabled drawing.
    """

    def __init__(self, every: int = 5, scene: MeshcatScene | None = None):
        self.every = int(every)
        self.scene = scene if scene is not None else MeshcatScene()
        self.viewer = None
        self.failed = False
        self._obstacles = []

    def start(self, loop) -> None:
        """A new loop: its walls and waypoints, a fresh viewer for its model."""
        try:
            sc = getattr(loop, "scene", None) or {}
            if sc.get("walls"):
                self.scene.add_walls(sc["walls"])
            if sc.get("waypoints"):
                self.scene.add_waypoints(sc["waypoints"])
            mpc = loop.mpc
            kw = {"every": self.every, "delta": mpc.delta}
            if "model" in inspect.signature(LiveViewer).parameters:
                kw["model"] = mpc.problem.model
            self.viewer = LiveViewer(self.scene, **kw)
            self._obstacles = [c for c in mpc.problem.constraints if _is_obstacle(c)]
        except Exception as exc:  # noqa: BLE001 - a viewer must never stop the loop
            self._fail(exc)

    def step(self, loop, info) -> None:
        """Hand the step to the viewer (it draws every ``every``-th call)."""
        v = self.viewer
        if v is None or self.failed or v.failed:
            return
        try:
            if v.calls % v.every:  # not drawn: only count the call
                v.update(info.x_true)
                return
            res = info.result
            Sx = None if res.Sx is None else res.Sx[:, :3, :3]
            v.update(info.x_true, res.xs, Sx, self.obstacles(loop, info.x_true))
        except Exception as exc:  # noqa: BLE001 - a viewer must never stop the loop
            self._fail(exc)

    def obstacles(self, loop, x) -> list:
        """The uncertain obstacles at the centres the plan predicted for its first knot,
        drawn at the robot's height when they are 2-D (cylinders)."""
        out = []
        for c in self._obstacles:
            ctr = np.asarray(loop.mpc.problem.predicted_centers(c))[0]
            out.append({"center": np.r_[ctr, x[2]][:3], "radius": c.radius})
        return out

    def _fail(self, exc: Exception) -> None:
        if not self.failed:
            warnings.warn(f"live viewer disabled after an error: {exc!r}", SuperrWarning,
                          stacklevel=3)
        self.failed = True
