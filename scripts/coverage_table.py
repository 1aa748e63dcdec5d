"""Print the line and branch coverage of the safety modules from a coverage JSON report.

    python -m pytest --cov=alpha5_planner --cov-branch --cov-report=json:out/coverage.json
    python scripts/coverage_table.py out/coverage.json

(``make coverage`` does both.) The table is the one in ``docs/testing.md``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

#: The modules that keep the arm safe or the answers right (the mutation-tested set).
SAFETY_MODULES = [
    "alpha5_planner/bridge/protocol.py",
    "alpha5_planner/bridge/safety.py",
    "alpha5_planner/bridge/streamer.py",
    "alpha5_planner/execution.py",
    "alpha5_planner/bridge/schedule.py",
    "alpha5_planner/collision/model.py",
    "alpha5_planner/collision/motion_bounds.py",
    "alpha5_planner/fields/base.py",
    "alpha5_planner/fields/repulsive.py",
    "alpha5_planner/fields/attractive.py",
    "alpha5_planner/fields/_kernels.py",
    "alpha5_planner/search/linesearch.py",
    "alpha5_planner/scene/core.py",
    "alpha5_planner/planning/core.py",
    "alpha5_planner/planning/check.py",
]


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 1:
        print("usage: coverage_table.py COVERAGE.json", file=sys.stderr)
        return 2
    data = json.loads(Path(argv[0]).read_text())
    files = {k.replace("\\\\", "/"): v for k, v in data["files"].items()}
    print(f"{'module':42s} {'lines':>7s} {'branches':>9s}  missing lines")
    for m in SAFETY_MODULES:
        f = next((v for k, v in files.items() if k.endswith(m)), None)
        if f is None:
            print(f"{m:42s} {'-':>7s} {'-':>9s}  (not in this tree)")
            continue
        s = f["summary"]
        lines = 100.0 * s["covered_lines"] / max(1, s["num_statements"])
        br = 100.0 * s["covered_branches"] / max(1, s["num_branches"]) if s.get("num_branches") else float("nan")
        print(f"{m:42s} {lines:6.1f}% {br:8.1f}%  {len(f['missing_lines'])}")
    t = data["totals"]
    lines = 100.0 * t["covered_lines"] / max(1, t["num_statements"])
    br = 100.0 * t["covered_branches"] / max(1, t["num_branches"])
    print(f"{'whole package':42s} {lines:6.1f}% {br:8.1f}%  {t['missing_lines']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
