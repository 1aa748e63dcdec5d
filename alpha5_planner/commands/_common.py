"""Helpers shared by the subcommands: joint vectors on the command line, with ``--deg``, and
argument types that refuse bad values at parse time (a one-line error, exit 2)."""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np

from ..exceptions import ConfigurationError


def add_deg_flag(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--deg", action="store_true", help="joint values on the command line are in degrees (default radians)")


def add_q_argument(parser: argparse.ArgumentParser, flag: str, help_text: str, required: bool = True) -> None:
    # nargs="+" and a count check in q_from_args: five values say "expected 4 joint values", not argparse's
    # "expected 4 arguments" (or a silently misread next option)
    parser.add_argument(
        flag, nargs="+", type=float, required=required, metavar="Q",
        help=f"{help_text} [4 values: base shoulder elbow wrist]",
    )


def q_from_args(values, deg: bool, flag: str = "joint values") -> np.ndarray | None:
    """The joint vector [rad] of a ``--start``/``--goal``/``--q`` option (ConfigurationError if malformed)."""
    if values is None:
        return None
    q = np.asarray(values, dtype=float)
    if q.shape != (4,):
        raise ConfigurationError(
            f"{flag}: expected 4 joint values (base shoulder elbow wrist), got {q.size}: {' '.join(f'{v:g}' for v in q)}"
        )
    if not np.all(np.isfinite(q)):
        raise ConfigurationError(f"{flag}: joint values must be finite numbers, got {' '.join(f'{v:g}' for v in q)}")
    if not deg and np.any(np.abs(q) > 2 * math.pi):
        raise ConfigurationError(
            f"{flag}: {' '.join(f'{v:g}' for v in q)} is more than 2 pi: joint values are radians; add --deg for degrees"
        )
    return np.radians(q) if deg else q


def fmt_q(q, deg: bool) -> str:
    q = np.asarray(q, dtype=float)
    if deg:
        return "(" + ", ".join(f"{v:.2f}" for v in np.degrees(q)) + ") deg"
    return "(" + ", ".join(f"{v:.4f}" for v in q) + ") rad"


# -- argparse types: a bad value is an "argument --x: ..." error with exit 2, before any work -----
def positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {v}")
    return v


def seed_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 0, got {text!r}") from None
    if v < 0:
        raise argparse.ArgumentTypeError(f"a seed is a whole number >= 0, got {v}")
    return v


def positive_float(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"expected a positive finite number, got {text!r}")
    return v


def tcp_port(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a TCP port number 0..65535, got {text!r}") from None
    if not 0 <= v <= 65535:
        raise argparse.ArgumentTypeError(f"a TCP port is 0..65535 (0: any free port), got {v}")
    return v


def check_output(path, flag: str) -> Path | None:
    """``path`` as a Path whose folder exists and that is not a folder itself (checked before any work)."""
    if path is None or path == "":
        return None
    p = Path(path)
    if p.is_dir():
        raise ConfigurationError(f"{flag} {str(p)!r} is a folder; give a file name")
    parent = p.parent if str(p.parent) else Path(".")
    if not parent.is_dir():
        raise ConfigurationError(f"{flag} {str(p)!r}: the folder {str(parent)!r} does not exist (create it first)")
    return p


def refuse_overwriting_inputs(outputs: dict, inputs: dict, scene=None) -> None:
    """No output may overwrite an input: ConfigurationError if any output file (``{flag: path}`` or
    ``(flag, path)`` pairs, None for an option not given) is the same file as an input (``{label: path}``: the plan, a
    CSV, ...), the scene TOML ``scene`` or any file it references (its meshes and point clouds),
    or another output. Checked before any work."""
    import os

    from ..execution import scene_files

    def same(a: Path, b: Path) -> bool:
        try:
            if a.exists() and b.exists():
                return os.path.samefile(a, b)
        except OSError:
            pass
        return a.resolve() == b.resolve()

    taken = [(label, Path(p)) for label, p in inputs.items() if p not in (None, "")]
    if scene not in (None, ""):
        taken.append((f"the scene {str(scene)!r}", Path(scene)))
        taken += [(f"the scene's obstacle {name!r} file", f) for name, f in scene_files(scene)]
    for flag, out in (outputs.items() if isinstance(outputs, dict) else outputs):
        if out in (None, ""):
            continue
        out = Path(out)
        for label, p in taken:
            if same(out, p):
                raise ConfigurationError(
                    f"{flag} {str(out)!r} is {label} ({str(p)!r}): an output never overwrites an input; give another file name"
                )
        taken.append((f"the output of {flag}", out))
