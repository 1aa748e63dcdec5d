"""Scenes: the obstacles around the arm, as Coal shapes with poses (and velocities).

World frame = the arm's base frame (datasheet frame 0); metres and radians. A scene loads from
TOML::

    [[obstacles]]
    name = "dead_fish"
    type = "sphere"            # point | sphere | box | cylinder | capsule | halfspace | mesh | pointcloud
    position = [0.0, -0.02, 0.293]
    radius = 0.03              # sphere, cylinder, capsule
    # size = [x, y, z]         # box, full extents
    # length = 0.2             # cylinder, capsule: full length along the local z axis
    # rpy = [0.0, 0.0, 0.0]    # optional orientation
    # normal = [0, 0, 1]       # halfspace: the solid is normal . x <= offset
    # offset = -0.25
    # file = "tank.stl"        # mesh, relative to the scene file
    # scale = 1.0              # mesh, pointcloud: metres per file unit (e.g. 0.001 for mm)
    # resolution = 0.01        # pointcloud: octree voxel [m]; file = .npy / .ply / .pcd (see scene/octree.py)
    # velocity = [vx, vy, vz]  # optional: moves in a straight line from position at t = 0 [m/s]
    # until = 4.0              # optional: stops moving after this time [s]

A scene may be written in the tank's frame instead (z up), with the arm on a vehicle: an optional
``[vehicle]`` table gives the vehicle's pose there and the mount's fixed transform from the
vehicle to the arm's base (see :func:`vehicle_base_pose`)::

    [vehicle]
    pose = [1.2, 0.8, 0.13, 0.5]   # x, y, z [m], yaw [rad]; or x, y, z, roll, pitch, yaw
    # mount = [0.41, 0.0, -0.09, 0.0, 0.0, 0.0]   # vehicle -> arm base (default DEFAULT_MOUNT)
    # body = [0.46, 0.34, 0.26]   # the vehicle's box [m], centred on its frame (default DEFAULT_BODY)

:meth:`Scene.from_toml` then returns the scene re-expressed in the arm's base frame (every
obstacle, half-spaces and moving ones included, the fish and the drop; the vehicle's body added as
the box ``vehicle_body``), so every command plans as before; ``frame="tank"`` keeps it as written.
:meth:`Scene.in_base_frame` does the same for any base pose.

A :class:`Scene` can move an obstacle without rebuilding anything: collision models that use the
scene see the new pose at their next query (they compare the scene's ``version``).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

import coal
import numpy as np

from ..exceptions import ObstacleNotFoundError, SceneError

try:  # Python 3.11+
    import tomllib
except ModuleNotFoundError:  # pragma: no cover
    import tomli as tomllib

#: Obstacle types and the fields each needs (beyond name, type and position).
REQUIRED_FIELDS: dict[str, tuple[str, ...]] = {
    "point": (),
    "sphere": ("radius",),
    "box": ("size",),
    "cylinder": ("radius", "length"),
    "capsule": ("radius", "length"),
    "halfspace": ("normal", "offset"),
    "mesh": ("file",),
    "pointcloud": ("file", "resolution"),  # alpha5_planner.scene.pointcloud: a Coal octree of the file's points
}
#: Fields only some types take (``scale``: metres per file unit, so only types read from a file).
KIND_OPTIONAL_FIELDS: dict[str, tuple[str, ...]] = {"pointcloud": ("q", "self_margin", "scale"), "mesh": ("scale",)}
OPTIONAL_FIELDS = ("rpy", "velocity", "until")
OBSTACLE_TYPES = tuple(REQUIRED_FIELDS)


def rpy_matrix(rpy) -> np.ndarray:
    """``Rz(yaw) Ry(pitch) Rx(roll)`` (the URDF convention)."""
    r, p, y = (float(v) for v in rpy)
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def _vec(name: str, fieldname: str, value, n: int = 3) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as e:
        raise SceneError(f"obstacle {name!r}: field {fieldname!r} must be {n} numbers, got {value!r}") from e
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise SceneError(f"obstacle {name!r}: field {fieldname!r} must be {n} finite numbers, got {value!r}")
    return arr


#: Largest extent an obstacle may have (a radius, a length, a box side) [m], and farthest it may
#: stand from the arm's base (a position, a half-space's offset) [m]: a tank is a few metres, and
#: absurd values (``radius = 1e300``) only overflow the geometry library's arithmetic.
MAX_EXTENT = 100.0
MAX_DISTANCE = 1000.0
#: Fastest an obstacle may move [m/s].
MAX_SPEED = 100.0


def _positive(name: str, fieldname: str, value) -> float:
    v = _finite(name, fieldname, value, "a positive number of metres")
    if not 0 < v <= MAX_EXTENT:
        raise SceneError(
            f"obstacle {name!r}: field {fieldname!r} must be a positive number of metres up to {MAX_EXTENT:g}, got {value!r}"
        )
    return v


def _bounded(name: str, fieldname: str, arr: np.ndarray, bound: float, unit: str) -> np.ndarray:
    if np.max(np.abs(arr)) > bound:
        raise SceneError(
            f"obstacle {name!r}: field {fieldname!r} must have each component within {bound:g} {unit} of zero, got {arr.tolist()!r}"
        )
    return arr


def _finite(name: str, fieldname: str, value, what: str = "a number", minimum: float | None = None) -> float:
    """A finite float (>= ``minimum`` if given), or SceneError naming the field and what is allowed."""
    ok = isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, bool)
    v = float(value) if ok else float("nan")
    if not (math.isfinite(v) and (minimum is None or v >= minimum)):
        raise SceneError(f"obstacle {name!r}: field {fieldname!r} must be {what}, got {value!r}")
    return v


#: Largest mesh file an obstacle may load [bytes]: Coal builds a BVH of every triangle (a 48 MB STL
#: took 1.25 GB and 144 s). Decimate the mesh, or raise this limit knowingly.
MAX_MESH_BYTES = 16 * 1024 * 1024


def _mesh_scale(name: str, value) -> np.ndarray:
    """``scale`` of a mesh or point cloud: one positive number (metres per file unit) or three."""
    if isinstance(value, (list, tuple)):
        arr = _vec(name, "scale", value)
        if np.any(arr <= 0):
            raise SceneError(f"obstacle {name!r}: field 'scale' must be positive (metres per file unit), got {value!r}")
        return arr
    v = _finite(name, "scale", value, "a positive number of metres per file unit (e.g. 0.001 for mm), or three")
    if v <= 0:
        raise SceneError(f"obstacle {name!r}: field 'scale' must be a positive number of metres per file unit, got {value!r}")
    return np.full(3, v)


#: The ``scale`` of a file-read obstacle (a mesh, a point cloud): one positive number or three.
parse_scale = _mesh_scale


def _check_mesh_file(name: str, path: Path) -> None:
    if path.is_dir():
        raise SceneError(f"obstacle {name!r}: mesh file {str(path)!r} is a folder")
    size = path.stat().st_size
    if size > MAX_MESH_BYTES:
        raise SceneError(
            f"obstacle {name!r}: mesh file {str(path)!r} is {size / 2**20:.1f} MB, more than the {MAX_MESH_BYTES / 2**20:.0f} MB "
            "limit (alpha5_planner.scene.MAX_MESH_BYTES): decimate it (a tank wall needs a few thousand triangles)"
        )


@dataclass(frozen=True, eq=False)
class Obstacle:
    """One obstacle: a Coal shape with a pose, optionally moving in a straight line.

    Build with the class methods (:meth:`sphere`, :meth:`box`, ...) or :meth:`from_dict`.

    Attributes:
        name: unique within a scene.
        kind: one of :data:`OBSTACLE_TYPES`.
        geometry: the Coal collision shape (in the obstacle's local frame).
        position: [m] at t = 0.
        rotation: 3x3, local -> world.
        velocity: [m/s], constant, or zero.
        until: [s] time after which a moving obstacle stays where it is (None: never stops).
        spec: the fields it was built from (for writing TOML back and for the viewer).
    """

    name: str
    kind: str
    geometry: Any
    position: np.ndarray
    rotation: np.ndarray = field(default_factory=lambda: np.eye(3))
    velocity: np.ndarray = field(default_factory=lambda: np.zeros(3))
    until: float | None = None
    spec: dict = field(default_factory=dict)

    # -- construction --------------------------------------------------------------------
    @classmethod
    def from_dict(cls, d: dict, base_dir: Path | None = None) -> "Obstacle":
        """An obstacle from a TOML table (see the module docstring for the fields)."""
        if not isinstance(d, dict):
            raise SceneError(f"an obstacle must be a table of fields, got {d!r}")
        name = d.get("name")
        if not isinstance(name, str) or not name:
            raise SceneError(f"an obstacle has no 'name' (a non-empty string); its fields are {sorted(d)}")
        kind = d.get("type")
        if kind is None:
            raise SceneError(f"obstacle {name!r}: missing field 'type' (one of {', '.join(OBSTACLE_TYPES)})")
        if kind not in REQUIRED_FIELDS:
            raise SceneError(f"obstacle {name!r}: unknown type {kind!r}; types are: {', '.join(OBSTACLE_TYPES)}")
        needs_position = kind not in ("halfspace", "pointcloud")
        missing = [f for f in (("position",) if needs_position else ()) + REQUIRED_FIELDS[kind] if f not in d]
        if missing:
            raise SceneError(f"obstacle {name!r} ({kind}): missing field {missing[0]!r}; a {kind} needs {', '.join((('position',) if needs_position else ()) + REQUIRED_FIELDS[kind])}")
        allowed = {"name", "type", "position", *REQUIRED_FIELDS[kind], *OPTIONAL_FIELDS, *KIND_OPTIONAL_FIELDS.get(kind, ())}
        unknown = sorted(set(d) - allowed)
        if unknown:
            raise SceneError(f"obstacle {name!r} ({kind}): unknown field {unknown[0]!r}; allowed: {', '.join(sorted(allowed))}")
        if kind == "halfspace":
            for f in ("position", "rpy", "velocity", "until"):
                if f in d:
                    raise SceneError(
                        f"obstacle {name!r} (halfspace): field {f!r} is not allowed; a half-space is fixed by its "
                        "normal and offset (the solid is normal . x <= offset) and does not move"
                    )
        if "until" in d and "velocity" not in d:
            raise SceneError(
                f"obstacle {name!r}: field 'until' (when a moving obstacle stops) needs a 'velocity' [m/s]; "
                "give both, or neither for a fixed obstacle"
            )
        position = _bounded(name, "position", _vec(name, "position", d.get("position", (0.0, 0.0, 0.0))), MAX_DISTANCE, "m")
        rotation = rpy_matrix(_vec(name, "rpy", d["rpy"])) if "rpy" in d else np.eye(3)
        velocity = _bounded(name, "velocity", _vec(name, "velocity", d["velocity"]), MAX_SPEED, "m/s") if "velocity" in d else np.zeros(3)
        until = None
        if "until" in d:
            until = _finite(name, "until", d["until"], "a time >= 0 s (a number)", 0.0)
        spec = dict(d)
        if kind == "point":
            geometry = coal.Sphere(0.0)
        elif kind == "sphere":
            geometry = coal.Sphere(_positive(name, "radius", d["radius"]))
        elif kind == "box":
            size = _vec(name, "size", d["size"])
            if np.any(size <= 0) or np.any(size > MAX_EXTENT):
                raise SceneError(
                    f"obstacle {name!r}: field 'size' must be 3 positive extents in metres, each up to {MAX_EXTENT:g}, got {d['size']!r}"
                )
            geometry = coal.Box(*size)
        elif kind == "cylinder":
            geometry = coal.Cylinder(_positive(name, "radius", d["radius"]), _positive(name, "length", d["length"]))
        elif kind == "capsule":
            geometry = coal.Capsule(_positive(name, "radius", d["radius"]), _positive(name, "length", d["length"]))
        elif kind == "halfspace":
            normal = _vec(name, "normal", d["normal"])
            norm = np.linalg.norm(normal)
            if norm == 0:
                raise SceneError(f"obstacle {name!r}: field 'normal' must be a non-zero vector")
            offset = _finite(name, "offset", d["offset"], "a finite number of metres")
            if abs(offset) > MAX_DISTANCE:
                raise SceneError(f"obstacle {name!r}: field 'offset' must be within {MAX_DISTANCE:g} m of zero, got {d['offset']!r}")
            normal = normal / norm
            geometry = coal.Halfspace(normal, offset)
            spec["normal"], spec["offset"] = normal.tolist(), offset
        elif kind == "pointcloud":
            from .octree import pointcloud_geometry

            if "velocity" in d:
                raise SceneError(f"obstacle {name!r}: a point cloud is sensed where it is; it takes no 'velocity'")
            geometry = pointcloud_geometry(spec, name, base_dir, position, rotation,
                                           scale=parse_scale(name, spec.get("scale", 1.0)))
        else:  # mesh
            if not isinstance(d["file"], str) or not d["file"]:
                raise SceneError(f"obstacle {name!r}: field 'file' must be the mesh's file name (a string), got {d['file']!r}")
            path = Path(d["file"])
            if not path.is_absolute() and base_dir is not None:
                path = base_dir / path
            if not path.is_file() and not path.is_dir():
                raise SceneError(f"obstacle {name!r}: mesh file {str(path)!r} does not exist")
            scale = _mesh_scale(name, d.get("scale", 1.0))
            _check_mesh_file(name, path)
            try:
                geometry = coal.MeshLoader().load(str(path), scale)
            except Exception as e:  # Coal raises a bare RuntimeError for unreadable files
                raise SceneError(f"obstacle {name!r}: cannot read mesh file {str(path)!r}: {e}") from e
            spec["file"] = str(path)
        return cls(name, kind, geometry, position, rotation, velocity, until, spec)

    @classmethod
    def point(cls, name: str, position) -> "Obstacle":
        return cls.from_dict({"name": name, "type": "point", "position": list(position)})

    @classmethod
    def sphere(cls, name: str, position, radius: float, **extra) -> "Obstacle":
        return cls.from_dict({"name": name, "type": "sphere", "position": list(position), "radius": radius, **extra})

    @classmethod
    def box(cls, name: str, position, size, rpy=None, **extra) -> "Obstacle":
        d = {"name": name, "type": "box", "position": list(position), "size": list(size), **extra}
        if rpy is not None:
            d["rpy"] = list(rpy)
        return cls.from_dict(d)

    @classmethod
    def cylinder(cls, name: str, position, radius: float, length: float, rpy=None, **extra) -> "Obstacle":
        d = {"name": name, "type": "cylinder", "position": list(position), "radius": radius, "length": length, **extra}
        if rpy is not None:
            d["rpy"] = list(rpy)
        return cls.from_dict(d)

    @classmethod
    def capsule(cls, name: str, position, radius: float, length: float, rpy=None, **extra) -> "Obstacle":
        d = {"name": name, "type": "capsule", "position": list(position), "radius": radius, "length": length, **extra}
        if rpy is not None:
            d["rpy"] = list(rpy)
        return cls.from_dict(d)

    @classmethod
    def halfspace(cls, name: str, normal, offset: float) -> "Obstacle":
        return cls.from_dict({"name": name, "type": "halfspace", "normal": list(normal), "offset": offset})

    @classmethod
    def floor(cls, z: float, name: str = "floor") -> "Obstacle":
        """The floor as a half-space: everything below height ``z`` [m] is solid."""
        return cls.halfspace(name, (0.0, 0.0, 1.0), z)

    # -- motion ----------------------------------------------------------------------------
    @property
    def moving(self) -> bool:
        return bool(np.any(self.velocity != 0.0))

    def position_at(self, t: float) -> np.ndarray:
        """Position at time ``t`` [s] along its straight-line motion."""
        if not self.moving:
            return self.position.copy()
        tt = max(0.0, t if self.until is None else min(t, self.until))
        return self.position + tt * self.velocity

    def velocity_at(self, t: float) -> np.ndarray:
        if self.until is not None and t >= self.until:
            return np.zeros(3)
        return self.velocity.copy()

    def to_dict(self) -> dict:
        d = {k: v for k, v in self.spec.items() if not k.startswith("_")}  # "_..." are load-time notes
        if self.kind != "halfspace":
            d["position"] = [float(v) for v in self.position]
        return d


#: The scene file's tables the scene keeps for the task room without reading their meaning:
#: ``[[fish]]`` (an array of tables) and ``[drop]`` (one table, ``position``). They are
#: :attr:`Scene.tables`, plain data whatever is imported; the task room reads them
#: (:func:`alpha5_planner.task.scene_fish`, :func:`alpha5_planner.task.scene_drop`).
TASK_TABLES = ("fish", "drop")


class Scene:
    """The obstacles around the arm. Obstacles move with :meth:`move`; nothing is rebuilt."""

    def __init__(self, obstacles: Iterable[Obstacle] = (), *, name: str = "scene", fish=(), drop=None,
                 tables: dict | None = None, vehicle=None):
        """``tables``: the task's tables as read (:data:`TASK_TABLES`, plain data). ``fish`` (tables, or
        objects with ``to_json()``: a :class:`~alpha5_planner.task.pick.Fish`) and ``drop`` (a point [m])
        are stored among them as plain tables too."""
        self.name = name
        #: the ``[vehicle]`` table of a scene in the tank's frame (pose, mount, body as arrays), else None
        self.vehicle = vehicle
        #: for a scene loaded from a tank-frame file and re-expressed in the base frame: the scene as written
        self.tank = None
        #: the task's tables (``alpha5 pick``): ``tables["fish"]`` the fish to pick, a list of plain
        #: tables as in the file; ``tables["drop"]`` where to drop them, ``{"position": [x, y, z]}``
        self.tables: dict[str, Any] = copy.deepcopy(dict(tables or {}))
        if fish:
            self.tables["fish"] = [_fish_table(f) for f in fish]
        if drop is not None:
            self.tables["drop"] = {"position": np.asarray(drop, dtype=float).tolist()}
        self._obstacles: dict[str, Obstacle] = {}
        self._poses: dict[str, tuple[np.ndarray, np.ndarray]] = {}
        self.version = 0
        self.time = 0.0
        for o in obstacles:
            self.add(o)

    # -- contents --------------------------------------------------------------------------
    @property
    def obstacles(self) -> tuple[Obstacle, ...]:
        return tuple(self._obstacles.values())

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self._obstacles)

    def __len__(self) -> int:
        return len(self._obstacles)

    def __iter__(self):
        return iter(self._obstacles.values())

    def __contains__(self, name: str) -> bool:
        return name in self._obstacles

    def obstacle(self, name: str) -> Obstacle:
        try:
            return self._obstacles[name]
        except KeyError:
            raise ObstacleNotFoundError(
                f"no obstacle named {name!r} in scene {self.name!r}; obstacles are: {', '.join(self._obstacles) or '(none)'}"
            ) from None

    def add(self, obstacle: Obstacle) -> Obstacle:
        if obstacle.name in self._obstacles:
            raise SceneError(f"scene {self.name!r} already has an obstacle named {obstacle.name!r}")
        self._obstacles[obstacle.name] = obstacle
        self._poses[obstacle.name] = (obstacle.position_at(self.time), obstacle.rotation.copy())
        self.version += 1
        return obstacle

    def remove(self, name: str) -> None:
        self.obstacle(name)
        del self._obstacles[name], self._poses[name]
        self.version += 1

    # -- poses -----------------------------------------------------------------------------
    def pose(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """Current (position, rotation) of an obstacle (copies)."""
        self.obstacle(name)
        p, R = self._poses[name]
        return p.copy(), R.copy()

    def move(self, name: str, position, rpy=None) -> None:
        """Place an obstacle at ``position`` [m] (and orientation ``rpy`` [rad]) now."""
        o = self.obstacle(name)
        if o.kind == "halfspace":
            raise SceneError(f"obstacle {name!r} is a half-space; it has no position to move")
        p = _vec(name, "position", position)
        R = rpy_matrix(_vec(name, "rpy", rpy)) if rpy is not None else self._poses[name][1]
        self._poses[name] = (p, R)
        self.version += 1

    def set_time(self, t: float) -> None:
        """Put every moving obstacle where its velocity has taken it at time ``t`` [s]."""
        self.time = float(t)
        changed = False
        for o in self._obstacles.values():
            if o.moving:
                self._poses[o.name] = (o.position_at(t), self._poses[o.name][1])
                changed = True
        if changed:
            self.version += 1

    @property
    def fish(self) -> tuple[dict, ...]:
        """The scene file's ``[[fish]]`` tables as read (plain dicts, each with its ``name``), the same
        whatever module is imported: :func:`alpha5_planner.task.scene_fish` gives them as ``Fish``."""
        return tuple(dict(f) for f in self.tables.get("fish", ()))

    @property
    def drop(self) -> np.ndarray | None:
        """The ``[drop]`` table's position [m] (a float array), or None (:func:`alpha5_planner.task.scene_drop`).
        Set it to a point [x, y, z] [m] (or None) to write the table."""
        d = self.tables.get("drop")
        return None if d is None else np.asarray(d["position"], dtype=float)

    @drop.setter
    def drop(self, position) -> None:
        if position is None:
            self.tables.pop("drop", None)
            return
        p = np.asarray(position, dtype=float)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise SceneError(f"scene {self.name!r}: the drop point must be 3 finite numbers [x, y, z] in metres, got {position!r}")
        self.tables["drop"] = {"position": p.tolist()}

    @property
    def has_moving(self) -> bool:
        return any(o.moving for o in self._obstacles.values())

    def copy(self) -> "Scene":
        s = Scene(self._obstacles.values(), name=self.name, tables=self.tables, vehicle=self.vehicle)
        s._poses = {k: (p.copy(), R.copy()) for k, (p, R) in self._poses.items()}
        s.time = self.time
        return s

    # -- files -----------------------------------------------------------------------------
    @classmethod
    def from_dict(cls, data: dict, base_dir: Path | None = None, name: str = "scene") -> "Scene":
        if not isinstance(data, dict):
            raise SceneError("a scene must be a table with an [[obstacles]] array")
        unknown = sorted(set(data) - {"obstacles", "name", "fish", "drop", "vehicle"})
        if unknown:
            raise SceneError(f"scene {name!r}: unknown top-level key {unknown[0]!r}; "
                             "allowed: 'name', 'obstacles', 'fish', 'drop', 'vehicle'")
        obstacles = data.get("obstacles", [])
        if not isinstance(obstacles, list):
            raise SceneError(f"scene {name!r}: 'obstacles' must be an array of tables ([[obstacles]])")
        vehicle = _vehicle_from_dict(data["vehicle"], name) if "vehicle" in data else None
        return cls((Obstacle.from_dict(d, base_dir) for d in obstacles), name=str(data.get("name", name)),
                   tables=_task_from_dict(data, name), vehicle=vehicle)

    @classmethod
    def from_toml(cls, path, frame: str = "base") -> "Scene":
        """Load a scene file (format in the module docstring). Mesh files are relative to it.

        A scene in the tank's frame with a ``[vehicle]`` pose is returned in the arm's base frame
        (its attribute ``tank``: the scene as written) unless ``frame="tank"``."""
        if frame not in ("base", "tank"):
            raise SceneError(f"frame must be 'base' or 'tank', got {frame!r}")
        tank = cls._read_toml(path)
        if frame == "tank" or tank.vehicle is None or tank.vehicle["pose"] is None:
            return tank
        v = tank.vehicle
        base = tank.in_base_frame(vehicle_base_pose(v["pose"], v["mount"]), body=(v["pose"], v["body"]))
        base.tank = tank
        return base

    def in_base_frame(self, base_pose, body=None) -> "Scene":
        """This scene (in the tank's frame) re-expressed in the frame of an arm base at
        ``base_pose`` (see :func:`pose_transform`: [x, y, z, yaw], [x, y, z, roll, pitch, yaw], a
        ``pinocchio.SE3`` or (R, t)); every obstacle at its current pose, moving ones with their
        velocities, the fish and the drop. ``body``: (vehicle pose, size) adds the vehicle's box."""
        return _in_base_frame(self, base_pose, body)

    def transformed(self, rotation, translation, name: str | None = None) -> "Scene":
        """Every obstacle, fish and the drop mapped by ``x' = rotation @ x + translation``."""
        R, t = pose_transform((np.asarray(rotation, float), np.asarray(translation, float)), "the transform")
        return _transformed(self, R, t, name)

    @classmethod
    def _read_toml(cls, path) -> "Scene":
        path = Path(path)
        if path.is_dir():
            raise SceneError(f"scene file {str(path)!r} is a folder; give a .toml file (e.g. examples/tank.toml)")
        if not path.is_file():
            raise SceneError(f"scene file {str(path)!r} does not exist")
        try:
            data = tomllib.loads(path.read_bytes().decode("utf-8"))
        except UnicodeDecodeError as e:
            raise SceneError(f"scene file {str(path)!r} is not UTF-8 text (byte {e.start}); a scene is a TOML file") from None
        except OSError as e:
            raise SceneError(f"cannot read scene file {str(path)!r}: {e.strerror or e}") from None
        except tomllib.TOMLDecodeError as e:
            raise SceneError(f"scene file {str(path)!r} is not valid TOML: {e}") from e
        return cls.from_dict(data, base_dir=path.parent, name=path.stem)

    def to_dict(self) -> dict:
        d = {"name": self.name, "obstacles": [o.to_dict() for o in self._obstacles.values()]}
        d.update(copy.deepcopy({k: v for k, v in self.tables.items() if v}))
        if self.vehicle is not None:
            d["vehicle"] = {k: np.asarray(v, float).tolist() for k, v in self.vehicle.items() if v is not None}
        return d

    def to_toml(self, path) -> None:
        """Write the scene (initial poses) as TOML that :meth:`from_toml` reads back."""

        def val(v):
            if isinstance(v, str):
                return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
            if isinstance(v, (list, tuple, np.ndarray)):
                return "[" + ", ".join(val(x) for x in v) + "]"
            return repr(float(v)) if isinstance(v, (float, np.floating)) else str(v)

        lines = [f"name = {val(self.name)}", ""]
        for o in self._obstacles.values():
            lines.append("[[obstacles]]")
            lines += [f"{k} = {val(v)}" for k, v in o.to_dict().items()]
            lines.append("")
        for f in self.to_dict().get("fish", []):
            lines.append("[[fish]]")
            lines += [f"{k} = {val(v)}" for k, v in f.items()]
            lines.append("")
        if self.drop is not None:
            lines += ["[drop]", f"position = {val(self.drop.tolist())}", ""]
        if self.vehicle is not None:
            lines += ["[vehicle]", *(f"{k} = {val(v)}" for k, v in self.to_dict()["vehicle"].items()), ""]
        Path(path).write_text("\n".join(lines))

    def obstacles_sha256(self) -> str:
        """A digest of the obstacles as built (kind, fields, initial poses; numbers as floats, the
        scene's name and task tables left out): the same for a scene and its :meth:`to_toml` file
        read back, so a plan made in Python can be replayed against its scene file."""
        import hashlib
        import json

        def norm(v):
            if isinstance(v, bool) or v is None or isinstance(v, str):
                return v
            if isinstance(v, dict):
                return {str(k): norm(x) for k, x in v.items()}
            if isinstance(v, (list, tuple, np.ndarray)):
                return [norm(x) for x in v]
            try:
                return round(float(v), 12)
            except (TypeError, ValueError):
                return str(v)

        doc = sorted((norm(o.to_dict()) for o in self._obstacles.values()), key=lambda d: str(d.get("name")))
        return hashlib.sha256(json.dumps(doc, sort_keys=True).encode()).hexdigest()

    def __repr__(self) -> str:
        return f"Scene({self.name!r}, obstacles=[{', '.join(f'{o.name}:{o.kind}' for o in self)}])"


def _fish_table(f) -> dict:
    """A fish as its ``[[fish]]`` table: a table as given, an object by its ``to_json()`` (without the
    grasp point it computes when none was given)."""
    if isinstance(f, dict):
        return dict(f)
    return {k: v for k, v in f.to_json().items() if k != "grasp" or getattr(f, "grasp", None) is not None}


def _task_from_dict(data: dict, name: str) -> dict:
    """The task tables of a scene file, as plain data (:data:`TASK_TABLES`): ``[[fish]]`` (each a
    table, given its ``name`` ``fishK`` if it has none; its fields are read by the task room,
    :meth:`Fish.from_dict <alpha5_planner.task.pick.Fish.from_dict>`) and ``[drop]`` (position, 3
    finite numbers [m]). The scene checks their shape only."""
    fish_t = data.get("fish", [])
    if not isinstance(fish_t, list):
        raise SceneError(f"scene {name!r}: 'fish' must be an array of tables ([[fish]])")
    fish = []
    for k, d in enumerate(fish_t):
        if not isinstance(d, dict):
            raise SceneError(f"a [[fish]] entry must be a table, got {d!r}")
        if "name" not in d:
            d = {**d, "name": f"fish{k}"}
        fish.append(dict(d))
    seen: set = set()
    for d in fish:
        key = d["name"] if isinstance(d["name"], str) else repr(d["name"])
        if key in seen:
            raise SceneError(f"scene {name!r}: two [[fish]] are named {d['name']!r}; each fish needs its own name")
        seen.add(key)
    tables: dict[str, Any] = {"fish": fish} if fish else {}
    drop = data.get("drop")
    if drop is not None:
        if not isinstance(drop, dict) or set(drop) != {"position"}:
            raise SceneError(f"scene {name!r}: [drop] must be a table with one field, position = [x, y, z] (metres)")
        try:
            drop = np.asarray(drop["position"], dtype=float)
        except (TypeError, ValueError):
            drop = np.full(1, np.nan)
        if drop.shape != (3,) or not np.all(np.isfinite(drop)):
            raise SceneError(f"scene {name!r}: [drop] position must be 3 finite numbers [x, y, z] in metres")
        tables["drop"] = {"position": drop.tolist()}
    return tables


# ---------------------------------------------------------------------------------------------
# the tank's frame: a scene re-expressed in the frame of an arm on a vehicle

#: The arm's base in the vehicle's frame (x forward, y left, z up): x, y, z [m], roll, pitch, yaw
#: [rad]. Low under the front of a BlueROV2-class vehicle, the mounting tube (0.17 m with its cap)
#: 1 cm clear of the body's box, the base 0.04 m above the floor when the vehicle rests on it (from
#: there a fish on the floor is graspable 0.10-0.18 m out; with the base 0.12 m up only in a 1-2 cm ring).
DEFAULT_MOUNT = (0.41, 0.0, -0.09, 0.0, 0.0, 0.0)
#: The vehicle's body as a box centred on its frame: length, width, height [m] (a BlueROV2, 0.46 x 0.34 x 0.25).
DEFAULT_BODY = (0.46, 0.34, 0.26)
#: Name of the vehicle's body in a scene re-expressed in the arm's base frame.
VEHICLE_BODY = "vehicle_body"


def pose_transform(pose, what: str = "pose") -> tuple[np.ndarray, np.ndarray]:
    """(R, t) of a pose: [x, y, z, yaw] or [x, y, z, roll, pitch, yaw] (metres, radians; R =
    ``Rz(yaw) Ry(pitch) Rx(roll)``), anything with ``rotation`` and ``translation`` (a
    ``pinocchio.SE3``), or a pair (R, t)."""
    if hasattr(pose, "rotation") and hasattr(pose, "translation"):
        R, t = np.asarray(pose.rotation, float), np.asarray(pose.translation, float)
    elif isinstance(pose, tuple) and len(pose) == 2 and np.shape(pose[0]) == (3, 3):
        R, t = np.asarray(pose[0], float), np.asarray(pose[1], float)
    else:
        try:
            v = np.asarray(pose, dtype=float).ravel()
        except (TypeError, ValueError):
            v = np.full(1, np.nan)
        if v.shape not in ((4,), (6,)) or not np.all(np.isfinite(v)):
            raise SceneError(f"{what} must be 4 finite numbers [x, y, z, yaw] or 6 [x, y, z, roll, pitch, yaw] "
                             f"(metres, radians), got {pose!r}")
        rpy = (0.0, 0.0, v[3]) if len(v) == 4 else v[3:]
        return rpy_matrix(rpy), v[:3].copy()
    if R.shape != (3, 3) or t.shape != (3,) or not (np.all(np.isfinite(R)) and np.all(np.isfinite(t))):
        raise SceneError(f"{what}: a rotation must be 3 x 3 and a translation 3 finite numbers")
    if not np.allclose(R.T @ R, np.eye(3), atol=1e-6) or np.linalg.det(R) < 0:
        raise SceneError(f"{what}: the rotation is not a proper rotation matrix")
    return R, t


def vehicle_base_pose(vehicle_pose, mount=DEFAULT_MOUNT) -> tuple[np.ndarray, np.ndarray]:
    """(R, t) of the arm's base in the tank's frame: the vehicle's pose composed with the mount."""
    Rv, tv = pose_transform(vehicle_pose, "the vehicle's pose")
    Rm, tm = pose_transform(mount, "the mount")
    return Rv @ Rm, Rv @ tm + tv


def rpy_from_matrix(R) -> np.ndarray:
    """(roll, pitch, yaw) with ``rpy_matrix(rpy) == R`` [rad] (roll 0 at pitch +-90 deg)."""
    R = np.asarray(R, dtype=float)
    pitch = math.asin(max(-1.0, min(1.0, -R[2, 0])))
    if abs(R[2, 0]) < 1.0 - 1e-12:
        return np.array([math.atan2(R[2, 1], R[2, 2]), pitch, math.atan2(R[1, 0], R[0, 0])])
    return np.array([0.0, pitch, math.atan2(-R[0, 1], R[1, 1])])


def transform_obstacle(o: Obstacle, R, t) -> Obstacle:
    """``o`` re-expressed by ``x' = R x + t``: its pose at t = 0 and its velocity (a half-space:
    its normal and offset), its fields updated so it writes back to TOML as it now is."""
    import dataclasses

    R, t = np.asarray(R, float), np.asarray(t, float)
    if o.kind == "halfspace":
        n = R @ np.asarray(o.spec["normal"], float)
        return Obstacle.halfspace(o.name, n, float(o.spec["offset"]) + float(n @ t))
    spec = dict(o.spec)
    rot = R @ o.rotation
    if "rpy" in spec or not np.allclose(rot, np.eye(3)):
        spec["rpy"] = rpy_from_matrix(rot).tolist()
    if o.moving:
        spec["velocity"] = (R @ o.velocity).tolist()
    return dataclasses.replace(o, position=R @ o.position + t, rotation=rot, velocity=R @ o.velocity, spec=spec)


def transform_fish(f, R, t):
    """A fish (a ``Fish`` of the task layer, or its raw ``[[fish]]`` table) re-expressed by
    ``x' = R x + t``: its position and grasp point exactly, its yaw from its long axis seen from
    above. A fish is planned lying level, so under a roll or pitch of the base its tilt in the
    base frame is not represented (its ends are off by at most half its length times the tilt's sine)."""
    import dataclasses

    R, t = np.asarray(R, float), np.asarray(t, float)
    raw = isinstance(f, dict)

    def get(k, default=None):
        return f.get(k, default) if raw else getattr(f, k, default)

    yaw = float(get("yaw", 0.0) or 0.0)
    axis = R @ np.array([math.cos(yaw), math.sin(yaw), 0.0])
    new = {"position": R @ np.asarray(get("position"), float) + t, "yaw": math.atan2(axis[1], axis[0])}
    if get("grasp") is not None:
        new["grasp"] = R @ np.asarray(get("grasp"), float) + t
    if raw:
        return {**f, **{k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in new.items()}}
    return dataclasses.replace(f, **new)


def _transformed(scene: Scene, R, t, name: str | None = None) -> Scene:
    drop = scene.drop
    if isinstance(drop, dict):
        drop = {**drop, "position": (R @ np.asarray(drop["position"], float) + t).tolist()}
    elif drop is not None:
        drop = R @ np.asarray(drop, float) + t
    out = Scene(name=scene.name if name is None else name, fish=[transform_fish(f, R, t) for f in scene.fish], drop=drop)
    out.time = scene.time
    for o in scene:
        out.add(transform_obstacle(o, R, t))
        if o.kind != "halfspace":  # where it is now (moved by hand, or by its velocity)
            p, Ro = scene.pose(o.name)
            out._poses[o.name] = (R @ p + t, R @ Ro)
    return out


def _in_base_frame(scene: Scene, base_pose, body=None) -> Scene:
    R, t = pose_transform(base_pose, "the base pose")
    out = _transformed(scene, R.T, -R.T @ t)
    if body is not None:
        vehicle_pose, size = body
        Rb, tb = pose_transform(vehicle_pose, "the vehicle's pose")
        if VEHICLE_BODY in out:
            raise SceneError(f"scene {scene.name!r}: an obstacle is named {VEHICLE_BODY!r}, the name of the vehicle's own body")
        out.add(Obstacle.box(VEHICLE_BODY, R.T @ (tb - t), [float(v) for v in size], rpy=rpy_from_matrix(R.T @ Rb).tolist()))
    return out


def _vehicle_from_dict(d, name: str) -> dict:
    """The ``[vehicle]`` table: pose (optional), mount and body (defaults :data:`DEFAULT_MOUNT`, :data:`DEFAULT_BODY`)."""
    if not isinstance(d, dict):
        raise SceneError(f"scene {name!r}: [vehicle] must be a table with pose, mount and body")
    unknown = sorted(set(d) - {"pose", "mount", "body"})
    if unknown:
        raise SceneError(f"scene {name!r}: [vehicle] has an unknown field {unknown[0]!r}; allowed: body, mount, pose")
    out = {"pose": None, "mount": np.asarray(DEFAULT_MOUNT, float), "body": np.asarray(DEFAULT_BODY, float)}
    for k in ("pose", "mount"):
        if k in d:
            pose_transform(d[k], f"scene {name!r}: [vehicle] {k}")
            out[k] = np.asarray(d[k], dtype=float)
    if "body" in d:
        try:
            b = np.asarray(d["body"], dtype=float)
        except (TypeError, ValueError):
            b = np.full(1, np.nan)
        if b.shape != (3,) or not np.all(np.isfinite(b)) or np.any(b <= 0):
            raise SceneError(f"scene {name!r}: [vehicle] body must be 3 positive sizes [length, width, height] in metres, "
                             f"got {d['body']!r}")
        out["body"] = b
    return out


def thesis_scene(position=(0.0, -0.02, 0.293), name: str = "obstacle") -> Scene:
    """The thesis's test 4.4: one point obstacle, by default at (0, -0.02, 0.293) m."""
    return Scene([Obstacle.point(name, position)], name="thesis-4.4")
