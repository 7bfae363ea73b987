"""A meshcat scene of the quadrotor, its plans and its world, live or as a static HTML file.

:class:`MeshcatScene` wraps a ``meshcat.Visualizer``. Without one it starts its own meshcat
server in a subprocess, **bound to 127.0.0.1 only** (meshcat 0.3.2's own server binds its
web port to every interface, so we run the same bridge with a loopback-only ``listen``), and
stops it on :meth:`MeshcatScene.close` or at exit. :meth:`MeshcatScene.static_html` returns a
self-contained page (meshcat's viewer JS is inlined, commands are ``data:`` URLs), so a saved
file opens with no network.

Chance-constraint ellipsoids are the level sets the back-off uses: semi-axes
``erf⁻¹(1 − 2δ) √2 · √λ_i`` along the eigenvectors of the position covariance
(:func:`superr.tightening.chance_factor`). The scene knows no state layout: it takes
positions (K, 3) [m] and poses (position, quaternion (w, x, y, z)), which a model supplies
with ``model.pose(x)`` / ``model.poses(xs)``, and draws a model's ``visual()``
(:class:`superr.actions.visual.Visual`). :class:`LiveViewer` updates a scene from inside an
MPC loop with a model's poses and never raises into it.
"""

from __future__ import annotations

import collections
import contextlib
import io
import os
import warnings
import weakref

import numpy as np

from ..exceptions import InputError
from ..warnings import SuperrWarning
from .geometry import (  # noqa: F401
    _translation,
    _tube,
    _wall_dict,
    as_position_covs,
    as_positions,
    ellipsoid_transform,
    ellipsoids_mesh,
    pose_matrix,
)
from .meshcat_server import _meshcat, _start_server, _stop_server

__all__ = ["MeshcatScene", "LiveViewer", "COLORS"]

#: Scene colours (0xRRGGBB): SuperR orange as in the paper's figures.
COLORS = {"robot": 0xF77F00, "plan": 0xF77F00, "ellipsoid": 0xF77F00, "wall": 0x8C8C8C,
          "obstacle": 0x3A3A3A, "obstacle_ellipsoid": 0x000000, "path": 0x1F5FD0,
          "waypoint": 0x1F5FD0}




