"""``alpha5 demo``: the main job. Until the planner lands: load the arm and check the thesis case."""

from __future__ import annotations


def add_arguments(parser) -> None:
    parser.add_argument("--out", default="out", help="folder for the demo's outputs (default: out/)")


def run(args) -> int:
    from . import info

    class A:
        q = None
        scene = None
        deg = False

    return info.run(A())
