"""Recordings of a replay: time-stamped commanded and measured joints, and what they show.

The recording is a CSV written as the arm moves, one flushed line per sample, so an interrupted
run keeps every sample already measured::

    t,cmd_base,cmd_shoulder,cmd_elbow,cmd_wrist,meas_base,meas_shoulder,meas_elbow,meas_wrist

``t`` is seconds since streaming began, when the answers of one tick arrived (their mean arrival
time, i.e. when the arm measured); ``meas_*`` is what the arm answered and ``cmd_*`` the
trajectory's reference position at that same ``t`` (radians).
:func:`save_npz` and :func:`save_mat` export it for NumPy and MATLAB; :func:`tracking_error`
and :func:`plot_tracking` give the numbers and the figure of the thesis's arm test.
"""

from __future__ import annotations

import csv
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import params as P
from ..exceptions import BridgeError

#: The commanded and the measured joints' columns, in q order.
CMD_COLUMNS: tuple[str, ...] = tuple(f"cmd_{n}" for n in P.JOINT_NAMES)
MEAS_COLUMNS: tuple[str, ...] = tuple(f"meas_{n}" for n in P.JOINT_NAMES)
#: A recording's columns, as :class:`CsvRecorder` writes them.
COLUMNS: tuple[str, ...] = ("t", *CMD_COLUMNS, *MEAS_COLUMNS)