class MeshcatScene:
    """A robot's world in meshcat: robot, walls, obstacles, plan, path and waypoints.

    ``vis`` is an existing ``meshcat.Visualizer``; without one a local server is started on
    127.0.0.1 (and stopped by :meth:`close`). ``open`` opens the viewer in a browser.
    """

    def __init__(self, vis=None, *, open=False):
        mc = _meshcat()
        self._g = mc.geometry
        self._proc = None
        if vis is None:
            self._proc, zmq_url, self.web_url = _start_server()
            self._finalizer = weakref.finalize(self, _stop_server, self._proc)
            with contextlib.redirect_stdout(io.StringIO()):  # meshcat prints the URL
                vis = mc.Visualizer(zmq_url=zmq_url)
            import zmq

            vis.window.zmq_socket.setsockopt(zmq.RCVTIMEO, 10000)  # [ms] a dead server errs
            vis.window.zmq_socket.setsockopt(zmq.LINGER, 0)
        else:
            self.web_url = vis.url()
            self._finalizer = None
        self.vis = vis
        self._obstacles = {}  # i -> (shape, radius, height, delta)
        self._robots = set()
        if open:
            vis.open()

    # -- lifecycle -------------------------------------------------------------------------
    @property
    def server_pid(self) -> int | None:
        """PID of the meshcat server this scene started (None if ``vis`` was given)."""
        return None if self._proc is None else self._proc.pid

    def url(self) -> str:
        """The address of the viewer's web page."""
        return self.web_url

    def close(self) -> None:
        """Stop the server this scene started (a given ``vis`` is left alone)."""
        if self._finalizer is not None:
            with contextlib.suppress(Exception):
                self.vis.window.zmq_socket.close(linger=0)
            self._finalizer()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # -- objects ---------------------------------------------------------------------------
    def _mat(self, color, opacity=1.0, kind="phong", **kw):
        cls = {"phong": self._g.MeshPhongMaterial, "lambert": self._g.MeshLambertMaterial,
               "line": self._g.LineBasicMaterial}[kind]
        return cls(color=color, opacity=opacity, transparent=opacity < 1.0, **kw)

    def add_robot(self, robot=None, name="robot", *, color=COLORS["robot"]):
        """Draw a robot at ``name``: ``robot`` is a model (its ``visual()`` is drawn), a
        :class:`~superr.actions.visual.Visual`, or None (a 5 cm sphere). ``color`` is used
        by the parts whose visual gives none. Place it with :meth:`set_robot_pose`."""
        from ..actions.visual import Visual

        visual = robot if isinstance(robot, Visual) else (
            Visual() if robot is None else robot.visual())
        if not isinstance(visual, Visual):
            raise InputError("robot", "a model whose visual() returns a Visual, or a Visual",
                             type(visual).__name__)
        self.vis[name].delete()
        self._draw(self.vis[name]["body"], visual, color)
        self._robots.add(name)
        return self

    def _draw(self, node, v, color) -> None:
        """Draw the visual ``v`` at ``node`` (its offset becomes the node's transform)."""
        g, color = self._g, color if v.color is None else v.color
        T = pose_matrix(v.position, v.quaternion)
        if v.kind == "group":
            for k, part in enumerate(v.parts):
                self._draw(node[f"part{k}"], part, color)
        elif v.kind == "mesh":
            loaders = {".dae": g.DaeMeshGeometry, ".stl": g.StlMeshGeometry,
                       ".obj": g.ObjMeshGeometry}
            ext = os.path.splitext(v.mesh_path)[1].lower()
            if ext not in loaders or not os.path.isfile(v.mesh_path):
                raise InputError("Visual.mesh_path", "an existing .dae, .stl or .obj file",
                                 repr(v.mesh_path))
            node.set_object(loaders[ext].from_file(v.mesh_path), self._mat(color, v.opacity))
            T = T @ np.diag([*(v.size * 3 if v.size else (1.0,) * 3), 1.0])
        elif v.kind == "cylinder":  # meshcat cylinders run along y: turn them to body z
            node.set_object(g.Cylinder(v.size[1], v.size[0]), self._mat(color, v.opacity))
            T = T @ np.array([[1.0, 0, 0, 0], [0, 0, -1, 0], [0, 1, 0, 0], [0, 0, 0, 1]])
        else:
            geom = g.Sphere(v.size[0]) if v.kind == "sphere" else g.Box(list(v.size))
            node.set_object(geom, self._mat(color, v.opacity))
        node.set_transform(T)

    def add_quadrotor(self, name="robot", mesh_path=None, color=COLORS["robot"]):
        """The quadrotor at ``name``: the hector mesh (``mesh_path`` None: from
        example-robot-data) or, if it is missing or ``mesh_path`` is False, a box with four
        rotor discs (:func:`superr.actions.quadrotor.quadrotor_visual`)."""
        from ..actions.quadrotor import quadrotor_visual

        return self.add_robot(quadrotor_visual(mesh_path), name, color=color)

    def set_robot_pose(self, position, quaternion=(1.0, 0.0, 0.0, 0.0), name="robot") -> None:
        """Place the robot ``name`` at ``position`` (3,) [m] with attitude ``quaternion``
        (4,) (w, x, y, z), body → world: what ``model.pose(x)`` returns."""
        self.vis[name].set_transform(pose_matrix(position, quaternion))

    def set_state(self, model, x, name="robot") -> None:
        """Place the robot ``name`` at ``model.pose(x)``; draw ``model`` first if it is new."""
        if name not in self._robots:
            self.add_robot(model, name)
        self.set_robot_pose(*model.pose(x), name=name)

    def add_walls(self, walls) -> None:
        """Vertical cylindrical walls (record dicts or CylinderWall objects), grey, translucent."""
        g = self._g
        self.vis["walls"].delete()
        for k, w in enumerate(_wall_dict(w) for w in walls):
            verts, faces = _tube(w["radius"], w["height"])
            self.vis["walls"][f"wall{k}"].set_object(
                g.TriangularMeshGeometry(verts, faces),
                self._mat(COLORS["wall"], 0.25, kind="lambert", depthWrite=False))
            self.vis["walls"][f"wall{k}"].set_transform(_translation([*w["center"], 0.0]))

    def add_obstacle(self, i, radius, center, cov=None, delta=0.02, *, shape="cylinder",
                     height=2.0) -> None:
        """Obstacle ``i``: a dark grey vertical cylinder (``shape="cylinder"``, from z = 0 up
        to ``height`` [m]) or sphere of ``radius`` [m], and the δ ellipsoid of its centre's
        ``cov`` (black, translucent, seen through the translucent body)."""
        if shape not in ("cylinder", "sphere"):
            raise InputError("shape", "'cylinder' or 'sphere'", repr(shape))
        g, node = self._g, self.vis["obstacles"][f"obstacle{i}"]
        r = float(radius)
        body = self._mat(COLORS["obstacle"], 0.5, depthWrite=False)  # the ellipsoid shows
        if shape == "cylinder":
            node["body"].set_object(g.Cylinder(float(height), r), body)
        else:
            node["body"].set_object(g.Sphere(r), body)
        ell = self._mat(COLORS["obstacle_ellipsoid"], 0.6, depthWrite=False)
        node["ellipsoid"].set_object(g.Sphere(1.0), ell)
        self._obstacles[i] = (shape, r, float(height), float(delta))
        self.move_obstacle(i, center, cov)

    def obstacle_body_transform(self, i, center) -> np.ndarray:
        """The (4, 4) transform placing obstacle ``i``'s body at ``center`` [m].

        A sphere sits at ``center`` (z = 0 when only (x, y) is given); a cylinder stands on
        the ground at ``center[:2]``, its axis along z.
        """
        shape, _, height, _ = self._obstacles[i]
        c = np.asarray(center, dtype=float).reshape(-1)
        if shape == "sphere":
            return _translation(c[:3] if c.size >= 3 else [*c[:2], 0.0])
        T = np.eye(4)
        T[1:3, 1:3] = [[0.0, -1.0], [1.0, 0.0]]  # meshcat cylinders run along y: rotate to z
        T[:3, 3] = [c[0], c[1], 0.5 * height]
        return T

    def move_obstacle(self, i, center, cov=None) -> None:
        """Move obstacle ``i`` (added before) to ``center`` with centre covariance ``cov``."""
        if i not in self._obstacles:
            raise InputError("obstacle", f"one of the added obstacles {sorted(self._obstacles)}",
                             repr(i))
        node = self.vis["obstacles"][f"obstacle{i}"]
        node["body"].set_transform(self.obstacle_body_transform(i, center))
        ell = node["ellipsoid"]
        if cov is None or self._obstacles[i][3] >= 0.5:
            ell.set_property("visible", False)
        else:
            ell.set_transform(self._ellipsoid_at(center, cov, self._obstacles[i][3]))
            ell.set_property("visible", True)

    @staticmethod
    def _ellipsoid_at(center, cov, delta):
        c = np.asarray(center, dtype=float).reshape(-1)
        return ellipsoid_transform(c[:3] if c.size >= 3 else [*c[:2], 0.0], cov, delta)

    def _line(self, node, points, color, linewidth=2.0):
        pts = as_positions("points", points).astype(np.float32)
        node.set_object(self._g.Line(self._g.PointsGeometry(pts.T),
                                     self._mat(color, kind="line", linewidth=linewidth)))

    def set_line(self, name, points, color=COLORS["path"], linewidth=2.0) -> None:
        """A polyline ``name`` through ``points`` (K, 3) or (K, 2) (on the floor) [m]."""
        self._line(self.vis["lines"][name], points, color, linewidth)

    def set_plan(self, positions, Sx_pos=None, delta=0.02) -> None:
        """The planned positions (N+1, 3) [m] (or (N+1, 2) on the floor; from states by
        ``model.poses(xs)[0]``) as an orange line and, if ``Sx_pos`` (N+1, 3, 3) or planar
        (N+1, 2, 2) [m²] is given, the δ chance-constraint ellipsoid at every knot (all knots
        in one mesh: two messages per call, cheap enough for a live loop)."""
        pos = as_positions("positions", positions)
        plan = self.vis["plan"]
        self._line(plan["line"], pos, COLORS["plan"], 3.0)
        if Sx_pos is None or delta >= 0.5:
            plan["ellipsoids"].delete()
            return
        S = as_position_covs("Sx_pos", Sx_pos, len(pos))
        verts, faces = ellipsoids_mesh(pos, S, delta)
        plan["ellipsoids"].set_object(self._g.TriangularMeshGeometry(verts, faces),
                                      self._mat(COLORS["ellipsoid"], 0.25, depthWrite=False))

    def set_path(self, points) -> None:
        """The executed path (K, 3) or (K, 2) [m] as a blue line."""
        if len(points) >= 2:
            self._line(self.vis["path"], points, COLORS["path"], 2.0)

    def add_waypoints(self, points, radius=0.05) -> None:
        """Waypoints (K, 3) as small blue spheres of ``radius`` [m]."""
        self.vis["waypoints"].delete()
        for k, p in enumerate(np.asarray(points, dtype=float).reshape(-1, 3)):
            self.vis["waypoints"][f"wp{k}"].set_object(self._g.Sphere(radius),
                                                       self._mat(COLORS["waypoint"]))
            self.vis["waypoints"][f"wp{k}"].set_transform(_translation(p))

    def set_camera(self, target=(0.0, 0.0, 0.0), position=(3.0, -3.0, 3.0)) -> None:
        """Look at ``target`` from ``position`` (world [m]); the mouse orbits around ``target``.

        meshcat 0.3's orbit controls always aim at the world origin, so the scene (with the
        grid and axes) is shifted by ``-target`` instead of moving the camera's target.
        """
        t, p = np.asarray(target, float).reshape(3), np.asarray(position, float).reshape(3)
        self.vis.set_transform(_translation(-t))
        self.vis["/Grid"].set_transform(_translation([0.0, 0.0, -t[2]]))  # z = 0 of the scene
        self.vis["/Axes"].set_transform(_translation(-t))
        d = p - t  # the camera sits under a y-up "rotated" node: world (x, y, z) -> (x, z, -y)
        self.vis["/Cameras/default/rotated/<object>"].set_property("position",
                                                                   [d[0], d[2], -d[1]])

    def set_animation(self, animation, play=True, repetitions=1) -> None:
        """Attach a ``meshcat.animation.Animation`` to the scene, played ``repetitions`` times."""
        self.vis.set_animation(animation, play=play, repetitions=repetitions)

    # -- export ----------------------------------------------------------------------------
    def static_html(self) -> str:
        """A self-contained HTML page of the current scene (and animation); no network needed."""
        return self.vis.static_html()

    def save_html(self, path) -> str:
        """Write :meth:`static_html` to ``path`` (directories created) and return ``path``."""
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        with open(path, "w", encoding="utf-8") as f:
            f.write(self.static_html())
        return path


