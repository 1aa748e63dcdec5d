#!/usr/bin/env python3
"""Write urdf/alpha5.urdf from the parameter table in alpha5_planner/params.py.

Usage: python scripts/generate_urdf.py [--check] [--out PATH]

  --check     do not write; exit 1 if the committed file differs from the table
  --out PATH  where to write (default: urdf/alpha5.urdf at the repository root)
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from alpha5_planner.urdf import urdf_text  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if the file on disk differs from the table")
    parser.add_argument("--out", type=Path, default=ROOT / "urdf" / "alpha5.urdf", help="output path")
    args = parser.parse_args(argv)
    text = urdf_text()
    if args.check:
        same = args.out.exists() and args.out.read_text() == text
        print(f"{args.out}: {'up to date' if same else 'DIFFERS from params.py; run scripts/generate_urdf.py'}")
        return 0 if same else 1
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(text)
    print(f"wrote {args.out} ({len(text)} bytes)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
