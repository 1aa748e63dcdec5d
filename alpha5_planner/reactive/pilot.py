"""The pilot's devices for teleoperation: a scripted session, a gamepad, a keyboard.

Each is a callable ``pilot(t) -> PilotInput`` polled once a tick by
:func:`~.teleop.run_teleop` (``t``: the loop's time [s]):

- :class:`ScriptedPilot`: a command file (CSV or JSON lines, :func:`load_script`), for tests and
  replays of a pilot's session. Each row is one input sample at its ``t``; it holds until the
  next row, and is stamped with its own ``t``, so a gap in the rows longer than the input
  timeout holds the arm as a dead gamepad would. The last row marks the session's end.
- :class:`GamepadPilot`: a game controller through ``evdev`` (Linux; an optional extra:
  ``pip install 'alpha5_planner[gamepad]'`` or ``pip install evdev``).
- :class:`KeyboardPilot`: the terminal (no extra packages): a key moves the arm while it is held
  (its auto-repeat keeps it held), releasing every key is the deadman.
"""

from __future__ import annotations

import csv
import json
import math
import os
import select
from pathlib import Path

import numpy as np

from .. import params as P
from .teleop import NO_INPUT, PilotInput, TeleopError

#: Columns of a CSV command file. Tip mode: v1..v3 the jaw-tip velocity (vx, vy, vz) [m/s], v4 the
#: wrist's rate [rad/s]; joint mode: v1..v4 the joint rates (base, shoulder, elbow, wrist) [rad/s].
#: jaws: open / close / - (or 1 / -1 / 0); deadman: 1 held, 0 released.
SCRIPT_COLUMNS = ("t", "mode", "v1", "v2", "v3", "v4", "jaws", "deadman")
_JAWS = {"open": 1, "close": -1, "-": 0, "": 0, "1": 1, "-1": -1, "0": 0, "+1": 1}


def _jaws(value, where: str) -> int:
    key = str(value).strip().lower()
    if key not in _JAWS:
        raise TeleopError(f"{where}: jaws {value!r} is not allowed; use open, close or - (1, -1, 0)")
    return _JAWS[key]


def _flag(value, where: str) -> bool:
    key = str(value).strip().lower()
    if key in ("1", "true", "yes"):
        return True
    if key in ("0", "false", "no"):
        return False
    raise TeleopError(f"{where}: deadman {value!r} is not allowed; use 1 (held) or 0 (released)")


def _row(t, mode, v, jaws, deadman, where: str) -> PilotInput:
    try:
        t = float(t)
        v = [float(x) for x in v]
    except (TypeError, ValueError):
        raise TeleopError(f"{where}: t and the velocities must be numbers, got t={t!r}, v={v!r}") from None
    if not math.isfinite(t) or t < 0:
        raise TeleopError(f"{where}: t must be a finite time >= 0 [s], got {t!r}")
    mode = str(mode).strip()
    if mode == "tip":
        if len(v) not in (3, 4):
            raise TeleopError(f"{where}: tip mode needs vx vy vz [m/s] (and optionally the wrist rate [rad/s]), got {len(v)} values")
        vel, wrist = v[:3], (v[3] if len(v) == 4 else 0.0)
    elif mode == "joint":
        if len(v) != P.NQ:
            raise TeleopError(f"{where}: joint mode needs 4 joint rates (base shoulder elbow wrist) [rad/s], got {len(v)}")
        vel, wrist = v, 0.0
    else:
        raise TeleopError(f"{where}: mode {mode!r} is not allowed; it must be 'tip' or 'joint'")
    try:
        return PilotInput(mode, np.array(vel), float(wrist), _jaws(jaws, where), _flag(deadman, where), t)
    except TeleopError as e:
        raise TeleopError(f"{where}: {e}") from None


