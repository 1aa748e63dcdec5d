"""Helpers shared by the subcommands: joint vectors on the command line, with ``--deg``."""

from __future__ import annotations

import argparse

import numpy as np


def add_deg_flag(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--deg", action="store_true", help="joint values on the command line are in degrees (default radians)")


def add_q_argument(parser: argparse.ArgumentParser, flag: str, help_text: str, required: bool = True) -> None:
    parser.add_argument(
        flag, nargs=4, type=float, required=required, metavar=("BASE", "SHOULDER", "ELBOW", "WRIST"), help=help_text
    )


def q_from_args(values, deg: bool) -> np.ndarray | None:
    if values is None:
        return None
    q = np.asarray(values, dtype=float)
    return np.radians(q) if deg else q


def fmt_q(q, deg: bool) -> str:
    q = np.asarray(q, dtype=float)
    if deg:
        return "(" + ", ".join(f"{v:.2f}" for v in np.degrees(q)) + ") deg"
    return "(" + ", ".join(f"{v:.4f}" for v in q) + ") rad"
