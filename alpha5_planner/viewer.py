"""The meshcat viewer: the arm, the obstacles, planned motion and what the fields see.

::

    from alpha5_planner.viewer import Viewer

    viewer = Viewer(robot, scene)           # starts a meshcat server and prints its URL
    viewer.set_configuration(q)             # [rad], (base, shoulder, elbow, wrist)
    viewer.show_distances(q)                # witness points and nearest-point segments
    viewer.animate(result)                  # a PlanResult, an (N, 4) path or a Trajectory
    viewer.jupyter_cell()                   # in a notebook: the live viewer in the cell
    viewer.save_html("plan.html")           # a standalone page (no server needed to open it)
    viewer.close()                          # stops the server (also: ``with Viewer(...) as v``)

``Viewer(..., server=False)`` draws without any server: nothing is sent anywhere, but the scene
is recorded, so :meth:`Viewer.static_html`, :meth:`Viewer.render_static` and
:meth:`Viewer.save_html` work exactly as with a server (this is what ``alpha5 view --html`` and
the tests use). Everything drawn is also kept on the Python side in :attr:`Viewer.objects`
(scene-tree path -> :class:`DrawnObject`: shape, sizes, colour, pose), so what the viewer shows
can be checked without a browser.

Scene tree (paths under meshcat's root)::

    alpha5/arm/<shape>            the arm's visual shapes (the URDF's cylinders and boxes)
    alpha5/obstacles/<name>       one node per obstacle (a point is drawn as a small sphere,
                                  a half-space as a thin slab on its boundary plane)
    alpha5/trace                  the end-effector trace of the last animation (a line)
    alpha5/traces/<name>          end-effector traces of other motions (:meth:`Viewer.show_trace`)
    alpha5/distances/...          witness points on the arm and on the other shape, and segments
    alpha5/targets/<name>         attractive targets (markers)
    alpha5/frames/<frame>         frame axes (x red, y green, z blue)
    alpha5/goal/<shape>           a translucent "ghost" arm at the goal configuration
    alpha5/commanded/<shape>      the commanded arm of a recorded run (translucent)

This module is a leaf: it imports the model, scene and collision modules, never the other way
round, and it imports meshcat only when a :class:`Viewer` is built. Units are SI (metres,
radians, seconds).
"""

from __future__ import annotations

import base64
import csv
import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable, Mapping

import coal
import numpy as np
import pinocchio as pin

from . import params as P
from .collision import CollisionModel, Distances
from .exceptions import ConfigurationError
from .kinematics import Kinematics
from .robot import Robot, load_robot
from .scene import Obstacle, Scene

try:
    from .exceptions import ViewerError  # type: ignore[attr-defined]
except ImportError:  # until exceptions.py carries it

    from .exceptions import Alpha5Error

    class ViewerError(Alpha5Error, ValueError):  # type: ignore[no-redef]
        """Bad input to the viewer (a malformed plan or recording file, an unknown option...)."""


ROOT = "alpha5"
ARM = f"{ROOT}/arm"
OBSTACLES = f"{ROOT}/obstacles"
TRACE = f"{ROOT}/trace"
TRACES = f"{ROOT}/traces"
DISTANCES = f"{ROOT}/distances"
TARGETS = f"{ROOT}/targets"
FRAMES = f"{ROOT}/frames"
GOAL = f"{ROOT}/goal"
COMMANDED = f"{ROOT}/commanded"

#: Default colours (0xRRGGBB).
COLORS = {
    "obstacle": 0x2E8B57,  # sea green
    "point": 0xD62728,  # a point obstacle's marker
    "halfspace": 0xC2B280,  # sand
    "trace": 0xFF8C00,  # dark orange
    "witness_arm": 0xFF2020,
    "witness_other": 0x1F77FF,
    "segment": 0xFFD700,
    "target": 0x2CA02C,
    "goal": 0x2CA02C,
    "commanded": 0x1F77B4,
}
#: Colours of :meth:`Viewer.show_trace` lines, in turn.
TRACE_PALETTE = (0xD62728, 0x1F77B4, 0x9467BD, 0x8C564B, 0xE377C2, 0x17BECF)

#: Recording CSV columns (the reactive controller's format): ``t``, then ``cmd_<joint>`` and
#: ``meas_<joint>`` for each joint of ``q = (base, shoulder, elbow, wrist)``, radians.
RECORDING_COMMANDED = tuple(f"cmd_{n}" for n in P.JOINT_NAMES)
RECORDING_MEASURED = tuple(f"meas_{n}" for n in P.JOINT_NAMES)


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