def load_script(path: str | Path) -> list[PilotInput]:
    """The rows of a command file: CSV with :data:`SCRIPT_COLUMNS` as its header, or JSON lines
    (``{"t": 0.0, "mode": "tip", "v": [vx, vy, vz], "wrist": 0, "jaws": "open", "deadman": 1}``,
    joint mode with ``"qd": [4 rates]``). Times must not decrease. TeleopError says what is wrong where."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as e:
        raise TeleopError(f"cannot read the command file {path}: {e}") from None
    rows: list[PilotInput] = []
    lines = [ln for ln in text.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    if not lines:
        raise TeleopError(f"the command file {path} has no rows")
    if lines[0].lstrip().startswith("{"):
        for i, ln in enumerate(text.splitlines(), 1):
            if not ln.strip() or ln.lstrip().startswith("#"):
                continue
            where = f"{path}:{i}"
            try:
                d = json.loads(ln)
            except json.JSONDecodeError as e:
                raise TeleopError(f"{where}: not a JSON object: {e.msg}") from None
            if not isinstance(d, dict):
                raise TeleopError(f"{where}: each line must be a JSON object")
            mode = d.get("mode", "tip")
            v = d.get("qd" if mode == "joint" else "v", [0.0] * (P.NQ if mode == "joint" else 3))
            if mode == "tip":
                v = [*v, d.get("wrist", 0.0)]
            rows.append(_row(d.get("t"), mode, v, d.get("jaws", "-"), d.get("deadman", 1), where))
    else:
        reader = csv.reader(lines)
        header = [h.strip() for h in next(reader)]
        if tuple(header) != SCRIPT_COLUMNS:
            raise TeleopError(f"{path}: the CSV header must be {','.join(SCRIPT_COLUMNS)}, got {','.join(header)}")
        for i, r in enumerate(reader, 2):
            where = f"{path}: row {i}"
            if len(r) != len(SCRIPT_COLUMNS):
                raise TeleopError(f"{where}: {len(r)} fields, expected {len(SCRIPT_COLUMNS)} ({','.join(SCRIPT_COLUMNS)})")
            t, mode, *v, jaws, deadman = r
            rows.append(_row(t, mode, v, jaws, deadman, where))
    for a, b in zip(rows, rows[1:]):
        if b.stamp < a.stamp:
            raise TeleopError(f"{path}: the times go back from {a.stamp:g} s to {b.stamp:g} s; rows must be in time order")
    return rows


def write_script(path: str | Path, rows) -> Path:
    """Write ``rows`` (PilotInputs, stamps = their times) as a CSV command file."""
    path = Path(path)
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(SCRIPT_COLUMNS)
        for r in rows:
            v = [*r.v, r.wrist] if r.mode == "tip" else list(r.v)
            w.writerow([f"{r.stamp:.6g}", r.mode, *(f"{x:.9g}" for x in v), {1: "open", -1: "close"}.get(r.jaws, "-"),
                        int(r.deadman)])
    return path


class ScriptedPilot:
    """A scripted session: ``rows`` (PilotInputs in time order, or a command file's path).

    ``frame``: (3, 3) rotation of a camera in the base frame that tip rows are given in (None: base).
    ``pilot(t)`` is the last row at or before ``t`` (:data:`~.teleop.NO_INPUT` before the first);
    from the last row's time on, ``end`` is set.
    """

    def __init__(self, rows, frame=None) -> None:
        rows = load_script(rows) if isinstance(rows, (str, Path)) else list(rows)
        if not rows:
            raise TeleopError("a scripted session needs at least one row")
        if frame is not None:
            frame = np.asarray(frame, dtype=float)
            if frame.shape != (3, 3) or not np.allclose(frame @ frame.T, np.eye(3), atol=1e-6):
                raise TeleopError(f"a camera frame must be a 3 x 3 rotation matrix, got {frame!r}")
            rows = [PilotInput(r.mode, r.v, r.wrist, r.jaws, r.deadman, r.stamp, frame) if r.mode == "tip" else r
                    for r in rows]
        self.rows = rows
        self._times = np.array([r.stamp for r in rows])
        self.end_time = float(self._times[-1])

    def __call__(self, t: float) -> PilotInput:
        if t >= self.end_time:
            r = self.rows[-1]
            return PilotInput(r.mode, np.zeros_like(r.v), 0.0, 0, False, r.stamp, end=True)
        i = int(np.searchsorted(self._times, t, side="right")) - 1
        return NO_INPUT if i < 0 else self.rows[i]


#: Straight-at runs in ``examples/tank.toml``: name -> (start [deg], the tip's direction (base frame),
#: the shape it drives the jaws at). The directions point from the jaws' nearest point to the
#: shape's at the start (the tank wall, the feed pipe, the mounting tube, the turret on the base).
TANK_RUNS = {
    "wall": ((261.0, 160.0, 71.8, 28.3), (0.0, -1.0, 0.0), "wall_y"),
    "feed_pipe": ((151.9, 132.8, 39.1, 129.9), (0.072, 0.0, -0.997), "feed_pipe"),
    "mount_tube": ((172.3, 157.0, 43.1, 66.8), (0.127, -0.278, -0.952), "mount_tube"),
    "base": ((121.5, 156.4, 49.4, 306.8), (0.288, -0.596, -0.749), "turret"),
}


def constant_session(v, duration: float, *, mode: str = "tip", rate_hz: float = 10.0, jaws: int = 0,
                     t0: float = 0.0, wrist: float = 0.0) -> list[PilotInput]:
    """Rows of a pilot holding one command for ``duration`` [s], sampled at ``rate_hz`` (the last row ends it)."""
    n = max(1, int(round(duration * rate_hz)))
    return [PilotInput(mode, np.asarray(v, dtype=float), wrist, jaws, True, t0 + k / rate_hz) for k in range(n + 1)]


class WaypointPilot:
    """A pilot who watches the jaws and steers them through waypoints (closed loop on the measured joints).

    For scripted tasks done "by hand" (a pick: approach, close, lift, carry, open). ``read()``
    returns the measured joints [rad] (the arm's camera view); ``legs`` is a list of dicts with
    ``tip`` (3,) the ``jaw_tip`` origin's goal [m] (or None: stay), ``wrist`` the wrist's goal
    [rad] (or None), ``jaws`` (-1, 0, 1) and ``dwell`` [s] (a leg with no tip goal lasts that
    long; one with a tip goal ends within ``tolerance`` [m] of it, or after ``timeout`` [s]).
    Commands a tip velocity ``gain * error`` [1/s] capped at ``speed`` [m/s]; :attr:`rows` keeps every
    input it gave (a command file with :func:`write_script`). ``end`` after the last leg.
    """

    def __init__(self, robot, read, legs, *, speed: float = 0.05, gain: float = 2.0, tolerance: float = 0.003,
                 timeout: float = 20.0, wrist_gain: float = 2.0) -> None:
        from ..kinematics import Kinematics

        self.kin = Kinematics(robot)
        self.read, self.legs = read, list(legs)
        self.speed, self.gain, self.tolerance, self.timeout, self.wrist_gain = speed, gain, tolerance, timeout, wrist_gain
        self.leg = 0
        self._leg_start = None
        self.rows: list[PilotInput] = []
        #: (leg index, time it ended [s], tip error then [m]) per finished leg
        self.done: list[tuple[int, float, float]] = []

    def __call__(self, t: float) -> PilotInput:
        if self.leg >= len(self.legs):
            return PilotInput(deadman=False, stamp=t, end=True)
        leg = self.legs[self.leg]
        if self._leg_start is None:
            self._leg_start = t
        q = np.asarray(self.read(), dtype=float)
        tip = self.kin.update(q, check=False).frame_position("jaw_tip")
        err = 0.0
        v = np.zeros(3)
        if leg.get("tip") is not None:
            e = np.asarray(leg["tip"], dtype=float) - tip
            err = float(np.linalg.norm(e))
            v = self.gain * e
            n = float(np.linalg.norm(v))
            if n > self.speed:
                v *= self.speed / n
        wrist = 0.0
        if leg.get("wrist") is not None:
            wrist = float(np.clip(self.wrist_gain * (leg["wrist"] - q[3]), -P.V_MAX[3], P.V_MAX[3]))
        elapsed = t - self._leg_start
        finished = (err <= self.tolerance and elapsed >= leg.get("dwell", 0.0)) if leg.get("tip") is not None \
            else elapsed >= leg.get("dwell", 0.0)
        if leg.get("tip") is not None and elapsed >= self.timeout:
            finished = True
        if finished:
            self.done.append((self.leg, t, err))
            self.leg += 1
            self._leg_start = None
        inp = PilotInput("tip", v, wrist, int(leg.get("jaws", 0)), True, t)
        self.rows.append(inp)
        return inp


# ---------------------------------------------------------------------------------------------
# Devices

#: Gamepad stick values inside this fraction of full travel read as zero.
DEADZONE = 0.1
#: A key counts as held this long after its last press [s] (covers the terminal's auto-repeat delay).
KEY_HOLD = 0.6
#: Keyboard: key -> (axis, sign). Axes 0..2: the tip's x, y, z; 3: the wrist.
KEYS = {"w": (0, 1), "s": (0, -1), "a": (1, 1), "d": (1, -1), "r": (2, 1), "f": (2, -1), "e": (3, 1), "q": (3, -1)}
KEY_HELP = ("w/s: tip +x/-x, a/d: +y/-y, r/f: up/down, q/e: wrist, o/c: open/close jaws, space: stop, x: quit; "
            "the arm moves while a key is held")


class KeyboardPilot:
    """The terminal as the pilot's device (:data:`KEY_HELP`); a context manager (cbreak mode, restored).

    A key held (auto-repeat) moves the tip along its axis at ``speed`` [m/s] (the wrist at
    ``wrist_speed`` [rad/s]); a key counts as held :data:`KEY_HOLD` seconds after its last press, so
    letting go of every key is the deadman released. ``x`` ends the session.
    """

    def __init__(self, speed: float = 0.05, wrist_speed: float = 0.5, *, fd: int | None = None, frame=None) -> None:
        import sys

        self.fd = sys.stdin.fileno() if fd is None else fd
        if not os.isatty(self.fd):
            raise TeleopError("the keyboard pilot needs a terminal (stdin is not one); use --script FILE or --gamepad")
        self.speed, self.wrist_speed, self.frame = speed, wrist_speed, frame
        self._pressed: dict[str, float] = {}
        self._jaws = 0
        self._end = False
        self._old = None

    def __enter__(self) -> "KeyboardPilot":
        import termios
        import tty

        self._old = termios.tcgetattr(self.fd)
        tty.setcbreak(self.fd)
        return self

    def __exit__(self, *exc) -> None:
        import termios

        if self._old is not None:
            termios.tcsetattr(self.fd, termios.TCSADRAIN, self._old)
            self._old = None

    def __call__(self, t: float) -> PilotInput:
        while select.select([self.fd], [], [], 0)[0]:
            ch = os.read(self.fd, 1).decode(errors="ignore").lower()
            if ch in KEYS:
                self._pressed[ch] = t
            elif ch == "o":
                self._jaws, self._pressed["o"] = 1, t
            elif ch == "c":
                self._jaws, self._pressed["c"] = -1, t
            elif ch == " ":
                self._pressed.clear()
                self._jaws = 0
            elif ch == "x":
                self._end = True
        held = {k for k, s in self._pressed.items() if t - s <= KEY_HOLD}
        u = np.zeros(4)
        for k in held & set(KEYS):
            axis, sign = KEYS[k]
            u[axis] += sign
        jaws = self._jaws if ({"o", "c"} & held) else 0
        return PilotInput("tip", u[:3] * self.speed, u[3] * self.wrist_speed, jaws, bool(held), t, self.frame,
                          end=self._end)


class GamepadPilot:
    """A game controller through ``evdev`` (imported here; missing: TeleopError with the pip command).

    Left stick: the tip's x (forward) and y; right stick: up/down (vertical) and the wrist
    (horizontal); LB held: the deadman; A: close the jaws, B: open them (while held); X: toggle
    joint mode (left stick: base, shoulder; right stick: elbow, wrist). Full stick is
    ``max_tip_speed`` [m/s] or the rated joint speed. The input's stamp is the last time the
    device was read without error, so an unplugged gamepad holds the arm after the input timeout.
    """

    AXES = ("ABS_X", "ABS_Y", "ABS_RX", "ABS_RY")

    def __init__(self, path: str | None = None, *, max_tip_speed: float = 0.1, wrist_speed: float = 0.8,
                 frame=None) -> None:
        try:
            import evdev
        except ImportError:
            raise TeleopError("the gamepad needs the evdev package: pip install evdev "
                              "(or pip install 'alpha5_planner[gamepad]'); or use --keyboard / --script FILE") from None
        self.evdev = evdev
        paths = [path] if path else evdev.list_devices()
        dev = None
        for p in paths:
            try:
                d = evdev.InputDevice(p)
            except OSError as e:
                if path:
                    raise TeleopError(f"cannot open the gamepad {p}: {e}") from None
                continue
            caps = d.capabilities()
            if evdev.ecodes.EV_ABS in caps and evdev.ecodes.EV_KEY in caps:
                dev = d
                break
        if dev is None:
            raise TeleopError("no game controller found under /dev/input (is it plugged in, and may this user read "
                              "/dev/input/event*?); give --gamepad-device PATH, or use --keyboard / --script FILE")
        self.device = dev
        self.max_tip_speed, self.wrist_speed, self.frame = max_tip_speed, wrist_speed, frame
        self._info = {}
        for code, info in dev.capabilities().get(evdev.ecodes.EV_ABS, []):
            self._info[code] = info
        self._axis = {a: 0.0 for a in self.AXES}
        self._buttons: set[str] = set()
        self._joint = False
        self._alive = -math.inf

    def _norm(self, code, value) -> float:
        info = self._info.get(code)
        if info is None or info.max == info.min:
            return 0.0
        x = 2.0 * (value - info.min) / (info.max - info.min) - 1.0
        return 0.0 if abs(x) < DEADZONE else float(np.clip(x, -1.0, 1.0))

    def __call__(self, t: float) -> PilotInput:
        ec = self.evdev.ecodes
        try:
            while True:
                ev = self.device.read_one()
                if ev is None:
                    break
                if ev.type == ec.EV_ABS:
                    name = ec.ABS.get(ev.code)
                    if name in self._axis:
                        self._axis[name] = self._norm(ev.code, ev.value)
                elif ev.type == ec.EV_KEY:
                    names = ec.BTN.get(ev.code, ec.KEY.get(ev.code, ""))
                    for name in (names if isinstance(names, list) else [names]):
                        if ev.value:
                            self._buttons.add(name)
                            if name == "BTN_WEST" and ev.value == 1:
                                self._joint = not self._joint
                        else:
                            self._buttons.discard(name)
            self._alive = t
        except OSError:
            pass  # unplugged: the stamp stays, the arm holds after the input timeout
        a = self._axis
        deadman = "BTN_TL" in self._buttons
        jaws = -1 if ({"BTN_SOUTH", "BTN_A"} & self._buttons) else (1 if ({"BTN_EAST", "BTN_B"} & self._buttons) else 0)
        if self._joint:
            v = np.array([a["ABS_X"], -a["ABS_Y"], -a["ABS_RY"], a["ABS_RX"]]) * P.V_MAX
            return PilotInput("joint", v, 0.0, jaws, deadman, self._alive)
        v = np.array([-a["ABS_Y"], -a["ABS_X"], -a["ABS_RY"]]) * self.max_tip_speed
        return PilotInput("tip", v, a["ABS_RX"] * self.wrist_speed, jaws, deadman, self._alive, self.frame)


def camera_rotation(rpy) -> np.ndarray:
    """The rotation of a camera pose given as roll, pitch, yaw [rad] (base frame)."""
    from ..scene import rpy_matrix

    r = np.asarray(rpy, dtype=float)
    if r.shape != (3,) or not np.all(np.isfinite(r)):
        raise TeleopError(f"a camera orientation is roll pitch yaw, 3 finite angles, got {rpy!r}")
    return rpy_matrix(r)


__all__ = ["DEADZONE", "GamepadPilot", "KEYS", "KEY_HELP", "KEY_HOLD", "KeyboardPilot", "SCRIPT_COLUMNS", "TANK_RUNS",
           "ScriptedPilot", "WaypointPilot", "camera_rotation", "constant_session", "load_script", "write_script"]
