"""The tank's frame: a scene written there, the vehicle's mount and body, and the scene the arm sees.

The tank frame has z up. A :class:`VehiclePose` is the vehicle's frame there (x forward, y left,
z up); the mount (:data:`~alpha5_planner.scene.DEFAULT_MOUNT` unless the scene's ``[vehicle]``
table says otherwise) is the fixed transform from the vehicle to the arm's base; the vehicle's body
is a box centred on its frame. :meth:`Tank.base_scene` is the scene in the arm's base frame for a
vehicle pose (the tank re-expressed, the vehicle's box added); :meth:`Tank.body_clearance` is the
box's clearance to the tank (its walls and fittings; the floor only when hovering).
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import coal
import numpy as np

from ..exceptions import ConfigurationError, SceneError
from ..scene import (DEFAULT_BODY, DEFAULT_MOUNT, VEHICLE_BODY, Scene, pose_transform, rpy_from_matrix, rpy_matrix,
                     vehicle_base_pose)


@dataclass(frozen=True)
class VehiclePose:
    """The vehicle's pose in the tank: position [m], yaw [rad] about the vertical, roll and pitch [rad]."""

    x: float
    y: float
    z: float
    yaw: float = 0.0
    roll: float = 0.0
    pitch: float = 0.0

    def __post_init__(self) -> None:
        for k in ("x", "y", "z", "yaw", "roll", "pitch"):
            v = getattr(self, k)
            if not (isinstance(v, (int, float, np.integer, np.floating)) and math.isfinite(v)):
                raise ConfigurationError(f"vehicle pose: {k} must be a finite number (metres or radians), got {v!r}")
            object.__setattr__(self, k, float(v))

    @classmethod
    def from_vector(cls, v) -> "VehiclePose":
        """From [x, y, z, yaw] or [x, y, z, roll, pitch, yaw]."""
        try:
            R, t = pose_transform(v, "a vehicle pose")
        except SceneError as e:
            raise ConfigurationError(str(e)) from None
        r, p, y = rpy_from_matrix(R)
        return cls(*t, yaw=y, roll=r, pitch=p)

    @classmethod
    def from_transform(cls, R, t) -> "VehiclePose":
        r, p, y = rpy_from_matrix(R)
        return cls(*np.asarray(t, float), yaw=y, roll=r, pitch=p)

    def vector(self) -> np.ndarray:
        """[x, y, z, roll, pitch, yaw]."""
        return np.array([self.x, self.y, self.z, self.roll, self.pitch, self.yaw])

    def transform(self) -> tuple[np.ndarray, np.ndarray]:
        return rpy_matrix((self.roll, self.pitch, self.yaw)), np.array([self.x, self.y, self.z])

    def moved(self, dx: float = 0.0, dy: float = 0.0, dz: float = 0.0, dyaw: float = 0.0) -> "VehiclePose":
        """This pose moved in the tank's frame and turned about the vertical through its own origin."""
        return VehiclePose(self.x + dx, self.y + dy, self.z + dz, self.yaw + dyaw, self.roll, self.pitch)

    def offset_from(self, other: "VehiclePose") -> tuple[float, float, float]:
        """(horizontal distance [m], height difference [m], yaw difference wrapped to [-pi, pi] [rad])."""
        dyaw = (self.yaw - other.yaw + math.pi) % (2 * math.pi) - math.pi
        return math.hypot(self.x - other.x, self.y - other.y), self.z - other.z, dyaw

    def __str__(self) -> str:
        s = f"({self.x:+.3f}, {self.y:+.3f}, {self.z:+.3f}) m, yaw {math.degrees(self.yaw):+.1f} deg"
        if self.roll or self.pitch:
            s += f", roll {math.degrees(self.roll):+.1f}, pitch {math.degrees(self.pitch):+.1f} deg"
        return s


@dataclass(frozen=True)
class Drift:
    """How far the base may be off its planned pose: ``xy`` and ``z`` [m] each way, ``yaw`` [rad] each way."""

    xy: float = 0.03
    z: float = 0.03
    yaw: float = math.radians(5.0)

    def __post_init__(self) -> None:
        for k in ("xy", "z", "yaw"):
            v = getattr(self, k)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ConfigurationError(f"drift: {k} must be a number >= 0 (metres or radians), got {v!r}")

    def scaled(self, f: float) -> "Drift":
        return Drift(self.xy * f, self.z * f, self.yaw * f)

    def corners(self, resting: bool = False) -> list[tuple[float, float, float, float]]:
        """(dx, dy, dz, dyaw) at every corner of the box: 16, or 8 for a vehicle resting on the
        floor (it slides and turns but neither sinks nor lifts)."""
        zs = (0.0,) if resting or self.z == 0 else (-self.z, self.z)
        xs = (-self.xy, self.xy) if self.xy else (0.0,)
        ys = xs
        yaws = (-self.yaw, self.yaw) if self.yaw else (0.0,)
        return [(x, y, z, w) for x, y, z, w in itertools.product(xs, ys, zs, yaws)]

    def contains(self, dxy: float, dz: float, dyaw: float) -> bool:
        """Whether a horizontal offset (its length), height and yaw offset lie inside the box (the
        horizontal box's corners are ``xy`` in x and in y: a length up to ``xy`` is inside in every direction)."""
        return dxy <= self.xy + 1e-12 and abs(dz) <= self.z + 1e-12 and abs(dyaw) <= self.yaw + 1e-12

    def __str__(self) -> str:
        return f"+-{self.xy * 100:g} cm, +-{self.z * 100:g} cm in z, +-{math.degrees(self.yaw):g} deg"