@dataclass(frozen=True)
class AnimationRecord:
    """What the last animation shows.

    Attributes:
        times: (F,) frame times from the start of the clip [s].
        q: (F, 4) arm configurations at those frames [rad].
        fps: frames per second of the clip.
        tracks: the scene-tree paths that the clip moves.
        trace: (F, 3) positions of the traced frame [m], or None.
        obstacle_positions: obstacle name -> (F, 3) positions of the moving obstacles [m].
    """

    times: np.ndarray
    q: np.ndarray
    fps: float
    tracks: tuple[str, ...]
    trace: np.ndarray | None = None
    obstacle_positions: dict = field(default_factory=dict)

    @property
    def duration(self) -> float:
        return float(self.times[-1] - self.times[0]) if len(self.times) else 0.0


# ---------------------------------------------------------------------------------------------
# geometry helpers (pure numpy)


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


def _safe(name: str) -> str:
    """A scene-tree path element (meshcat splits paths on '/')."""
    return str(name).replace("/", "_") or "_"


def path_timing(path: np.ndarray, v_max: np.ndarray) -> np.ndarray:
    """Times [s] of a path's waypoints if every segment is run at the rated speeds.

    Each segment takes the time of its slowest joint at that joint's rated speed (no
    acceleration phases): the motion a planner's path stands for, not a trajectory for the arm
    (that is :func:`alpha5_planner.trajectory.time_parameterize`).
    """
    steps = np.abs(np.diff(path, axis=0)) / np.asarray(v_max, dtype=float)
    return np.r_[0.0, np.cumsum(steps.max(axis=1))] if len(path) > 1 else np.zeros(1)


def read_recording(csv_path) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """``(t, measured, commanded)`` from a recorded run's CSV.

    The CSV has a header with ``t``, ``meas_base, ..., meas_wrist`` and optionally
    ``cmd_base, ..., cmd_wrist`` (other columns are ignored); times in seconds, angles in
    radians. ``commanded`` is None if the file has no ``cmd_`` columns.
    """
    path = Path(csv_path)
    try:
        with open(path, newline="") as f:
            rows = [r for r in csv.reader(f) if r and any(c.strip() for c in r)]
    except OSError as e:
        raise ViewerError(f"cannot read recording CSV {str(path)!r}: {e}") from e
    if not rows:
        raise ViewerError(f"recording CSV {str(path)!r} is empty; expected a header t,cmd_base,...,meas_base,...")
    header = [h.strip() for h in rows[0]]
    needed = ("t", *RECORDING_MEASURED)
    missing = [c for c in needed if c not in header]
    if missing:
        raise ViewerError(
            f"recording CSV {str(path)!r} lacks the column(s) {', '.join(missing)}; it needs "
            f"{', '.join(needed)} (and optionally {', '.join(RECORDING_COMMANDED)}); its header is {','.join(header)}"
        )
    if len(rows) < 2:
        raise ViewerError(f"recording CSV {str(path)!r} has a header but no samples")
    try:
        data = np.array([[float(c) for c in r] for r in rows[1:]], dtype=float)
    except ValueError as e:
        raise ViewerError(f"recording CSV {str(path)!r} has a non-numeric value: {e}") from e
    if data.ndim != 2 or data.shape[1] != len(header):
        raise ViewerError(f"recording CSV {str(path)!r}: every row must have {len(header)} values like its header")
    col = {h: i for i, h in enumerate(header)}
    t = data[:, col["t"]]
    if np.any(np.diff(t) <= 0) or not np.all(np.isfinite(data)):
        raise ViewerError(f"recording CSV {str(path)!r}: times must increase strictly and every value be finite")
    meas = data[:, [col[c] for c in RECORDING_MEASURED]]
    cmd = data[:, [col[c] for c in RECORDING_COMMANDED]] if all(c in col for c in RECORDING_COMMANDED) else None
    return t, meas, cmd


