"""Replaying a planned pick on the emulator or the arm, through the same safety as ``alpha5 replay``.

Before anything is sent, every arm phase's exact setpoints (the streamer's schedule at the rate
and lead) are checked by :func:`check_task_setpoints`: limits, speeds, accelerations, the scene,
the arm itself, and the fish (an obstacle before the grasp; carried in the jaws as a payload from
the retreat to the drop, against the scene and the arm); one failing phase refuses the whole task.
The task runs in one :class:`~alpha5_planner.bridge.session.ExecutionSession`, the bridge's one
execution path (the port held exclusively, SIGINT / SIGTERM / SIGHUP handled with or without a
terminal, hold and standby of every device, the jaws included, on any stop). The arm is read
first and every phase's setpoints are checked against its own limits too (an arm whose shoulder
limit was narrowed is refused, exit 2, nothing sent). Arm phases are then streamed by
:meth:`~alpha5_planner.bridge.session.ExecutionSession.stream` (each phase's setpoints checked
again from the arm's measured position with the same check; position setpoints at the rate with
velocity feed-forward; feedback timeout, staleness, tracking guard; settled at each phase's end
before the next begins). Jaw phases go to device 0x01 in millimetres with
:meth:`~alpha5_planner.bridge.session.ExecutionSession.move_jaws`, which waits until the jaws are
there. Before the first phase, the jaws are brought to the task's starting opening the same way.

The recording (``--record``) has one row per measured sample:
``t,phase,cmd_base,...,cmd_jaws,meas_base,...,meas_jaws`` (seconds from the start, radians, jaws
in metres). During arm phases the jaws are measured at the phase's start and end (they are not
commanded then) and the row carries the last measurement.
"""

from __future__ import annotations

import csv
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import params as P

REPLAY_COLUMNS = ("t", "phase", *(f"cmd_{n}" for n in (*P.JOINT_NAMES, "jaws")), *(f"meas_{n}" for n in (*P.JOINT_NAMES, "jaws")))


class TaskRecorder:
    """The task recording CSV, flushed row by row (nothing is lost on a fault)."""

    def __init__(self, path) -> None:
        self.path = Path(path)
        self._f = open(self.path, "w", newline="")
        self._w = csv.writer(self._f)
        self._w.writerow(REPLAY_COLUMNS)
        self._f.flush()
        self.samples = 0
        self.t0 = time.monotonic()
        self.phase = ""
        self.jaw_cmd = float("nan")
        self.jaw_meas = float("nan")
        self.q_cmd = np.full(4, np.nan)
        self.q_meas = np.full(4, np.nan)

    def row(self, t: float) -> None:
        self._w.writerow([f"{t:.6f}", self.phase, *(f"{v:.9g}" for v in (*self.q_cmd, self.jaw_cmd, *self.q_meas, self.jaw_meas))])
        self._f.flush()
        self.samples += 1

    def arm(self, offset: float):
        """A recorder for :func:`stream` (``append(t, cmd, meas)``), times shifted to the task's clock."""
        outer = self

        class _Arm:
            samples = 0

            def append(self, t, cmd, meas):
                outer.q_cmd, outer.q_meas = np.asarray(cmd, float), np.asarray(meas, float)
                outer.row(offset + t)
                _Arm.samples += 1

        return _Arm()

    def jaws(self, offset: float):
        def on_sample(t, cmd, meas):
            self.jaw_cmd, self.jaw_meas = cmd, meas
            self.row(offset + t)

        return on_sample

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()


@dataclass(frozen=True)
class TaskRecording:
    t: np.ndarray
    phase: np.ndarray
    cmd: np.ndarray  # (N, 5)
    meas: np.ndarray  # (N, 5)

    @classmethod
    def read(cls, path) -> "TaskRecording":
        rows = list(csv.reader(open(path, newline="")))
        if not rows or tuple(rows[0]) != REPLAY_COLUMNS:
            from ..exceptions import BridgeError

            raise BridgeError(f"{path} is not a task recording (header {','.join(REPLAY_COLUMNS)})")
        body = [r for r in rows[1:] if r]
        t = np.array([float(r[0]) for r in body])
        ph = np.array([r[1] for r in body])
        v = np.array([[float(c) for c in r[2:]] for r in body]).reshape(len(body), 10)
        return cls(t, ph, v[:, :5], v[:, 5:])


