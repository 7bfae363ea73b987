"""A meshcat scene of the quadrotor, its plans and its world, live or as a static HTML file.

:class:`MeshcatScene` wraps a ``meshcat.Visualizer``. Without one it starts its own meshcat
server in a subprocess, **bound to 127.0.0.1 only** (meshcat 0.3.2's own server binds its
web port to every interface, so we run the same bridge with a loopback-only ``listen``), and
stops it on :meth:`MeshcatScene.close` or at exit. :meth:`MeshcatScene.static_html` returns a
self-contained page (meshcat's viewer JS is inlined, commands are ``data:`` URLs), so a saved
file opens with no network.

Chance-constraint ellipsoids are the level sets the back-off uses: semi-axes
``erf⁻¹(1 − 2δ) √2 · √λ_i`` along the eigenvectors of the position covariance
(:func:`superr.tightening.chance_factor`). States are ``x = [c(3), v(3), q(w, x, y, z), ω(3)]``.
:class:`LiveViewer` updates a scene from inside an MPC loop and never raises into it.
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

__all__ = ["MeshcatScene", "LiveViewer", "COLORS"]

#: Scene colours (0xRRGGBB): SuperR orange as in the paper's figures.
COLORS = {"robot": 0xF77F00, "plan": 0xF77F00, "ellipsoid": 0xF77F00, "wall": 0x8C8C8C,
          "obstacle": 0x3A3A3A, "obstacle_ellipsoid": 0x000000, "path": 0x1F5FD0,
          "waypoint": 0x1F5FD0}


from .geometry import (_translation, _tube, _wall_dict, ellipsoid_transform,  # noqa: F401
                       ellipsoids_mesh, pose_matrix)
from .meshcat_server import _meshcat, _start_server, _stop_server


class MeshcatScene:
    """The quadrotor's world in meshcat: robot, walls, obstacles, plan, path and waypoints.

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

    def add_quadrotor(self, name="robot", mesh_path=None, color=COLORS["robot"]):
        """The robot at ``name``: the hector mesh (``mesh_path`` None: from example-robot-data)
        or, if it is missing or ``mesh_path`` is False, a box with four rotor discs."""
        g, node = self._g, self.vis[name]
        if mesh_path is None:
            try:
                from ..actions.quadrotor import display_mesh_path

                mesh_path = display_mesh_path()
            except ImportError:
                mesh_path = None
        node.delete()
        loaders = {".dae": g.DaeMeshGeometry, ".stl": g.StlMeshGeometry,
                   ".obj": g.ObjMeshGeometry}
        ext = os.path.splitext(mesh_path)[1].lower() if mesh_path else ""
        if ext in loaders and os.path.isfile(mesh_path):
            node["body"].set_object(loaders[ext].from_file(mesh_path), self._mat(color))
        else:  # primitives: a 0.2 m body and rotors on arms at 0.23 m, in the x-y plane
            node["body"].set_object(g.Box([0.2, 0.2, 0.06]), self._mat(color))
            rot_x = np.eye(4)
            rot_x[1:3, 1:3] = [[0.0, -1.0], [1.0, 0.0]]  # meshcat cylinders run along y
            for k, (sx, sy) in enumerate(((1, 1), (-1, 1), (-1, -1), (1, -1))):
                d = 0.23 / np.sqrt(2.0)
                node[f"arm{k}"].set_object(g.Box([0.26, 0.02, 0.02]), self._mat(0x444444))
                yaw = np.arctan2(sy, sx)
                T = np.eye(4)
                T[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
                T[:2, 3] = 0.5 * d * np.array([sx, sy])
                node[f"arm{k}"].set_transform(T)
                node[f"rotor{k}"].set_object(g.Cylinder(0.01, 0.1), self._mat(color, 0.8))
                node[f"rotor{k}"].set_transform(_translation([sx * d, sy * d, 0.04]) @ rot_x)
        self._robots.add(name)
        return self

    def set_robot_pose(self, x, name="robot") -> None:
        """Place the robot at state ``x`` (position ``x[0:3]``, quaternion ``x[6:10]``)."""
        self.vis[name].set_transform(pose_matrix(x))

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
        pts = np.asarray(points, dtype=np.float32)
        if pts.ndim != 2 or pts.shape[1] < 3:
            raise InputError("points", "an array (K, ≥3) of positions", str(pts.shape))
        node.set_object(self._g.Line(self._g.PointsGeometry(pts[:, :3].T),
                                     self._mat(color, kind="line", linewidth=linewidth)))

    def set_plan(self, xs, Sx_pos=None, delta=0.02) -> None:
        """The planned states ``xs`` (N+1, ≥3) as an orange line and, if ``Sx_pos``
        (N+1, 3, 3) is given, the δ chance-constraint ellipsoid at every knot (all knots in
        one mesh: two messages per call, cheap enough for a live loop)."""
        xs = np.asarray(xs, dtype=float)
        plan = self.vis["plan"]
        self._line(plan["line"], xs, COLORS["plan"], 3.0)
        if Sx_pos is None or delta >= 0.5:
            plan["ellipsoids"].delete()
            return
        S = np.asarray(Sx_pos, dtype=float)
        if S.shape != (len(xs), 3, 3):
            raise InputError("Sx_pos", f"shape ({len(xs)}, 3, 3)", str(S.shape))
        verts, faces = ellipsoids_mesh(xs[:, :3], S, delta)
        plan["ellipsoids"].set_object(self._g.TriangularMeshGeometry(verts, faces),
                                      self._mat(COLORS["ellipsoid"], 0.25, depthWrite=False))

    def set_path(self, points) -> None:
        """The executed path (K, ≥3) as a blue line."""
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
        self.vis.set_animation(animation, play=play, repetitions=repetitions)

    # -- export ----------------------------------------------------------------------------
    def static_html(self) -> str:
        """A self-contained HTML page of the current scene (and animation); no network needed."""
        return self.vis.static_html()

    def save_html(self, path) -> str:
        os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
        with open(path, "w", encoding="utf-8") as f:
            f.write(self.static_html())
        return path


class LiveViewer:
    """Feed a :class:`MeshcatScene` from an MPC loop: draws every ``every``-th call only, and
    never raises into the loop (the first error is warned about, later ones are dropped).

    ``obstacles`` passed to :meth:`update` are dicts ``{"center", "cov"?, "radius"?}``; an
    obstacle not yet in the scene needs a ``radius``.
    """

    def __init__(self, scene: MeshcatScene, every: int = 1, *, delta: float = 0.02,
                 trail: int = 2000, robot: str = "robot"):
        if int(every) < 1:
            raise InputError("every", "an integer ≥ 1", repr(every))
        self.scene, self.every, self.delta = scene, int(every), float(delta)
        self.trail, self.robot = int(trail), robot
        self.calls, self.failed = 0, False
        self._path = collections.deque(maxlen=self.trail)

    def update(self, x, plan_xs=None, Sx_pos=None, obstacles=None) -> None:
        self.calls += 1
        if self.failed or (self.calls - 1) % self.every:
            return
        try:
            sc = self.scene
            if self.robot not in sc._robots:
                sc.add_quadrotor(self.robot)
            x = np.asarray(x, dtype=float)
            sc.set_robot_pose(x, self.robot)
            self._path.append(x[:3].copy())
            sc.set_path(np.asarray(self._path))
            if plan_xs is not None:
                sc.set_plan(plan_xs, Sx_pos, self.delta)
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