class Tank:
    """A scene in the tank's frame with the vehicle's mount and body.

    Args:
        scene: the tank (z up): walls and floor as half-spaces, fittings, ``[[fish]]``, ``[drop]``.
        mount: vehicle -> arm base ([x, y, z, roll, pitch, yaw]); default the scene's ``[vehicle]``
            mount, else :data:`~alpha5_planner.scene.DEFAULT_MOUNT`.
        body: the vehicle's box [length, width, height] [m]; default the scene's, else DEFAULT_BODY.
    """

    def __init__(self, scene: Scene, mount=None, body=None):
        v = scene.vehicle or {}
        self.scene = scene
        self.mount = np.asarray(mount if mount is not None else v.get("mount", DEFAULT_MOUNT), dtype=float)
        self.body = np.asarray(body if body is not None else v.get("body", DEFAULT_BODY), dtype=float)
        pose_transform(self.mount, "the mount")
        if self.body.shape != (3,) or not np.all(self.body > 0):
            raise ConfigurationError(f"the vehicle's body must be 3 positive sizes [m], got {body!r}")
        floors = [o for o in scene if o.kind == "halfspace" and np.asarray(o.spec["normal"]) @ (0, 0, 1) > 0.999]
        #: the floor's height [m] (the highest half-space solid below), None without one
        self.floor = max(float(o.spec["offset"]) for o in floors) if floors else None
        self.floor_names = tuple(o.name for o in floors)
        self._box = coal.Box(*self.body)

    @classmethod
    def from_toml(cls, path, **kw) -> "Tank":
        """A tank from a scene file, read in the file's own frame (its ``[vehicle]`` pose, if any, is
        where the vehicle is now: :attr:`current`)."""
        t = cls(Scene.from_toml(path, frame="tank"), **kw)
        return t

    @property
    def current(self) -> VehiclePose | None:
        """The scene file's vehicle pose (``[vehicle] pose``), None if it gives none."""
        v = self.scene.vehicle
        if v is None or v.get("pose") is None:
            return None
        return VehiclePose.from_vector(v["pose"])

    def pose_of_base(self, R_base, t_base) -> VehiclePose:
        """The vehicle pose that puts the arm's base at (R_base, t_base) in the tank."""
        Rm, tm = pose_transform(self.mount, "the mount")
        Rv = np.asarray(R_base, float) @ Rm.T
        return VehiclePose.from_transform(Rv, np.asarray(t_base, float) - Rv @ tm)

    @property
    def resting_z(self) -> float | None:
        """The vehicle's height [m] when it rests level on the floor (None without a floor)."""
        return None if self.floor is None else self.floor + self.body[2] / 2

    def base_pose(self, pose: VehiclePose) -> tuple[np.ndarray, np.ndarray]:
        """(R, t) of the arm's base in the tank."""
        return vehicle_base_pose(pose.vector(), self.mount)

    def base_scene(self, pose: VehiclePose, *, body: bool = True) -> Scene:
        """The tank seen from the arm's base at vehicle pose ``pose`` (the vehicle's box added as
        ``vehicle_body`` unless ``body=False``)."""
        return self.scene.in_base_frame(self.base_pose(pose), body=(pose.vector(), self.body) if body else None)

    def body_clearance(self, pose: VehiclePose, *, resting: bool = False) -> tuple[float, str]:
        """The vehicle's box against the tank: (smallest distance [m], the obstacle's name); the floor
        is left out for a vehicle resting on it (it touches it), and so are the fish (``[[fish]]``
        tables are not obstacles; a fish that is also an obstacle counts)."""
        R, t = pose.transform()
        T = coal.Transform3s(R, t)
        best, name = float("inf"), ""
        for o in self.scene:
            if resting and o.name in self.floor_names:
                continue
            p, Ro = self.scene.pose(o.name)
            d = coal.distance(self._box, T, o.geometry, coal.Transform3s(Ro, p), coal.DistanceRequest(), coal.DistanceResult())
            if d < best:
                best, name = float(d), o.name
        return best, name


__all__ = ["VehiclePose", "Drift", "Tank", "VEHICLE_BODY"]