def _arm_trajectory(task, k):
    from ..trajectory import Trajectory

    idx = np.flatnonzero(task.phase == k)
    if k > 0 and len(idx):
        idx = np.r_[idx[0] - 1, idx]  # from where the previous phase ended
    t = task.t[idx]
    return Trajectory(t=t - t[0], q=task.q[idx, :4], qd=task.qd[idx, :4])


def replay_task(result, *, emulator: bool = False, port: str | None = None, record: str, rate_hz: float = 50.0,
                deg: bool = False, lead: float = 0.1, jaws_at_start: float | None = None, emulator_q=None,
                scene=None, session=None, vehicle=None, backstop=None) -> int:
    """Stream a successful :class:`~alpha5_planner.pick.PickResult` through the bridge's one
    execution path (:class:`~alpha5_planner.bridge.session.ExecutionSession`); returns an exit
    status (0 done and settled, 1 a fault, 2 refused before anything was sent, 128 + the signal
    when interrupted: 130 SIGINT, 143 SIGTERM, 129 SIGHUP).

    ``session``: an open session on the arm (``alpha5 pick --port`` opens it before planning, to
    plan from where the arm is); else one is opened on ``port`` or on an emulator (``emulator``).
    The arm is read first and every phase's setpoints are checked against its own limits too
    before the first byte moves anything; on any stop every device, the jaws included, holds and
    goes to standby, and the recording keeps every sample.

    ``vehicle``: None, or a function returning a context manager that starts the vehicle's pose
    stream and yields its link (``--vehicle``: ``functools.partial(commands._vehicle.vehicle_link,
    plan)``; anything with ``guard(recorder)``): every arm phase's every tick checks the vehicle's pose
    (its age, the base inside the drift box). A callable, so this room imports nothing above it.

    ``backstop``: None, or a function ``backstop(transport, stop)`` returning a context manager that
    installs the arm's own keep-out volumes for the whole task and yields the watch on its collision
    flag (``commands._backstop.backstop_starter``): installed once before the first phase (read
    back; an arm that does not hold them is refused, exit 2), the flag stopping any arm phase as the
    tracking guard does (exit 1), ``stop()`` called before the old volumes are restored.
    """
    import contextlib

    from ..bridge.session import ExecutionSession, PortInUseError, exit_code
    from ..bridge.streamer import StreamConfig
    from ..bridge.safety import refuse_unsafe
    from ..exceptions import Alpha5Error, BridgeError, ExecutionError, TrajectoryError

    task = result.trajectory
    phases = result.phases
    try:
        arm_trajs = {k: _arm_trajectory(task, k) for k, p in enumerate(phases) if p.kind != "jaws"}
        for tr in arm_trajs.values():
            refuse_unsafe(tr)
        config = StreamConfig(rate_hz=rate_hz, lead=lead)
        checks = check_task_setpoints(result, scene, rate_hz=rate_hz, lead=lead)
    except (TrajectoryError, BridgeError, ExecutionError) as e:
        print(f"alpha5 pick: replay refused, nothing was sent: {e}", file=sys.stderr)
        return 2
    worst = min(checks, key=lambda c: c[1].min_clearance) if checks else None
    if worst is not None:
        print(f"setpoints of {len(checks)} arm phases checked (the fish an obstacle, then carried): min clearance "
              f"{1000 * worst[1].min_clearance:.1f} mm ({worst[0]}: {worst[1].closest})")
    emu = None
    rec = None
    s = session
    try:
        with contextlib.ExitStack() as stack:
            if s is None:
                if emulator:
                    from ..bridge.emulator import Emulator

                    emu = Emulator(initial_q=task.q[0, :4] if emulator_q is None else emulator_q)
                    if jaws_at_start is not None:  # an emulator whose jaws start elsewhere (tests)
                        d = emu.model.devices[P.JAW_DEVICE_ID]
                        d.position = d.target_position = jaws_at_start / P.MM
                    url = emu.start_pty()
                    print(f"emulator on {url}")
                else:
                    url = port
                try:
                    s = stack.enter_context(ExecutionSession(url, command="pick", rate_hz=rate_hz, lead=lead, say=print))
                except PortInUseError as e:
                    print(f"alpha5 pick: replay refused, nothing was sent: {e}", file=sys.stderr)
                    return 1
                except Alpha5Error as e:
                    print(f"alpha5 pick: replay refused, nothing was sent: {e}", file=sys.stderr)
                    return 2
            # the arm as it is now: at the task's start, and every phase inside its own limits
            try:
                from ..bridge.arm import read_positions

                q_now = read_positions(s.transport) if session is not None else s.q  # a session passed in may have moved
                off = np.abs(q_now - task.q[0, :4])
                if np.any(off > config.start_tolerance):
                    j = int(np.argmax(off))
                    raise BridgeError(f"the arm is {np.degrees(off[j]):.2f} deg from the task's start on joint "
                                      f"'{P.JOINT_NAMES[j]}' (allowed {np.degrees(config.start_tolerance):.2f} deg); "
                                      "nothing was moved: move it to the start first (or plan from where it is: "
                                      "alpha5 pick --port without --start)")
                check_task_setpoints(result, scene, rate_hz=rate_hz, lead=lead, arm_limits=s.arm_limits)
            except Alpha5Error as e:
                print(f"alpha5 pick: replay refused, nothing was sent: {e}", file=sys.stderr)
                return 2
            try:  # once for the whole task, before the jaws or the arm move; restored on leaving
                watch = stack.enter_context(backstop(s.transport, lambda: _stop(s))) if backstop is not None else None
            except BridgeError as e:  # BackstopError: the arm does not hold what was sent
                print(f"alpha5 pick: replay refused, nothing was sent: {e}", file=sys.stderr)
                return 2
            rec = TaskRecorder(record)
            stack.callback(rec.close)
            link = stack.enter_context(vehicle()) if vehicle is not None else None  # the pose stream, started
            offset = 0.0
            rec.phase = "jaws to start"
            rec.jaw_meas = s.move_jaws(float(task.q[0, 4]), on_sample=rec.jaws(offset))
            offset = time.monotonic() - rec.t0
            for k, p in enumerate(phases):
                rec.phase = p.name
                if p.kind == "jaws":
                    rec.jaw_meas = s.move_jaws(float(p.path[-1, 4]), on_sample=rec.jaws(offset))
                else:
                    rec.jaw_cmd = float(p.path[0, 4])
                    res = s.stream(arm_trajs[k], config=config,
                                   recorder=link.guard(rec.arm(offset)) if link else rec.arm(offset),
                                   check=phase_checker(p, result, scene), watch=watch)
                    if not res.settled:
                        raise BridgeError(f"phase {p.name!r}: the arm did not settle at its end "
                                          f"(error {np.degrees(res.final_error).round(3).tolist()} deg)")
                    rec.jaw_meas = s.read_jaws()
                    rec.row(time.monotonic() - rec.t0)
                offset = time.monotonic() - rec.t0
            print(f"replayed {len(phases)} phases in {offset:.1f} s; {rec.samples} samples in {record}")
        print(summarize(TaskRecording.read(record)))
        return 0
    except KeyboardInterrupt as e:
        _stop(s)
        print(f"alpha5 pick: replay interrupted ({getattr(e, 'name', 'SIGINT')}); every device, the jaws included, was "
              f"commanded to hold still and standby; {rec.samples if rec else 0} samples kept in {record}", file=sys.stderr)
        return exit_code(e)
    except Alpha5Error as e:
        _stop(s)
        print(f"alpha5 pick: replay stopped: {e}; every device, the jaws included, was commanded to hold still and "
              f"standby; {rec.samples if rec else 0} samples kept in {record}", file=sys.stderr)
        return 1
    finally:
        if rec is not None:
            rec.close()
        if emu is not None:
            emu.stop()


