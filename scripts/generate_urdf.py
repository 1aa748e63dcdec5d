#!/usr/bin/env python3
"""Write urdf/alpha5.urdf from the parameter table in alpha5_planner/params.py, and urdf/alpha5.srdf
(planning groups and disabled link pairs) from the pair lists the collision model uses.

Usage: python scripts/generate_urdf.py [--check] [--out PATH] [--srdf-out PATH]

  --check          do not write; exit 1 if a committed file differs from what would be written
  --out PATH       where to write the URDF (default: urdf/alpha5.urdf at the repository root)
  --srdf-out PATH  where to write the SRDF (default: urdf/alpha5.srdf at the repository root)
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from alpha5_planner.urdf import srdf_text, urdf_text  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if the file on disk differs from the table")
    parser.add_argument("--out", type=Path, default=ROOT / "urdf" / "alpha5.urdf", help="URDF output path")
    parser.add_argument("--srdf-out", type=Path, default=ROOT / "urdf" / "alpha5.srdf", help="SRDF output path")
    args = parser.parse_args(argv)
    files = ((args.out, urdf_text()), (args.srdf_out, srdf_text()))
    if args.check:
        bad = 0
        for path, text in files:
            same = path.exists() and path.read_text() == text
            bad += not same
            print(f"{path}: {'up to date' if same else 'DIFFERS from the tables; run scripts/generate_urdf.py'}")
        return 1 if bad else 0
    for path, text in files:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
        print(f"wrote {path} ({len(text)} bytes)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
