"""The ``alpha5`` command (also ``python -m alpha5_planner``).

Each subcommand lives in its own module under :mod:`alpha5_planner.commands` with two functions,
``add_arguments(parser)`` and ``run(args) -> int``; the registry below names them, so adding a
subcommand touches one file and one line here. Command modules import their heavy
dependencies inside ``run``, so ``alpha5 --help`` stays fast.

Units: radians, metres and seconds; ``--deg`` switches joint values given or printed on the
command line to degrees.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import sys

#: name -> (module, one-line help)
COMMANDS: dict[str, tuple[str, str]] = {
    "info": ("alpha5_planner.commands.info", "print the arm's frames, limits and a configuration's clearances"),
    "demo": ("alpha5_planner.commands.demo", "the main job: plan the thesis's obstacle case and write a picture"),
    "plan": ("alpha5_planner.commands.plan", "plan a collision-free path between two configurations"),
    "bench": ("alpha5_planner.commands.bench", "benchmark the planners side by side on the same queries"),
    "emulate": ("alpha5_planner.commands.emulate", "run an emulator of the arm on a pseudo-terminal or TCP port"),
    "replay": ("alpha5_planner.commands.replay", "stream a plan or trajectory to the arm (or emulator) and record it"),
    "view": ("alpha5_planner.commands.view", "show the arm, a scene and a plan in meshcat, or write a static HTML page"),
    "react": ("alpha5_planner.commands.react", "run the reactive potential-field controller around moving obstacles"),
    "reach": ("alpha5_planner.commands.reach", "map where the jaw tip can reach (collision-free, within limits) for the operator"),
    "pick": ("alpha5_planner.commands.pick", "pick a dead fish and drop it off: plan (and replay) the whole task"),
    "teleop": ("alpha5_planner.commands.teleop", "drive the jaws by gamepad, keyboard or a command file through the safety filter"),
    "park": ("alpha5_planner.commands.park", "where the vehicle should park for each fish (robust to drift) and the order to visit them"),
}


def _available() -> dict[str, tuple[str, str]]:
    return {n: v for n, v in COMMANDS.items() if importlib.util.find_spec(v[0]) is not None}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="alpha5",
        description="Motion planning, potential fields and a serial bridge for the Reach Alpha 5. "
        "Joint vectors are (base, shoulder, elbow, wrist) in radians unless --deg is given.",
    )
    from . import __version__

    parser.add_argument("--version", action="version", version=f"alpha5_planner {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module, help_text) in _available().items():
        p = sub.add_parser(name, help=help_text, description=help_text)
        p.set_defaults(_module=module)
        importlib.import_module(module).add_arguments(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "command", None):
        parser.print_help()
        return 2
    from .exceptions import Alpha5Error

    try:
        return int(importlib.import_module(args._module).run(args) or 0)
    except Alpha5Error as e:
        print(f"alpha5 {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"alpha5 {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