def _stop(session) -> None:
    """Hold and standby (every device, the jaws included) if setpoints went out and no stop did yet
    (a session the caller opened does not see the exception this function caught)."""
    if session is not None and session.moved and session.guard is not None and not session.guard.stopped:
        session.guard.stop()


def summarize(rec: "TaskRecording") -> str:
    """What the recording says of the jaws: their opening measured at the grasp and the drop. The
    arm's tracking is the one table the commands print after it (``commands.pick.tracking_outputs``:
    max |meas - cmd|, rms, final), not a second figure here."""
    lines = []
    for name, what in (("close", "at the grasp"), ("release", "at the drop")):
        m = rec.phase == name
        if m.any():
            lines.append(f"  jaws measured {what}: {rec.meas[m, 4][-1] * 1000:.2f} mm")
    return "\n".join(lines)


def phase_checker(phase, result, scene):
    """The streamer's check of the exact setpoints of an arm phase (``execution.checker``): limits,
    speeds, accelerations, the scene and the arm itself, the jaws at the phase's opening, and the
    fish as the task has it then: an obstacle before the grasp, carried (a
    :class:`~alpha5_planner.payload.Payload` in the jaws, against the scene and the arm) from the
    close to the release, allowed to start on what it rests on only while the retreat lifts it
    off (at most :data:`~alpha5_planner.task.jaws.RESTING_CONTACT` deep), gone after the drop."""
    from ..execution import checker
    from ..scene import Scene
    from .jaws import RESTING_CONTACT, robot_with_jaws, scene_with, scene_without
    from .pick import FishRole, task_scene

    base = scene_without(task_scene(scene if scene is not None else Scene(), result.fish), result.fish.name)
    robot = robot_with_jaws(float(phase.path[0, 4]))
    if phase.fish is FishRole.PAYLOAD:  # the role the planner gave the phase (pick.Phase), not a rule of names
        payload = result.extras.get("payload")
        if payload is None:
            from ..exceptions import ExecutionError

            raise ExecutionError(f"phase {phase.name!r} carries the fish, but the task has no payload to check it with")
        return checker(robot, base, payload=payload, resting_contact=RESTING_CONTACT if phase.lifting else 0.0)
    if phase.fish is FishRole.OBSTACLE:
        return checker(robot, scene_with(base, result.fish.obstacle()))
    return checker(robot, base)


