"""Animations: a path, a trajectory or a plan result played in meshcat, and recorded runs (the
bridge's CSV, with their obstacle log: both read by :mod:`alpha5_planner.bridge.recording`).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .. import params as P
from ..bridge.recording import CMD_COLUMNS, MEAS_COLUMNS, load_obstacle_log, load_recording, side_file
from ..exceptions import BridgeError, ConfigurationError
from ..scene import Scene
from .tree import ARM, COLORS, COMMANDED, OBSTACLES, TRACE, ViewerError, _Y_TO_Z, _safe


#: Recording CSV columns (the bridge's and the reactive controller's format, see
#: :mod:`alpha5_planner.bridge.recording`): ``t``, then ``cmd_<joint>`` and ``meas_<joint>`` for
#: each joint of ``q = (base, shoulder, elbow, wrist)``, radians.
RECORDING_COMMANDED = CMD_COLUMNS
RECORDING_MEASURED = MEAS_COLUMNS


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
        poses: scene-tree path -> (F, 4, 4) world poses of the ``pose_tracks`` paths at the frames.
    """

    times: np.ndarray
    q: np.ndarray
    fps: float
    tracks: tuple[str, ...]
    trace: np.ndarray | None = None
    obstacle_positions: dict = field(default_factory=dict)
    poses: dict = field(default_factory=dict)

    @property
    def duration(self) -> float:
        return float(self.times[-1] - self.times[0]) if len(self.times) else 0.0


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

    Read by the bridge's :func:`~alpha5_planner.bridge.recording.load_recording` (the one reader
    of the format): the header names ``t``, ``meas_base, ..., meas_wrist`` and optionally
    ``cmd_base, ..., cmd_wrist`` (other columns are ignored); times in seconds, angles in radians;
    lines that are not samples (a reactive run's ``# status`` trailer, a last line cut short) are
    skipped. ``commanded`` is None if the file has no ``cmd_`` columns. Raises ViewerError for a
    file that cannot be read, lacks a column, has no samples, or whose times do not increase.
    """
    try:
        rec = load_recording(csv_path, commanded=False)
    except BridgeError as e:
        raise ViewerError(str(e)) from None
    path = str(Path(csv_path))
    if len(rec) == 0:
        raise ViewerError(f"recording CSV {path!r} has a header but no samples")
    t, meas, cmd = rec.t, rec.meas, rec.cmd
    # a pick's recording (``alpha5 pick --record``) starts with the jaws moving to their starting
    # opening before the arm is first measured: those rows have no arm values, and are not shown
    arm = np.all(np.isfinite(meas), axis=1) & (np.all(np.isfinite(cmd), axis=1) if cmd is not None else True)
    if is_task_recording(csv_path) and arm.any() and not arm.all():
        t, meas, cmd = t[arm], meas[arm], None if cmd is None else cmd[arm]
    values = [t, meas] + ([cmd] if cmd is not None else [])
    if np.any(np.diff(t) <= 0) or not all(np.all(np.isfinite(v)) for v in values):
        raise ViewerError(f"recording CSV {path!r}: times must increase strictly and every value be finite")
    return t, meas, cmd


def _header(csv_path) -> list[str]:
    try:
        with open(csv_path, newline="") as f:
            return [c.strip() for c in next(csv.reader(f), [])]
    except (OSError, UnicodeDecodeError):
        return []


def is_task_recording(csv_path) -> bool:
    """Whether a recording is a pick's (``t,phase,cmd_*,...,cmd_jaws,meas_*,...,meas_jaws``)."""
    h = _header(csv_path)
    return "phase" in h and "meas_jaws" in h


def recording_jaws(csv_path) -> tuple[np.ndarray, np.ndarray] | None:
    """``(t, measured jaw opening [m])`` of a pick's recording, its rows with a jaw measurement (None: no jaw column)."""
    h = _header(csv_path)
    if "meas_jaws" not in h:
        return None
    it, ij = h.index("t"), h.index("meas_jaws")
    t, j = [], []
    with open(csv_path, newline="") as f:
        for r in list(csv.reader(f))[1:]:
            try:
                a, b = float(r[it]), float(r[ij])
            except (ValueError, IndexError):
                continue
            if math.isfinite(a) and math.isfinite(b):
                t.append(a)
                j.append(b)
    return (np.array(t), np.array(j)) if t else None


def is_task_csv(csv_path) -> bool:
    """Whether a trajectory CSV is a pick's whole task (``alpha5 pick --trajectory-out``: a ``jaws`` column)."""
    h = _header(csv_path)
    return "jaws" in h and "t" in h and all(n in h for n in P.JOINT_NAMES)


def read_task_csv(csv_path):
    """``(Trajectory of the arm, jaws (N,) [m], phase (N,) names or None)`` of a task CSV (``t``,
    the four joints, ``jaws``, their ``v_*`` velocities, optionally ``phase``; columns by name).
    Raises ViewerError for a file that is not one."""
    from ..trajectory import Trajectory

    h = _header(csv_path)
    need = ["t", *P.JOINT_NAMES, "jaws", *(f"v_{n}" for n in P.JOINT_NAMES)]
    missing = [c for c in need if c not in h]
    if missing:
        raise ViewerError(f"{csv_path} is not a task trajectory CSV: it lacks {', '.join(missing)}")
    rows = list(csv.reader(open(csv_path, newline="")))[1:]
    rows = [r for r in rows if len(r) == len(h)]
    try:
        data = np.array([[float(r[h.index(c)]) for c in need] for r in rows], dtype=float).reshape(-1, len(need))
    except ValueError as e:
        raise ViewerError(f"task CSV {csv_path} has a non-numeric value: {e}") from None
    if len(data) == 0 or not np.all(np.isfinite(data)) or np.any(np.diff(data[:, 0]) <= 0):
        raise ViewerError(f"task CSV {csv_path}: it needs samples, finite values and strictly increasing times")
    phase = np.array([r[h.index("phase")] for r in rows]) if "phase" in h else None
    return Trajectory(t=data[:, 0], q=data[:, 1:5], qd=data[:, 6:10]), data[:, 5], phase


def read_obstacle_log(path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """``REC.obstacles.csv`` (``t,<name>_x,<name>_y,<name>_z,...``) as ``{name: (t, positions)}``,
    read by the bridge's :func:`~alpha5_planner.bridge.recording.load_obstacle_log`."""
    try:
        t, positions = load_obstacle_log(path)
    except BridgeError as e:
        raise ViewerError(str(e)) from None
    return {name: (t, p) for name, p in positions.items()}


def load_plan_path(plan_file) -> np.ndarray:
    """The (N, 4) joint path [rad] of a plan file (``PlanResult.to_json()`` format).

    Read and checked by :func:`alpha5_planner.planning.check_plan_file` (the one reader of plan
    files; a plan that did not succeed is shown too); ViewerError with its message if it is not one.
    """
    from ..exceptions import TrajectoryError
    from ..planning.core import check_plan_file

    try:
        doc = check_plan_file(plan_file, require_success=False)
    except TrajectoryError as e:
        raise ViewerError(str(e)) from None
    return np.asarray(doc["path"], dtype=float)


class Animations:
    """Paths, trajectories and recordings as meshcat animations (mixed into :class:`~.core.Viewer`)."""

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
        pose_tracks: dict | None = None,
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
        ``pose_tracks`` maps drawn scene-tree paths to a function of the frame times (F,) [s]
        giving (F, 4, 4) world poses (e.g. a fish carried in the jaws, :func:`.pick.animate_pick`).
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
        posed = {path: np.asarray(fn(ft), dtype=float) for path, fn in (pose_tracks or {}).items()}
        tracks += list(posed)
        for k in range(n):
            frame = self._mc.animation.AnimationFrameVisualizer(anim, root, k)
            for path, T in zip(arm_paths, self._arm_placements(fq[k])):
                if path in posed:  # posed by its track below (e.g. the moving finger at the jaw opening)
                    continue
                frame[path].set_transform(T @ _Y_TO_Z if self.objects[path].shape == "cylinder" else T)
            if cmd is not None:
                for path, T in zip(self._arm_paths(COMMANDED), self._arm_placements(cmd[k])):
                    frame[path].set_transform(T @ _Y_TO_Z if self.objects[path].shape == "cylinder" else T)
            for o in moving:
                frame[f"{OBSTACLES}/{_safe(o.name)}"].set_transform(self._obstacle_pose(o, obstacle_positions[o.name][k]))
            for path, Ts in posed.items():
                frame[path].set_transform(Ts[k])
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
        for path, Ts in posed.items():
            self._place(path, Ts[0])
        self._send(self._mc.commands.SetAnimation(anim, play=play, repetitions=int(repetitions)))
        self.animation = AnimationRecord(ft, fq, float(fps), tuple(dict.fromkeys(tracks)), trace_pts, obstacle_positions,
                                         {p: Ts.copy() for p, Ts in posed.items()})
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
        log = side_file(csv_path, "obstacles")
        if log.is_file() and "obstacle_tracks" not in kwargs:
            kwargs["obstacle_tracks"] = {k: v for k, v in read_obstacle_log(log).items() if k in self.scene}
        commanded = None
        if show_commanded and cmd is not None:
            n = max(2, int(math.ceil((t[-1] - t[0]) * fps - 1e-9)) + 1)
            ft = np.minimum(t[0] + np.arange(n) / fps, t[-1])
            commanded = np.column_stack([np.interp(ft, t, cmd[:, j]) for j in range(P.NQ)])
        jaws = recording_jaws(csv_path)
        if jaws is not None and "pose_tracks" not in kwargs:  # a pick's recording: the finger as measured
            tj, vj = jaws
            kwargs["pose_tracks"] = self._finger_tracks(
                lambda ft: np.column_stack([*(np.interp(t[0] + ft, t, meas[:, j]) for j in range(P.NQ)),
                                            np.interp(t[0] + ft, tj, vj)]))
        return self.animate(meas, times=t, fps=fps, time_offset=float(t[0]), commanded=commanded, **kwargs)

    def _finger_tracks(self, q5_at) -> dict:
        """``pose_tracks`` of :meth:`animate` that place the moving finger at the jaw opening:
        ``q5_at(frame times (F,)) -> (F, 5)`` the arm's joints and the opening [m] at those frames."""
        from .pick import finger_paths, finger_poses_at

        cache: dict = {}

        def track(p):
            def poses(ft):
                key = tuple(np.round(ft, 9))
                if key not in cache:
                    cache.clear()
                    cache[key] = finger_poses_at(self, q5_at(np.asarray(ft, dtype=float)))
                return cache[key][p]
            return poses

        return {p: track(p) for p in finger_paths(self)}

    def animate_task_csv(self, csv_path, *, fps: float = 30.0, **kwargs) -> AnimationRecord:
        """Animate a task trajectory CSV (``alpha5 pick --trajectory-out``): the arm, and the moving
        finger at the file's jaw opening (see :func:`read_task_csv`)."""
        traj, jaws, _ = read_task_csv(csv_path)
        t0 = float(traj.t[0])
        tracks = self._finger_tracks(lambda ft: np.column_stack([traj.evaluate(np.clip(ft + t0, t0, traj.t[-1]))[0],
                                                                 np.interp(ft + t0, traj.t, jaws)]))
        return self.animate(traj, fps=fps, pose_tracks=tracks, **kwargs)