class CsvRecorder:
    """Appends samples to a recording CSV, flushing every line. A context manager."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)
        try:
            self._f = open(self.path, "w", newline="")
        except OSError as e:
            raise BridgeError(f"cannot write the recording {self.path}: {e}") from e
        self._w = csv.writer(self._f)
        self._w.writerow(COLUMNS)
        self._f.flush()
        self.samples = 0

    def append(self, t: float, cmd, meas) -> None:
        """One sample: time [s], commanded and measured joints (4 each) [rad]."""
        self._w.writerow([f"{t:.6f}", *(f"{v:.9g}" for v in cmd), *(f"{v:.9g}" for v in meas)])
        self._f.flush()
        self.samples += 1

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()

    def __enter__(self) -> CsvRecorder:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@dataclass(frozen=True)
class Recording:
    """A recording read back.

    Attributes:
        t: sample times, shape (N,) [s].
        cmd: commanded (reference) joints, shape (N, 4) [rad]; None only when read with
            ``commanded=False`` from a file without ``cmd_*`` columns.
        meas: measured joints, shape (N, 4) [rad].
    """

    t: np.ndarray
    cmd: np.ndarray | None
    meas: np.ndarray

    def __len__(self) -> int:
        return int(self.t.size)


def load_recording(path: str | Path, *, commanded: bool = True) -> Recording:
    """Read a recording CSV: the one reader of the format (the viewer's uses it too).

    Columns are found by name in the header: ``t`` and ``meas_*`` always, ``cmd_*`` too unless
    ``commanded=False`` (then ``cmd`` is None for a file without them); other columns are ignored
    (a task replay's ``phase`` and jaws). A line that is not a sample (a last line cut short by an
    interruption, the reactive controller's ``# status`` trailer) is skipped. Raises BridgeError for
    a file that cannot be read or lacks a needed column.
    """
    path = Path(path)
    try:
        with open(path, newline="") as f:
            rows = list(csv.reader(f))
    except OSError as e:
        raise BridgeError(f"cannot read the recording {path}: {e}") from e
    except UnicodeDecodeError as e:
        raise BridgeError(f"the recording {path} is not UTF-8 text (byte {e.start}); a recording is a CSV") from None
    header = [c.strip() for c in rows[0]] if rows else []
    has_cmd = all(c in header for c in CMD_COLUMNS)
    needed = ("t", *MEAS_COLUMNS, *(CMD_COLUMNS if commanded else ()))
    missing = [c for c in needed if c not in header]
    if missing:
        optional = "" if commanded else f" (and optionally {','.join(CMD_COLUMNS)})"
        raise BridgeError(f"{path} is not a recording: it lacks the column(s) {', '.join(missing)}; it needs "
                          f"{','.join(needed)}{optional}; its header is {','.join(header) or '(empty)'}")
    wanted = [header.index(c) for c in ("t", *MEAS_COLUMNS, *(CMD_COLUMNS if has_cmd else ()))]
    data = []
    for r in rows[1:]:
        if len(r) != len(header):
            continue
        try:
            data.append([float(r[i]) for i in wanted])
        except ValueError:
            continue
    a = np.array(data, dtype=float).reshape(-1, len(wanted))
    n = P.NQ
    return Recording(t=a[:, 0], cmd=a[:, 1 + n:1 + 2 * n] if has_cmd else None, meas=a[:, 1:1 + n])


def side_file(record: str | Path, kind: str) -> Path:
    """``REC.<kind>.csv`` beside a recording ``REC.csv`` (a reactive run writes ``obstacles`` and ``ticks``)."""
    stem = Path(record).with_suffix("")
    return stem.with_name(f"{stem.name}.{kind}.csv")


def load_obstacle_log(path: str | Path) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """Read an obstacle log, a reactive run's ``REC.obstacles.csv``: ``(t (N,), {name: (N, 3)})`` [s, m].

    Its header is ``t,<name>_x,<name>_y,<name>_z,...``; comment lines and rows that are not
    samples (cut short) are skipped. The one reader of the format (the reactive run's and the
    viewer's). Raises BridgeError for a file that cannot be read or a header not of that form.
    """
    path = Path(path)
    try:
        with open(path, newline="") as f:
            rows = [r for r in csv.reader(f) if r and not r[0].startswith("#")]
    except OSError as e:
        raise BridgeError(f"cannot read the obstacle log {path}: {e}") from e
    except UnicodeDecodeError as e:
        raise BridgeError(f"the obstacle log {path} is not UTF-8 text (byte {e.start}); an obstacle log is a CSV") from None
    head = [c.strip() for c in rows[0]] if rows else []
    n = (len(head) - 1) // 3
    names = [head[1 + 3 * i][:-2] for i in range(n)]
    if (not head or head[0] != "t" or (len(head) - 1) % 3
            or head[1:] != [f"{name}_{axis}" for name in names for axis in "xyz"]):
        raise BridgeError(f"{path} is not an obstacle log: its header must be t,<name>_x,<name>_y,<name>_z,...")
    data = []
    for r in rows[1:]:
        if len(r) != len(head):
            continue
        try:
            data.append([float(v) for v in r])
        except ValueError:
            continue
    a = np.array(data, dtype=float).reshape(-1, len(head))
    return a[:, 0], {name: a[:, 1 + 3 * i:4 + 3 * i] for i, name in enumerate(names)}


def save_npz(rec: Recording, path: str | Path) -> None:
    """NumPy archive with arrays ``t`` (N,), ``cmd`` (N, 4), ``meas`` (N, 4) and ``joint_names``."""
    np.savez(path, t=rec.t, cmd=rec.cmd, meas=rec.meas, joint_names=np.array(P.JOINT_NAMES))


def save_mat(rec: Recording, path: str | Path) -> None:
    """MATLAB .mat file with variables ``t`` (N x 1), ``cmd``, ``meas`` (N x 4) and ``joint_names``."""
    from scipy.io import savemat

    savemat(str(path), {"t": rec.t[:, None], "cmd": rec.cmd, "meas": rec.meas,
                        "joint_names": np.array(P.JOINT_NAMES, dtype=object)})


@dataclass(frozen=True)
class TrackingError:
    """How closely the arm followed, per joint (base, shoulder, elbow, wrist).

    Attributes:
        max_abs: largest |measured - commanded| over the recording [rad].
        rms: root mean square of measured - commanded [rad].
        final: measured - goal at the last sample [rad].
    """

    max_abs: np.ndarray
    rms: np.ndarray
    final: np.ndarray


def tracking_error(rec: Recording, goal=None) -> TrackingError:
    """Tracking error of a recording; ``goal`` [rad] defaults to the last commanded joints."""
    if len(rec) == 0:
        raise BridgeError("the recording has no samples")
    e = rec.meas - rec.cmd
    goal = rec.cmd[-1] if goal is None else np.asarray(goal, dtype=float)
    return TrackingError(max_abs=np.max(np.abs(e), axis=0), rms=np.sqrt(np.mean(e * e, axis=0)),
                         final=rec.meas[-1] - goal)


def format_tracking(err: TrackingError, deg: bool = False) -> str:
    """A small table of the tracking error, in radians (or degrees)."""
    conv, unit = (np.degrees, "deg") if deg else ((lambda x: x), "rad")
    lines = [f"tracking error [{unit}]   " + "  ".join(f"{n:>9}" for n in P.JOINT_NAMES)]
    for label, v in (("max |meas - cmd|", err.max_abs), ("rms  (meas - cmd)", err.rms), ("final (meas - goal)", err.final)):
        lines.append(f"{label:<24}" + "  ".join(f"{x:9.4f}" for x in conv(v)))
    return "\n".join(lines)


def plot_tracking(rec: Recording, path: str | Path, title: str | None = None) -> None:
    """Commanded against measured, per joint, in degrees: the figure of the thesis's arm test."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(P.NQ, 1, figsize=(8, 9), sharex=True)
    for j, ax in enumerate(axes):
        ax.plot(rec.t, np.degrees(rec.cmd[:, j]), label="commanded", lw=1.5)
        ax.plot(rec.t, np.degrees(rec.meas[:, j]), "--", label="measured", lw=1.2)
        ax.set_ylabel(f"{P.JOINT_NAMES[j]} [deg]")
        ax.grid(True, alpha=0.3)
    axes[0].legend(loc="best")
    axes[-1].set_xlabel("t [s]")
    fig.suptitle(title or "Replay: commanded and measured joints")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