def check_task_setpoints(result, scene, *, rate_hz: float = 50.0, lead: float = 0.1, arm_limits: dict | None = None) -> list:
    """Every arm phase's exact setpoints, as :func:`replay_task` will stream them (each from the
    phase's start, where the previous phase settled), checked with :func:`phase_checker`; returns
    ``[(phase name, ExecutionCheck), ...]`` or raises ExecutionError naming the phase. Run before
    the first byte of the task, so a task is refused whole rather than stopped half way.
    ``arm_limits``: the arm's own limits as read (:attr:`ExecutionSession.arm_limits
    <alpha5_planner.bridge.session.ExecutionSession.arm_limits>`), checked too."""
    from ..exceptions import ExecutionError
    from ..execution import build_schedule

    out = []
    for k, p in enumerate(result.phases):
        if p.kind == "jaws":
            continue
        tr = _arm_trajectory(result.trajectory, k)
        try:
            out.append((p.name, phase_checker(p, result, scene)(build_schedule(tr, rate_hz, lead), **(arm_limits or {}))))
        except ExecutionError as e:
            raise ExecutionError(f"phase {p.name!r}: {e}") from None
    return out


__all__ = ["replay_task", "phase_checker", "check_task_setpoints", "TaskRecording", "TaskRecorder", "REPLAY_COLUMNS"]
