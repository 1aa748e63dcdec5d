"""The viewer's scene tree and shapes: the meshcat connection (or none), the recorded scene, drawing
a shape / a line at a pose, the camera, and the obstacles (every obstacle type).

:class:`SceneTree` is the base of :class:`~.core.Viewer`; the path constants name the scene tree's
nodes (see the package docstring). Meshcat is reached only through ``self._mc``, set when a
viewer is built.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import coal
import numpy as np

from ..exceptions import ViewerError
from ..scene import Obstacle, Scene


ROOT = "alpha5"
ARM = f"{ROOT}/arm"
OBSTACLES = f"{ROOT}/obstacles"
TRACE = f"{ROOT}/trace"
TRACES = f"{ROOT}/traces"
DISTANCES = f"{ROOT}/distances"
NEAREST = f"{ROOT}/nearest"
TARGETS = f"{ROOT}/targets"
FRAMES = f"{ROOT}/frames"
GOAL = f"{ROOT}/goal"
COMMANDED = f"{ROOT}/commanded"
TANK = f"{ROOT}/tank"
#: The scene's task tables (``[[fish]]`` and ``[drop]``): ``alpha5/task/fish/<name>``, ``alpha5/task/drop``.
TASK = f"{ROOT}/task"

#: The box around the arm [m] (world frame) that bounds the half-space panels, before the scene's
#: axis-aligned floor and walls cut it: the arm reaches about 0.4 m from its base.
WORKSPACE = ((-0.5, 0.5), (-0.5, 0.5), (-0.3, 0.6))
#: Where the camera looks [m]: the middle of the arm's workspace, above its base.
CAMERA_TARGET = (0.0, 0.0, 0.12)
#: Distance of the camera from :data:`CAMERA_TARGET` [m]: the arm fills most of the view.
CAMERA_DISTANCE = 0.95

#: Default colours (0xRRGGBB).
COLORS = {
    "obstacle": 0x2E8B57,  # sea green
    "point": 0xD62728,  # a point obstacle's marker
    "halfspace": 0xC2B280,  # sand: a floor
    "wall": 0x9DB4C4,  # a tank wall (any half-space whose normal is not up)
    "panel_edge": 0x4A6272,
    "trace": 0xFF8C00,  # dark orange
    "witness_arm": 0xFF2020,
    "witness_other": 0x1F77FF,
    "segment": 0xFFD700,
    "target": 0x2CA02C,
    "goal": 0x2CA02C,
    "commanded": 0x1F77B4,
    "fish": 0xB0B8C0,  # a dead smolt's silver, of the scene's [[fish]] tables
    "drop": 0xFF00FF,  # the drop point (the basket's opening), a magenta marker
}
#: Colours of the obstacles (not half-spaces), in scene order: each has its own, named in the legend.
OBSTACLE_PALETTE = (0x2E8B57, 0xD2691E, 0x6A5ACD, 0xB8860B, 0xC71585, 0x008B8B, 0x8B4513, 0x556B2F)
#: Colours of :meth:`Viewer.show_trace` lines, in turn.
TRACE_PALETTE = (0xD62728, 0x1F77B4, 0x9467BD, 0x8C564B, 0xE377C2, 0x17BECF)


@dataclass(frozen=True)
class DrawnObject:
    """One object the viewer drew, as the Python side knows it.

    Attributes:
        path: scene-tree path (e.g. ``"alpha5/obstacles/fish"``).
        shape: ``"box" | "sphere" | "cylinder" | "capsule" | "mesh" | "line" | "segments" |
            "triad"``.
        params: the shape's sizes [m]: ``size`` (box, full extents), ``radius``, ``length``
            (cylinder, along its local z), ``n_vertices``/``n_faces`` (mesh), ``points`` (N, 3)
            (line, segments), plus what it stands for (``kind`` of an obstacle, ``pair``...).
        color: 0xRRGGBB.
        opacity: 0 (invisible) to 1 (opaque).
        transform: 4x4 pose of the shape in the world (z along a cylinder's axis).
    """

    path: str
    shape: str
    params: dict
    color: int
    opacity: float = 1.0
    transform: np.ndarray = field(default_factory=lambda: np.eye(4))


def _rgb_int(color) -> int:
    """0xRRGGBB from an int, '#rrggbb' or an (r, g, b) triple in [0, 1]."""
    if isinstance(color, (int, np.integer)) and not isinstance(color, bool):
        if not 0 <= int(color) <= 0xFFFFFF:
            raise ViewerError(f"colour {color!r} is not 0xRRGGBB")
        return int(color)
    if isinstance(color, str) and color.startswith("#") and len(color) == 7:
        try:
            return int(color[1:], 16)
        except ValueError:
            pass
    try:
        rgb = np.asarray(color, dtype=float)
    except (TypeError, ValueError):
        rgb = None
    if rgb is None or rgb.shape not in ((3,), (4,)) or np.any(rgb[:3] < 0) or np.any(rgb[:3] > 1):
        raise ViewerError(f"colour {color!r} must be 0xRRGGBB, '#rrggbb' or (r, g, b) in [0, 1]")
    r, g, b = (int(round(255 * v)) for v in rgb[:3])
    return (r << 16) | (g << 8) | b


def _homogeneous(R: np.ndarray, p: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = p
    return T


#: meshcat cylinders run along their local y axis; this turns y onto z (coal's and URDF's axis).
_Y_TO_Z = _homogeneous(np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]), np.zeros(3))


def _frame_with_z(n: np.ndarray) -> np.ndarray:
    """A rotation whose third column is the unit vector ``n``."""
    n = n / np.linalg.norm(n)
    a = np.array([1.0, 0.0, 0.0]) if abs(n[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(a, n)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(n, x), n])


def capsule_mesh(radius: float, length: float, segments: int = 24, rings: int = 8):
    """Vertices (V, 3) and triangles (F, 3) of a capsule along z, centred at the origin [m]."""
    profile = []  # (z, r) from the top pole down
    for k in range(rings + 1):
        a = 0.5 * math.pi * k / rings
        profile.append((0.5 * length + radius * math.cos(a), radius * math.sin(a)))
    for k in range(rings + 1):
        a = 0.5 * math.pi + 0.5 * math.pi * k / rings
        profile.append((-0.5 * length + radius * math.cos(a), radius * math.sin(a)))
    th = np.linspace(0.0, 2.0 * math.pi, segments, endpoint=False)
    verts = np.array([[r * math.cos(t), r * math.sin(t), z] for z, r in profile for t in th])
    faces = []
    for i in range(len(profile) - 1):
        for j in range(segments):
            a, b = i * segments + j, i * segments + (j + 1) % segments
            c, d = a + segments, b + segments
            faces += [(a, c, b), (b, c, d)]
    return verts, np.array(faces, dtype=np.uint32)


def _mesh_arrays(geometry) -> tuple[np.ndarray, np.ndarray]:
    verts = np.asarray(geometry.vertices(), dtype=float)
    tris = []
    for i in range(geometry.num_tris):
        t = geometry.tri_indices(i)
        tris.append((t[0], t[1], t[2]))
    return verts, np.array(tris, dtype=np.uint32).reshape(-1, 3)


def task_fish(scene) -> list[Obstacle]:
    """The scene's ``[[fish]]`` tables as the obstacles (capsules) they are when not picked: a
    :class:`~alpha5_planner.pick.Fish` or a raw table (read by the task layer's ``Fish.from_dict``)."""
    out = []
    for f in getattr(scene, "fish", ()) or ():
        if not hasattr(f, "obstacle"):
            from ..task.pick import Fish

            f = Fish.from_dict(f)
        out.append(f.obstacle())
    return out


def _safe(name: str) -> str:
    """A scene-tree path element (meshcat splits paths on '/')."""
    return str(name).replace("/", "_") or "_"


class SceneTree:
    """The scene tree: meshcat commands sent (or only recorded), shapes and lines drawn, the camera, the obstacles."""

    @property
    def live(self) -> bool:
        """Whether a meshcat server is connected."""
        return self._window is not None

    def url(self) -> str | None:
        """The web address of the live viewer (None without a server)."""
        return self._window.web_url if self._window is not None else None

    def open(self) -> "Viewer":
        """Open the live viewer in the default web browser."""
        self._need_server("open()")
        self._window.open()
        return self

    def close(self) -> None:
        """Stop the meshcat server this viewer started (if any). Safe to call twice."""
        w, self._window = self._window, None
        if w is None:
            return
        try:
            w.zmq_socket.close(linger=0)
        except Exception:  # pragma: no cover - already closed
            pass
        proc = getattr(w, "server_proc", None)
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.wait(timeout=10)

    def __enter__(self) -> "Viewer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        where = self.url() if self.live else "no server"
        return f"Viewer({len(self.objects)} objects, scene {self.scene.name!r}, {where})"

    def _need_server(self, what: str) -> None:
        if self._window is None:
            raise ViewerError(f"{what} needs a meshcat server; build the Viewer with server=True (not server=False)")

    def _mpath(self, path: str):
        """A meshcat path: relative to ``/meshcat`` unless it starts with ``/`` (e.g. ``/Grid``)."""
        parts = tuple(p for p in path.split("/") if p)
        return self._mc.path.Path(parts if path.startswith("/") else ("meshcat", *parts))

    def _send(self, command) -> None:
        data = command.lower()
        packed = self._pack(data)
        kind = data["type"]
        path = data.get("path", "")
        path = path[len("/meshcat/"):] if path.startswith("/meshcat/") else path
        if kind == "set_object":
            self._rec_objects[path] = packed
            self._rec_props.pop(path, None)
        elif kind == "set_transform":
            self._rec_transforms[path] = packed
        elif kind == "set_property":
            self._rec_props.setdefault(path, {})[data["property"]] = packed
        elif kind == "set_animation":
            self._rec_animation = packed
        elif kind == "delete":
            for rec in (self._rec_objects, self._rec_props, self._rec_transforms):
                for k in [k for k in rec if k == path or k.startswith(path + "/")]:
                    del rec[k]
        if self._window is not None:
            self._window.send(command)

    def _set_object(self, path: str, geometry, material, obj_cls=None) -> None:
        obj = (obj_cls or self._mc.geometry.Mesh)(geometry, material)
        self._send(self._mc.commands.SetObject(obj, path=self._mpath(path)))

    def set_property(self, path: str, key: str, value) -> None:
        """Set a meshcat property on a scene-tree path (e.g. ``("/Grid", "visible", False)``;
        paths not starting with ``/`` are under meshcat's root, like the viewer's own)."""
        self._send(self._mc.commands.SetProperty(key, value, self._mpath(path)))

    def delete(self, path: str) -> None:
        """Remove a scene-tree path and everything under it."""
        self._send(self._mc.commands.Delete(self._mpath(path)))
        for k in [k for k in self.objects if k == path or k.startswith(path + "/")]:
            del self.objects[k]

    def _material(self, color: int, opacity: float, line: bool = False):
        g = self._mc.geometry
        if line:
            return g.LineBasicMaterial(color=color, linewidth=2.0)
        return g.MeshPhongMaterial(color=color, opacity=opacity, transparent=opacity < 1.0)

    def _camera(self, position, target=CAMERA_TARGET) -> None:
        t = np.asarray(target, dtype=float)
        x, y, z = (float(v) for v in np.asarray(position, dtype=float) - t)
        # the camera orbits the origin of /Cameras/default: put that on the target
        self._send(self._mc.commands.SetTransform(_homogeneous(np.eye(3), t), self._mpath("/Cameras/default")))
        # meshcat's camera lives in a y-up frame: world (x, y, z) is (x, z, -y) there
        self.set_property("/Cameras/default/rotated/<object>", "position", [x, z, -y])
        self.camera_position, self.camera_target = np.asarray(position, dtype=float), t

    def _set_camera(self, position=None) -> None:
        """Frame the arm: from the open side of the tank (away from the walls), looking at the arm."""
        if position is None:
            view = np.array([0.55, -0.75, 0.45])  # meshcat-like oblique view, from +x -y
            side = np.zeros(3)
            for o in self.scene:
                if o.kind == "halfspace":
                    n = np.asarray(o.spec["normal"], dtype=float)
                    side[:2] += n[:2]  # a wall's normal points into the free water
            if np.linalg.norm(side[:2]) > 1e-9:
                h = side[:2] / np.linalg.norm(side[:2])
                view = np.array([0.93 * h[0], 0.93 * h[1], 0.85])
            position = np.asarray(CAMERA_TARGET) + CAMERA_DISTANCE * view / np.linalg.norm(view)
        self._camera(position)

    def set_camera(self, position, target=CAMERA_TARGET) -> None:
        """Put the camera at ``position`` [m] (world frame), looking at ``target`` [m] (default the arm)."""
        p = np.asarray(position, dtype=float)
        t = np.asarray(target, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)) or t.shape != (3,) or not np.all(np.isfinite(t)):
            raise ViewerError(f"camera position and target must be 3 finite numbers in metres, got {position!r}, {target!r}")
        self._camera(p, t)

    def _draw_shape(self, path: str, geometry, T: np.ndarray, color: int, opacity: float, info: dict) -> None:
        """Draw a Coal shape at pose ``T`` (the shape's own frame) and record it."""
        g = self._mc.geometry
        mat = self._material(color, opacity)
        if isinstance(geometry, coal.Sphere):
            r = geometry.radius if geometry.radius > 0 else self.point_radius
            self._set_object(path, g.Sphere(r), mat)
            shape, params, Tm = "sphere", {"radius": float(r)}, T
        elif isinstance(geometry, coal.Box):
            size = 2.0 * np.asarray(geometry.halfSide, dtype=float)
            self._set_object(path, g.Box(size.tolist()), mat)
            shape, params, Tm = "box", {"size": tuple(float(v) for v in size)}, T
        elif isinstance(geometry, coal.Cylinder):
            r, length = float(geometry.radius), 2.0 * float(geometry.halfLength)
            self._set_object(path, g.Cylinder(length, r), mat)
            shape, params, Tm = "cylinder", {"radius": r, "length": length}, T @ _Y_TO_Z
        elif isinstance(geometry, coal.Capsule):
            r, length = float(geometry.radius), 2.0 * float(geometry.halfLength)
            v, f = capsule_mesh(r, length)
            self._set_object(path, g.TriangularMeshGeometry(v, f), mat)
            shape, params, Tm = "capsule", {"radius": r, "length": length, "n_vertices": len(v), "n_faces": len(f)}, T
        elif isinstance(geometry, coal.BVHModelBase):
            v, f = _mesh_arrays(geometry)
            self._set_object(path, g.TriangularMeshGeometry(v, f), mat)
            shape, params, Tm = "mesh", {"n_vertices": len(v), "n_faces": len(f)}, T
        elif isinstance(geometry, coal.OcTree):  # a point cloud: its occupied voxels' centres
            boxes = np.asarray(geometry.toBoxes(), dtype=float).reshape(-1, 6)
            pts = np.asarray(boxes[:, :3], dtype=np.float32)
            self._set_object(path, g.PointsGeometry(pts.T), g.PointsMaterial(size=float(geometry.getResolution()), color=color))
            shape, params, Tm = "points", {"n_points": len(pts), "resolution": float(geometry.getResolution())}, T
        else:
            raise ViewerError(f"{path}: cannot draw a {type(geometry).__name__}")
        self.objects[path] = DrawnObject(path, shape, {**params, **info}, color, opacity, np.array(T, dtype=float))
        self._send(self._mc.commands.SetTransform(Tm, self._mpath(path)))

    def _place(self, path: str, T: np.ndarray) -> np.ndarray:
        """Send a drawn shape's world pose ``T``; returns the matrix meshcat receives."""
        Tm = T @ _Y_TO_Z if self.objects[path].shape == "cylinder" else T
        self._send(self._mc.commands.SetTransform(Tm, self._mpath(path)))
        self.objects[path] = dataclasses.replace(self.objects[path], transform=np.array(T, dtype=float))
        return Tm

    def _draw_line(self, path: str, points: np.ndarray, color: int, segments: bool = False, info: dict | None = None) -> None:
        g = self._mc.geometry
        pts = np.asarray(points, dtype=np.float32)
        cls = g.LineSegments if segments else g.Line
        self._set_object(path, g.PointsGeometry(pts.T), self._material(color, 1.0, line=True), obj_cls=cls)
        self.objects[path] = DrawnObject(
            path, "segments" if segments else "line", {"points": np.array(points, dtype=float), **(info or {})}, color
        )

    def workspace(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) [m]: :data:`WORKSPACE` cut by the scene's axis-aligned floor and walls (the tank)."""
        lo = np.array([w[0] for w in WORKSPACE], dtype=float)
        hi = np.array([w[1] for w in WORKSPACE], dtype=float)
        for o in self.scene:
            if o.kind != "halfspace":
                continue
            n, d = np.asarray(o.spec["normal"], dtype=float), float(o.spec["offset"])
            k = int(np.argmax(np.abs(n)))
            if abs(n[k]) < 0.999:
                continue
            c = d / n[k]  # the plane x_k = c; the solid is on the side n points away from
            if n[k] > 0 and lo[k] < c < hi[k]:
                lo[k] = c
            elif n[k] < 0 and lo[k] < c < hi[k]:
                hi[k] = c
        return lo, hi

    def _panel(self, o: Obstacle):
        """(pose, (width, height)) of a half-space's panel: the face of :meth:`workspace` on its
        plane (a tank wall or floor), or a square of ``halfspace_extent`` for a slanted plane."""
        n, d = np.asarray(o.spec["normal"], dtype=float), float(o.spec["offset"])
        R = _frame_with_z(n)
        lo, hi = self.workspace()
        k = int(np.argmax(np.abs(n)))
        if abs(n[k]) >= 0.999:
            c = d / n[k]
            corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
            corners[:, k] = c
            u, v = corners @ R[:, 0], corners @ R[:, 1]
            size = (float(u.max() - u.min()), float(v.max() - v.min()))
            centre = corners.mean(axis=0)
        else:
            m = (lo + hi) / 2
            centre = m - (n @ m - d) * n
            size = (self.halfspace_extent, self.halfspace_extent)
        return R, centre, size

    def _obstacle_pose(self, o: Obstacle, position=None) -> np.ndarray:
        if o.kind == "halfspace":
            R, centre, _ = self._panel(o)
            thickness = 0.002
            return _homogeneous(R, centre - 0.5 * thickness * R[:, 2])
        p, R = self.scene.pose(o.name)
        return _homogeneous(R, p if position is None else position)

    def _draw_obstacle(self, o: Obstacle) -> None:
        path = f"{OBSTACLES}/{_safe(o.name)}"
        T = self._obstacle_pose(o)
        info = {"kind": o.kind, "name": o.name}
        if o.kind == "halfspace":
            # a bounded, translucent panel of the tank (its top face on the plane, the solid behind),
            # outlined so that it reads as a panel and does not hide the arm
            R, centre, (w, h) = self._panel(o)
            floor = float(np.asarray(o.spec["normal"], dtype=float)[2]) > 0.7
            color = COLORS["halfspace"] if floor else COLORS["wall"]
            self._draw_shape(path, coal.Box(w, h, 0.002), T, color, 0.35 if floor else 0.22, {**info, "panel": True})
            c = [centre + R[:, 0] * a * w / 2 + R[:, 1] * b * h / 2 for a, b in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
            self._draw_line(f"{TANK}/{_safe(o.name)}", np.array([c[0], c[1], c[1], c[2], c[2], c[3], c[3], c[0]]),
                            COLORS["panel_edge"], segments=True, info={"name": o.name})
        elif o.kind == "point":
            self._draw_shape(path, coal.Sphere(self.point_radius), T, COLORS["point"], 1.0, {**info, "marker": True})
        else:
            i = [x.name for x in self.scene if x.kind not in ("halfspace", "point")].index(o.name)
            self._draw_shape(path, o.geometry, T, OBSTACLE_PALETTE[i % len(OBSTACLE_PALETTE)], 0.8, info)

    def legend(self) -> list[tuple[str, str, int]]:
        """(name, kind, colour) of every drawn obstacle, in scene order (the page's legend)."""
        out = []
        for o in self.scene:
            d = self.objects.get(f"{OBSTACLES}/{_safe(o.name)}")
            if d is not None:
                out.append((o.name, o.kind, d.color))
        return out

    def task_legend(self) -> list[tuple[str, str, int]]:
        """(name, kind, colour) of the scene's task tables drawn: each fish (kind "fish") not
        drawn as an obstacle, then the drop point (kind "drop"); below the obstacles in the page's legend."""
        out = []
        for path, d in self.objects.items():
            if path.startswith(f"{TASK}/"):
                out.append((d.params.get("name", path), d.params.get("kind", ""), d.color))
        return out

    def draw_scene(self, scene: Scene | None = None) -> "Viewer":
        """(Re)draw every obstacle of the scene (or of a new ``scene``) at its current pose, and its
        task tables: each ``[[fish]]`` as its capsule (unless an obstacle of that name stands for
        it, as in a pick's animation) and the ``[drop]`` point as a marker."""
        if scene is not None:
            self.scene = scene
            self._collision = None
        self.delete(OBSTACLES)
        self.delete(TANK)
        self.delete(TASK)
        for o in self.scene:
            self._draw_obstacle(o)
        for o in task_fish(self.scene):
            if o.name not in self.scene:
                self._draw_shape(f"{TASK}/fish/{_safe(o.name)}", o.geometry, _homogeneous(o.rotation, o.position),
                                 COLORS["fish"], 0.9, {"kind": "fish", "name": o.name})
        drop = getattr(self.scene, "drop", None)
        if drop is not None:
            self._draw_shape(f"{TASK}/drop", coal.Sphere(0.012), _homogeneous(np.eye(3), np.asarray(drop, dtype=float)),
                             COLORS["drop"], 0.8, {"kind": "drop", "name": "drop"})
        return self

    def update_obstacles(self) -> "Viewer":
        """Move the drawn obstacles to the scene's current poses (after ``scene.set_time(t)``)."""
        for o in self.scene:
            path = f"{OBSTACLES}/{_safe(o.name)}"
            if o.kind != "halfspace" and path in self.objects:
                self._place(path, self._obstacle_pose(o))
        return self