class LiveViewer:
    """Feed a :class:`MeshcatScene` from an MPC loop: draws every ``every``-th call only, and
    never raises into the loop (the first error is warned about, later ones are dropped).

    ``obstacles`` passed to :meth:`update` are dicts ``{"center", "cov"?, "radius"?}``; an
    obstacle not yet in the scene needs a ``radius``.

    Parameters
    ----------
    scene : the scene to draw into.
    every : draw on every ``every``-th :meth:`update` only (≥ 1).
    delta : risk level of the plan's chance-constraint ellipsoids (≥ 0.5: none).
    model : the action model whose ``pose`` / ``poses`` / ``visual`` place and draw the
        robot; None: :class:`~superr.actions.quadrotor.QuadrotorModel` (the experiments').
    trail : number of executed positions kept in the drawn path.
    robot : the scene's name of the robot.
    """

    def __init__(self, scene: MeshcatScene, every: int = 1, *, delta: float = 0.02,
                 model=None, trail: int = 2000, robot: str = "robot"):
        if int(every) < 1:
            raise InputError("every", "an integer ≥ 1", repr(every))
        if model is None:
            from ..actions.quadrotor import QuadrotorModel

            model = QuadrotorModel(0.01)  # only its pose and look are used
        self.scene, self.every, self.delta, self.model = scene, int(every), float(delta), model
        self.trail, self.robot = int(trail), robot
        self.calls, self.failed = 0, False
        self._path = collections.deque(maxlen=self.trail)

    def update(self, x, plan_xs=None, Sx_pos=None, obstacles=None) -> None:
        """Draw the robot at state ``x`` (nx,), its executed path, the planned states
        ``plan_xs`` (N+1, nx) with position covariances ``Sx_pos`` (N+1, 3, 3) or
        (N+1, 2, 2) [m²], and ``obstacles`` (dicts, see the class docstring)."""
        self.calls += 1
        if self.failed or (self.calls - 1) % self.every:
            return
        try:
            sc = self.scene
            position, quaternion = self.model.pose(x)
            if self.robot not in sc._robots:
                sc.add_robot(self.model, self.robot)
            sc.set_robot_pose(position, quaternion, self.robot)
            self._path.append(np.array(position, dtype=float))
            sc.set_path(np.asarray(self._path))
            if plan_xs is not None:
                sc.set_plan(self.model.poses(plan_xs)[0], Sx_pos, self.delta)
            for i, ob in enumerate(obstacles or ()):
                if i in sc._obstacles:
                    sc.move_obstacle(i, ob["center"], ob.get("cov"))
                else:
                    sc.add_obstacle(i, ob["radius"], ob["center"], ob.get("cov"), self.delta,
                                    shape=ob.get("shape", "cylinder"),
                                    height=ob.get("height", 2.0))
        except Exception as exc:  # a viewer must never stop the controller
            self.failed = True
            warnings.warn(f"LiveViewer disabled after an error: {exc!r}", SuperrWarning,
                          stacklevel=2)