def read_obstacle_log(path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``REC.obstacles.csv`` (``t,<name>_x,<name>_y,<name>_z,...``) as ``{name: (t, positions)}``."""
    import csv

    with open(path, newline="") as f:
        rows = [r for r in csv.reader(f) if r and not r[0].startswith("#")]
    head = rows[0] if rows else []
    if not head or head[0] != "t" or (len(head) - 1) % 3:
        raise ViewerError(f"{path} is not an obstacle log: its header must be t,<name>_x,<name>_y,<name>_z,...")
    data = np.array([[float(v) for v in r] for r in rows[1:] if len(r) == len(head)], dtype=float).reshape(-1, len(head))
    return {head[1 + 3 * i][:-2]: (data[:, 0], data[:, 1 + 3 * i : 4 + 3 * i]) for i in range((len(head) - 1) // 3)}


def load_plan_path(plan_file) -> np.ndarray:
    """The (N, 4) joint path [rad] of a plan file (``PlanResult.to_json()`` format)."""
    import json

    path = Path(plan_file)
    try:
        data = json.loads(path.read_text())
    except OSError as e:
        raise ViewerError(f"cannot read plan file {str(path)!r}: {e}") from e
    except json.JSONDecodeError as e:
        raise ViewerError(f"plan file {str(path)!r} is not valid JSON: {e}") from e
    if not isinstance(data, dict) or "path" not in data:
        raise ViewerError(f"plan file {str(path)!r} has no 'path' (a list of [base, shoulder, elbow, wrist] in radians)")
    try:
        q = np.asarray(data["path"], dtype=float)
    except (TypeError, ValueError) as e:
        raise ViewerError(f"plan file {str(path)!r}: 'path' must be a list of 4 numbers per waypoint") from e
    if q.ndim != 2 or q.shape[1] != P.NQ or len(q) == 0 or not np.all(np.isfinite(q)):
        raise ViewerError(
            f"plan file {str(path)!r}: 'path' must be N >= 1 finite waypoints of 4 values (radians), got shape {q.shape}"
        )
    return q


# ---------------------------------------------------------------------------------------------
# the static page


_HTML = """<!DOCTYPE html>
<html>
<head><meta charset="utf-8"><title>{title}</title>
<style>body {{margin: 0;}} #meshcat-pane {{width: 100vw; height: 100vh; overflow: hidden;}}</style>
</head>
<body>
<div id="meshcat-pane"></div>
<script>
{mainjs}
</script>
<script>
var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
function alpha5_cmd(b64) {{
  var s = atob(b64), a = new Uint8Array(s.length);
  for (var i = 0; i < s.length; i++) a[i] = s.charCodeAt(i);
  viewer.handle_command_bytearray(a);
}}
{commands}
</script>
</body>
</html>
"""


def _command_js(packed: bytes) -> str:
    return 'alpha5_cmd("' + base64.b64encode(packed).decode("ascii") + '");\n'


def decode_static_commands(html: str) -> list[dict]:
    """The meshcat commands embedded in a page from :meth:`Viewer.static_html` (for tests)."""
    import re

    import umsgpack

    return [umsgpack.unpackb(base64.b64decode(m)) for m in re.findall(r'alpha5_cmd\("([A-Za-z0-9+/=]+)"\)', html)]


# ---------------------------------------------------------------------------------------------


class Viewer:
    """The Alpha 5 and its scene in meshcat.

    Args:
        robot: the loaded robot (default :func:`load_robot`).
        scene: the obstacles to draw (default: none). The viewer reads it, never changes it.
        server: ``True`` starts a meshcat server (a subprocess; its URL is printed and
            :meth:`url` returns it); ``False`` records the scene without a server (for
            :meth:`static_html` / :meth:`save_html`); a ``"tcp://..."`` string connects to a
            running server (``meshcat-server``).
        arm_color: one colour for the whole arm (0xRRGGBB or (r, g, b) in [0, 1]); default the
            URDF's materials.
        point_radius: radius of the marker drawn for a point obstacle [m].
        halfspace_extent: side of the square slab drawn for a half-space [m].
        q: the configuration to show first [rad] (default: the thesis's start, 5 90 125 0 deg).
        grid: show meshcat's ground grid and axes.
    """

    def __init__(
        self,
        robot: Robot | None = None,
        scene: Scene | None = None,
        *,
        server: bool | str = True,
        arm_color=None,
        point_radius: float = 0.008,  # [m]
        halfspace_extent: float = 1.0,  # [m]
        q=None,
        grid: bool = True,
    ):
        import meshcat  # imported here: the rest of the package never needs it
        import meshcat.animation
        import meshcat.commands
        import meshcat.geometry
        import meshcat.path
        import umsgpack

        self._mc = meshcat
        self._pack = umsgpack.packb
        if not (point_radius > 0 and halfspace_extent > 0):
            raise ViewerError(f"point_radius and halfspace_extent must be positive metres, got {point_radius}, {halfspace_extent}")
        self.robot = robot if robot is not None else load_robot()
        self.scene = scene if scene is not None else Scene()
        self.point_radius = float(point_radius)
        self.halfspace_extent = float(halfspace_extent)
        self.arm_color = None if arm_color is None else _rgb_int(arm_color)
        #: scene-tree path -> what was drawn there (the Python-side record).
        self.objects: dict[str, DrawnObject] = {}
        #: the last animation (None before :meth:`animate`).
        self.animation: AnimationRecord | None = None
        self.q: np.ndarray | None = None
        # the recorded meshcat scene: path -> packed set_object / properties / set_transform
        self._rec_objects: dict[str, bytes] = {}
        self._rec_props: dict[str, dict[str, bytes]] = {}
        self._rec_transforms: dict[str, bytes] = {}
        self._rec_animation: bytes | None = None
        self._kin = Kinematics(self.robot)
        self._full_data = self.robot.full_model.createData()
        self._visual = self.robot.full_visual_model
        self._visual_data = pin.GeometryData(self._visual)
        self._collision: CollisionModel | None = None
        self._window = None
        if server is True:
            self._window = meshcat.Visualizer().window  # prints the URL
        elif isinstance(server, str):
            self._window = meshcat.Visualizer(zmq_url=server).window
        elif server is not False:
            raise ViewerError(f"server must be True, False or a 'tcp://host:port' string, got {server!r}")
        self._set_camera()
        if not grid:
            self.set_property("/Grid", "visible", False)
            self.set_property("/Axes", "visible", False)
        self._draw_arm(ARM)
        self.draw_scene()
        self.set_configuration(np.radians([5.0, 90.0, 125.0, 0.0]) if q is None else q)

    # -- lifecycle --------------------------------------------------------------------------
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

    # -- the meshcat channel: record, and send if live ----------------------------------------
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

    def _camera(self, position) -> None:
        x, y, z = (float(v) for v in position)
        # meshcat's camera lives in a y-up frame: world (x, y, z) is (x, z, -y) there
        self.set_property("/Cameras/default/rotated/<object>", "position", [x, z, -y])

    def _set_camera(self, position=(0.55, -0.75, 0.45)) -> None:
        self._camera(position)

    def set_camera(self, position) -> None:
        """Put the camera at ``position`` [m] (world frame), looking at the arm's base."""
        p = np.asarray(position, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ViewerError(f"camera position must be 3 finite numbers in metres, got {position!r}")
        self._camera(p)

    # -- drawing shapes -------------------------------------------------------------------------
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

    # -- the arm -------------------------------------------------------------------------------
    def _arm_color(self, g, override: int | None) -> tuple[int, float]:
        if override is not None:
            return override, 1.0
        if self.arm_color is not None:
            return self.arm_color, 1.0
        rgba = np.asarray(g.meshColor, dtype=float)
        return _rgb_int(rgba[:3]), float(rgba[3])

    def _arm_placements(self, q) -> list[np.ndarray]:
        qf = self.robot.full_q(q)
        pin.updateGeometryPlacements(self.robot.full_model, self._full_data, self._visual, self._visual_data, qf)
        return [self._visual_data.oMg[i].homogeneous.copy() for i in range(self._visual.ngeoms)]

    def _arm_paths(self, prefix: str) -> list[str]:
        return [f"{prefix}/{_safe(g.name)}" for g in self._visual.geometryObjects]

    def _draw_arm(self, prefix: str, color: int | None = None, opacity: float | None = None, q=None) -> None:
        Ts = self._arm_placements(self.robot.check_q(q) if q is not None else pin.neutral(self.robot.model))
        for g, path, T in zip(self._visual.geometryObjects, self._arm_paths(prefix), Ts):
            c, a = self._arm_color(g, color)
            self._draw_shape(path, g.geometry, T, c, a if opacity is None else opacity, {"link": self.robot.full_model.frames[g.parentFrame].name})

    def set_configuration(self, q) -> "Viewer":
        """Show the arm at ``q`` [rad] (4 values, or 5 with the jaw opening [m])."""
        q = np.asarray(q, dtype=float)
        if q.shape == (P.NQ + 1,):
            qf, q = q, q[: P.NQ]
        else:
            qf = None
        q = self.robot.check_q(q, within_limits=False)
        Ts = self._arm_placements(q) if qf is None else self._full_placements(qf)
        for path, T in zip(self._arm_paths(ARM), Ts):
            self._place(path, T)
        self.q = q
        return self

    def _full_placements(self, qf) -> list[np.ndarray]:
        pin.updateGeometryPlacements(self.robot.full_model, self._full_data, self._visual, self._visual_data, np.asarray(qf, dtype=float))
        return [self._visual_data.oMg[i].homogeneous.copy() for i in range(self._visual.ngeoms)]

    # -- the scene -------------------------------------------------------------------------------
    def _obstacle_pose(self, o: Obstacle, position=None) -> np.ndarray:
        if o.kind == "halfspace":
            n = np.asarray(o.geometry.n, dtype=float)
            d = float(o.geometry.d)
            thickness = 0.002
            return _homogeneous(_frame_with_z(n), d * n - 0.5 * thickness * n)
        p, R = self.scene.pose(o.name)
        return _homogeneous(R, p if position is None else position)

    def _draw_obstacle(self, o: Obstacle) -> None:
        path = f"{OBSTACLES}/{_safe(o.name)}"
        T = self._obstacle_pose(o)
        info = {"kind": o.kind, "name": o.name}
        if o.kind == "halfspace":
            e = self.halfspace_extent
            self._draw_shape(path, coal.Box(e, e, 0.002), T, COLORS["halfspace"], 0.5, info)
        elif o.kind == "point":
            self._draw_shape(path, coal.Sphere(self.point_radius), T, COLORS["point"], 1.0, {**info, "marker": True})
        else:
            self._draw_shape(path, o.geometry, T, COLORS["obstacle"], 0.8, info)

    def draw_scene(self, scene: Scene | None = None) -> "Viewer":
        """(Re)draw every obstacle of the scene (or of a new ``scene``) at its current pose."""
        if scene is not None:
            self.scene = scene
            self._collision = None
        self.delete(OBSTACLES)
        for o in self.scene:
            self._draw_obstacle(o)
        return self

    def update_obstacles(self) -> "Viewer":
        """Move the drawn obstacles to the scene's current poses (after ``scene.set_time(t)``)."""
        for o in self.scene:
            path = f"{OBSTACLES}/{_safe(o.name)}"
            if o.kind != "halfspace" and path in self.objects:
                self._place(path, self._obstacle_pose(o))
        return self

    # -- fields: witness points, targets, goal ---------------------------------------------------
    def _collision_model(self) -> CollisionModel:
        if self._collision is None:
            self._collision = CollisionModel(self.robot, self.scene)
        return self._collision

    def show_distances(
        self,
        source=None,
        *,
        max_distance: float | None = None,  # [m] draw only pairs closer than this (None: all)
        kinds: Iterable[str] = ("obstacle",),
        radius: float = 0.005,  # [m] witness point markers
    ) -> Distances:
        """Draw the witness points and the nearest-point segments of the arm's pairs.

        ``source`` is a :class:`~alpha5_planner.collision.Distances` (e.g. from
        ``CollisionModel(robot, scene).distances(q)``), a configuration ``q`` [rad] (distances
        computed here against the viewer's scene), or None (the shown configuration). Pairs of
        the given ``kinds`` ("obstacle", "self") closer than ``max_distance`` are drawn: a red
        point on the arm, a blue point on the obstacle (or other link) and a yellow segment.
        These are the points the thesis's repulsive field pushes on. Returns the distances.
        """
        kinds = tuple(kinds)
        bad = [k for k in kinds if k not in ("obstacle", "self")]
        if bad:
            raise ViewerError(f"unknown pair kind {bad[0]!r}; kinds are 'obstacle' and 'self'")
        if source is None:
            if self.q is None:  # pragma: no cover - set in __init__
                raise ViewerError("no configuration shown yet")
            source = self.q
        if isinstance(source, Distances):
            D = source
        else:
            D = self._collision_model().distances(self.robot.check_q(source, within_limits=False))
        self.delete(DISTANCES)
        segs = []
        for k, p in enumerate(D.pairs):
            if p.kind not in kinds or (max_distance is not None and D.distance[k] > max_distance):
                continue
            node = f"{DISTANCES}/{_safe(p.arm_name)}--{_safe(p.other_name)}"
            info = {"pair": (p.arm_name, p.other_name), "distance": float(D.distance[k]), "kind": p.kind}
            sphere = coal.Sphere(radius)
            self._draw_shape(f"{node}/arm_point", sphere, _homogeneous(np.eye(3), D.point_arm[k]), COLORS["witness_arm"], 1.0, info)
            self._draw_shape(f"{node}/other_point", sphere, _homogeneous(np.eye(3), D.point_other[k]), COLORS["witness_other"], 1.0, info)
            segs += [D.point_arm[k], D.point_other[k]]
        if segs:
            self._draw_line(f"{DISTANCES}/segments", np.array(segs), COLORS["segment"], segments=True)
        return D

    def show_targets(self, targets, *, names: Iterable[str] | None = None, radius: float = 0.01, color=None) -> "Viewer":
        """Draw attractive targets: points (K, 3) [m], or a mapping name -> point."""
        if isinstance(targets, Mapping):
            names, pts = list(targets), list(targets.values())
        else:
            pts = list(np.atleast_2d(np.asarray(targets, dtype=float)))
            names = list(names) if names is not None else [f"target_{i}" for i in range(len(pts))]
        pts = np.asarray(pts, dtype=float).reshape(-1, 3) if len(pts) else np.zeros((0, 3))
        if len(names) != len(pts) or not np.all(np.isfinite(pts)):
            raise ViewerError(f"targets must be finite points (K, 3) in metres with one name each, got {len(pts)} points and {len(names)} names")
        c = COLORS["target"] if color is None else _rgb_int(color)
        self.delete(TARGETS)
        for n, p in zip(names, pts):
            self._draw_shape(f"{TARGETS}/{_safe(n)}", coal.Sphere(radius), _homogeneous(np.eye(3), p), c, 0.9, {"target": n})
        return self

    def show_frames(self, frames: Iterable[str] = ("dh1", "dh2", "dh3", "dh4", "ee", "jaw_tip"), *, q=None, scale: float = 0.04) -> "Viewer":
        """Draw the axes of robot frames (x red, y green, z blue; ``scale`` [m] long) at ``q``
        [rad] (default: the shown configuration). Unknown frames raise FrameNotFoundError."""
        q = self.q if q is None else self.robot.check_q(q, within_limits=False)
        kin = Kinematics(self.robot).update(q)
        frames = list(frames)
        poses = {f: kin.frame_pose(f).homogeneous for f in frames}  # unknown names raise here
        g = self._mc.geometry
        self.delete(FRAMES)
        for f, T in poses.items():
            path = f"{FRAMES}/{_safe(f)}"
            self._set_object(path, g.triad(scale).geometry, g.LineBasicMaterial(vertexColors=True), obj_cls=g.LineSegments)
            self.objects[path] = DrawnObject(path, "triad", {"frame": f, "scale": float(scale)}, 0xFFFFFF)
            self._place(path, T)
        return self

    def show_goal(self, q_goal, *, frames: Iterable[str] = ("dh1", "dh2", "dh3", "ee"), ghost: bool = True, opacity: float = 0.25) -> "Viewer":
        """Show a goal configuration [rad]: its frame origins as targets (the thesis's
        attractive field pulls each joint-frame origin to these) and a translucent ghost arm."""
        q_goal = self.robot.check_q(q_goal, name="q_goal", within_limits=False)
        kin = Kinematics(self.robot).update(q_goal)
        self.show_targets({f: kin.frame_position(f) for f in frames})
        self.delete(GOAL)
        if ghost:
            self._draw_arm(GOAL, color=COLORS["goal"], opacity=opacity, q=None)
            for path, T in zip(self._arm_paths(GOAL), self._arm_placements(q_goal)):
                self._place(path, T)
        return self

    def show_trace(self, motion, name: str = "trace", *, frame: str = "ee", color=None, step: float = 0.02) -> np.ndarray:
        """Draw the path of a robot ``frame`` along a motion as a line ``alpha5/traces/<name>``.

        ``motion`` is a PlanResult, an (N, 4) path or a Trajectory; a path is followed along its
        straight joint-space segments, subdivided every ``step`` [rad]. Returns the points
        (M, 3) [m]. Colours come from :data:`TRACE_PALETTE` in turn unless given.
        """
        self.robot.frame_id(frame)
        _, q, _ = self._motion(motion, None)
        if not (step > 0):
            raise ViewerError(f"step must be a positive number of radians, got {step!r}")
        dense = [q[:1]]
        for a, b in zip(q[:-1], q[1:]):
            n = max(1, int(math.ceil(np.abs(b - a).max() / step)))
            dense.append(a + np.linspace(0.0, 1.0, n + 1)[1:, None] * (b - a))
        pts = np.array([self._kin.update(qq, check=False).frame_position(frame) for qq in np.vstack(dense)])
        path = f"{TRACES}/{_safe(name)}"
        if color is None:
            used = sum(1 for p in self.objects if p.startswith(TRACES + "/") and p != path)
            c = TRACE_PALETTE[used % len(TRACE_PALETTE)]
        else:
            c = _rgb_int(color)
        self.delete(path)
        self._draw_line(path, pts, c, info={"frame": frame, "name": name})
        return pts

    # -- animation ---------------------------------------------------------------------------------
    def _motion(self, motion, times) -> tuple[np.ndarray, np.ndarray, Any]:
        """(t, q, evaluator) of a PlanResult, a Trajectory or an (N, 4) path."""
        if hasattr(motion, "t") and hasattr(motion, "q") and hasattr(motion, "evaluate"):  # Trajectory
            if times is not None:
                raise ViewerError("a Trajectory carries its own times; do not pass times")
            t = np.asarray(motion.t, dtype=float)
            return t - t[0], np.asarray(motion.q, dtype=float), lambda ts: motion.evaluate(ts + t[0])[0]
        path = np.asarray(motion.path if hasattr(motion, "path") else motion, dtype=float)
        if path.ndim != 2 or path.shape[1] != P.NQ or len(path) == 0:
            raise ConfigurationError(f"a path must be N >= 1 joint vectors of 4 values [rad], got shape {path.shape}")
        if not np.all(np.isfinite(path)):
            raise ConfigurationError("the path has non-finite values")
        if times is None:
            t = path_timing(path, self.robot.v_max)
        else:
            t = np.asarray(times, dtype=float)
            if t.shape != (len(path),) or np.any(np.diff(t) < 0) or not np.all(np.isfinite(t)):
                raise ViewerError(f"times must be {len(path)} finite non-decreasing values [s], one per waypoint")
            t = t - t[0]
        return t, path, None

    def animate(
        self,
        motion,
        *,
        times=None,
        duration: float | None = None,  # [s] stretch the motion to this length (None: its own)
        fps: float = 30.0,  # [1/s]
        trace: str | None = "ee",
        play: bool = True,
        repetitions: int = 1,
        time_offset: float = 0.0,  # [s] scene time at the start (for moving obstacles)
        commanded=None,
        obstacle_tracks: dict | None = None,
    ) -> AnimationRecord:
        """Animate the arm along a path or a timed trajectory, with the end-effector trace.

        ``motion`` is a :class:`~alpha5_planner.planning.PlanResult`, an (N, 4) path [rad] or a
        :class:`~alpha5_planner.trajectory.Trajectory`. A path is timed at the rated joint
        speeds (:func:`path_timing`) unless ``times`` [s] are given; ``duration`` rescales
        either. Moving obstacles of the scene move with the clip (their scene time is
        ``time_offset`` + clip time). ``trace`` names the frame whose path is drawn as a line
        (None: no trace). ``commanded`` is an optional second (F, 4) configuration series at the
        same frames, shown as a translucent arm (see :meth:`animate_recording`).
        ``obstacle_tracks`` maps obstacle names to ``(times (M,) [s], positions (M, 3) [m])``
        (scene time): those obstacles follow the track, interpolated at each frame, instead of
        their scene velocity (e.g. obstacles a perception callback moved during a reactive run).
        """
        if not (np.isfinite(fps) and fps > 0):
            raise ViewerError(f"fps must be a positive number of frames per second, got {fps!r}")
        t, q, evaluate = self._motion(motion, times)
        total = float(t[-1])
        if duration is not None:
            if not (np.isfinite(duration) and duration > 0):
                raise ViewerError(f"duration must be a positive number of seconds, got {duration!r}")
            scale = duration / total if total > 0 else 1.0
            t, total = t * scale, float(duration)
        else:
            scale = 1.0
        n = max(2, int(math.ceil(total * fps - 1e-9)) + 1)
        ft = np.arange(n) / fps
        ft[-1] = min(ft[-1], total) if total > 0 else ft[-1]
        if evaluate is not None:
            fq = evaluate(np.clip(ft / scale, 0.0, t[-1] / scale))
        elif len(q) == 1 or total == 0:
            fq = np.repeat(q[:1], n, axis=0) if total == 0 else np.column_stack([np.interp(ft, t, q[:, j]) for j in range(P.NQ)])
        else:
            fq = np.column_stack([np.interp(ft, t, q[:, j]) for j in range(P.NQ)])
        cmd = None
        if commanded is not None:
            cmd = np.asarray(commanded, dtype=float)
            if cmd.shape != fq.shape:
                raise ViewerError(f"commanded must have one configuration per frame, shape {fq.shape}, got {cmd.shape}")
        anim = self._mc.animation.Animation(default_framerate=fps)
        root = self._mc.path.Path(("meshcat",))
        arm_paths = self._arm_paths(ARM)
        tracks = list(arm_paths)
        tracked = {}
        for name, (tt, pp) in (obstacle_tracks or {}).items():
            o = self.scene.obstacle(name)  # a clear error for an unknown name
            tt, pp = np.asarray(tt, dtype=float), np.asarray(pp, dtype=float)
            if o.kind != "halfspace" and len(tt):
                tracked[name] = np.column_stack([np.interp(time_offset + ft, tt, pp[:, j]) for j in range(3)])
        moving = [o for o in self.scene if (o.moving or o.name in tracked) and o.kind != "halfspace"]
        obstacle_positions = {
            o.name: tracked[o.name] if o.name in tracked else np.array([o.position_at(time_offset + tt) for tt in ft])
            for o in moving
        }
        if cmd is not None:
            if COMMANDED not in {p.rsplit("/", 1)[0] for p in self.objects}:
                self._draw_arm(COMMANDED, color=COLORS["commanded"], opacity=0.3)
            tracks += self._arm_paths(COMMANDED)
        tracks += [f"{OBSTACLES}/{_safe(o.name)}" for o in moving]
        for k in range(n):
            frame = self._mc.animation.AnimationFrameVisualizer(anim, root, k)
            for path, T in zip(arm_paths, self._arm_placements(fq[k])):
                frame[path].set_transform(T @ _Y_TO_Z if self.objects[path].shape == "cylinder" else T)
            if cmd is not None:
                for path, T in zip(self._arm_paths(COMMANDED), self._arm_placements(cmd[k])):
                    frame[path].set_transform(T @ _Y_TO_Z if self.objects[path].shape == "cylinder" else T)
            for o in moving:
                frame[f"{OBSTACLES}/{_safe(o.name)}"].set_transform(self._obstacle_pose(o, obstacle_positions[o.name][k]))
        trace_pts = None
        self.delete(TRACE)
        if trace is not None:
            self.robot.frame_id(trace)  # a clear error for an unknown frame
            trace_pts = np.array([self._kin.update(qq, check=False).frame_position(trace) for qq in fq])
            self._draw_line(TRACE, trace_pts, COLORS["trace"], info={"frame": trace})
        self.set_configuration(fq[0])
        if cmd is not None:
            for path, T in zip(self._arm_paths(COMMANDED), self._arm_placements(cmd[0])):
                self._place(path, T)
        for o in moving:
            self._place(f"{OBSTACLES}/{_safe(o.name)}", self._obstacle_pose(o, obstacle_positions[o.name][0]))
        self._send(self._mc.commands.SetAnimation(anim, play=play, repetitions=int(repetitions)))
        self.animation = AnimationRecord(ft, fq, float(fps), tuple(tracks), trace_pts, obstacle_positions)
        return self.animation

    def animate_recording(self, csv_path, scene: Scene | None = None, *, fps: float = 30.0, show_commanded: bool = True, **kwargs) -> AnimationRecord:
        """Replay a recorded run (CSV ``t,cmd_base,...,meas_base,...``, see :func:`read_recording`).

        The measured arm moves as recorded; the commanded one (if the file has it and
        ``show_commanded``) moves alongside, translucent; obstacles of ``scene`` (default the
        viewer's) move as their velocities say at the recording's times. Other keyword
        arguments go to :meth:`animate`.
        """
        t, meas, cmd = read_recording(csv_path)
        if scene is not None:
            self.draw_scene(scene)
        log = Path(csv_path).with_suffix("")
        log = log.with_name(log.name + ".obstacles.csv")
        if log.is_file() and "obstacle_tracks" not in kwargs:
            kwargs["obstacle_tracks"] = {k: v for k, v in read_obstacle_log(log).items() if k in self.scene}
        commanded = None
        if show_commanded and cmd is not None:
            n = max(2, int(math.ceil((t[-1] - t[0]) * fps - 1e-9)) + 1)
            ft = np.minimum(t[0] + np.arange(n) / fps, t[-1])
            commanded = np.column_stack([np.interp(ft, t, cmd[:, j]) for j in range(P.NQ)])
        return self.animate(meas, times=t, fps=fps, time_offset=float(t[0]), commanded=commanded, **kwargs)

    # -- output ------------------------------------------------------------------------------------
    def static_html(self, title: str = "alpha5_planner") -> str:
        """A standalone HTML page of everything drawn (the animation included).

        Built from the viewer's own record, so it needs no server; open it in any browser.
        """
        import os

        js = Path(os.path.dirname(self._mc.__file__)) / "viewer" / "dist" / "main.min.js"
        cmds = []
        paths = list(dict.fromkeys([*self._rec_props, *self._rec_objects, *self._rec_transforms]))
        for p in paths:  # object, then its properties, then its transform (as meshcat's server)
            if p in self._rec_objects:
                cmds.append(_command_js(self._rec_objects[p]))
            for packed in self._rec_props.get(p, {}).values():
                cmds.append(_command_js(packed))
            if p in self._rec_transforms:
                cmds.append(_command_js(self._rec_transforms[p]))
        if self._rec_animation is not None:
            cmds.append(_command_js(self._rec_animation))
        import html as _html

        return _HTML.format(title=_html.escape(title), mainjs=js.read_text(), commands="".join(cmds))

    def save_html(self, path, title: str = "alpha5_planner") -> Path:
        """Write :meth:`static_html` to ``path``; returns the path."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(self.static_html(title), encoding="utf-8")
        return path

    def render_static(self, height: int = 400):
        """The static page in a notebook cell (an interactive 3D snapshot; works with a remote
        kernel and without a server)."""
        from IPython.display import HTML

        doc = self.static_html().replace("&", "&amp;").replace('"', "&quot;")
        return HTML(
            f'<div style="height: {int(height)}px; width: 100%; overflow-x: auto; overflow-y: hidden; resize: both">'
            f'<iframe srcdoc="{doc}" style="width: 100%; height: 100%; border: none"></iframe></div>'
        )

    def jupyter_cell(self, height: int = 400):
        """The live viewer in a notebook cell (the last expression of the cell).

        Without a server (``server=False``) this is :meth:`render_static`.
        """
        if self._window is None:
            return self.render_static(height)
        from IPython.display import HTML

        return HTML(
            f'<div style="height: {int(height)}px; width: 100%; overflow-x: auto; overflow-y: hidden; resize: both">'
            f'<iframe src="{self.url()}" style="width: 100%; height: 100%; border: none"></iframe></div>'
        )


__all__ = [
    "Viewer",
    "DrawnObject",
    "AnimationRecord",
    "ViewerError",
    "path_timing",
    "read_recording",
    "load_plan_path",
    "capsule_mesh",
    "decode_static_commands",
]
