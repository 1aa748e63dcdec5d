"""Overlays on the scene: witness points and nearest-point segments, attractive targets, frame axes, the
goal ghost and end-effector traces.
"""

from __future__ import annotations

import math
from typing import Iterable, Mapping

import coal
import numpy as np

from ..collision.model import CollisionModel, Distances
from ..kinematics import Kinematics
from .tree import (
    COLORS,
    DISTANCES,
    NEAREST,
    FRAMES,
    GOAL,
    TARGETS,
    TRACE_PALETTE,
    TRACES,
    DrawnObject,
    ViewerError,
    _homogeneous,
    _rgb_int,
    _safe,
)


class Overlays:
    """Witness points, targets, frames, the goal ghost and traces (mixed into :class:`~.core.Viewer`)."""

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

    def show_nearest(self, point_arm, point_other, distance: float, *, margin: float, influence: float,
                     label: str = "", radius: float = 0.006) -> int:
        """Draw one pair's witness points and segment coloured by how close it is (teleop's nearest
        pair): red within ``margin`` + 5 mm, orange within ``influence`` [m] (the safety filter
        acts), green beyond. Replaces the previous one; returns the colour used."""
        self.delete(NEAREST)
        a, b = np.asarray(point_arm, dtype=float), np.asarray(point_other, dtype=float)
        if not (np.all(np.isfinite(a)) and np.all(np.isfinite(b))):
            return 0
        color = 0xD62728 if distance < margin + 0.005 else (0xFF8C00 if distance < influence else 0x2CA02C)
        info = {"pair": label, "distance": float(distance)}
        sphere = coal.Sphere(radius)
        self._draw_shape(f"{NEAREST}/arm_point", sphere, _homogeneous(np.eye(3), a), color, 1.0, info)
        self._draw_shape(f"{NEAREST}/other_point", sphere, _homogeneous(np.eye(3), b), color, 1.0, info)
        self._draw_line(f"{NEAREST}/segment", np.array([a, b]), color, segments=True, info=info)
        return color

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
