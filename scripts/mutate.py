"""Mutation testing of the modules that keep the arm safe or the answers right (mutmut 3).

Each module is mutated on its own, in its own scratch copy of the repository under
``out/mutate/<module>/``, and each mutant runs only that module's fast tests (``MODULES`` below:
the per-module test selection). mutmut narrows further to the tests that execute the mutated
function. The score of each module is printed and written to ``out/mutate/scores.json``;
surviving mutants are listed (``mutmut show NAME`` inside the module's folder shows the diff).

    python scripts/mutate.py                      # every module (slow: tens of minutes)
    python scripts/mutate.py protocol linesearch  # some modules, by key
    python scripts/mutate.py --list               # the modules and their tests

Run it under ``nice`` on a shared machine (``make mutate`` does). Not part of CI.
"""

from __future__ import annotations

import argparse
import fnmatch
import json
import math
import os
import re
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
OUT = ROOT / "out" / "mutate"

#: key -> (module file, the fast test files that guard it)
MODULES: dict[str, tuple[str, list[str]]] = {
    "protocol": ("alpha5_planner/bridge/protocol.py", ["tests/test_protocol.py", "tests/test_protocol_edges.py"]),
    "linesearch": ("alpha5_planner/search/linesearch.py", ["tests/test_search.py", "tests/test_closed_forms.py", "tests/test_linesearch_mutants.py"]),
    "repulsive": ("alpha5_planner/fields/repulsive.py", ["tests/test_fields.py", "tests/test_closed_forms.py"]),
    "attractive": ("alpha5_planner/fields/attractive.py", ["tests/test_fields.py", "tests/test_closed_forms.py"]),
    "scene": ("alpha5_planner/scene/core.py", ["tests/test_scene.py", "tests/test_scene_roundtrip.py", "tests/test_scene_mutants.py"]),
    # scene.py's reading and writing of scene files (issue 16): the parsers, validators and writers,
    # the Scene methods a file's round trip goes through, and the editing methods and shape
    # shortcuts (cheap to test exactly); not the pose queries of the collision models
    "scene_io": ("alpha5_planner/scene/core.py", ["tests/test_scene.py", "tests/test_scene_roundtrip.py", "tests/test_scene_mutants.py"]),
    # the safety and streaming code (issue 16): their own fast tests, the in-process emulator on a
    # real pty, a few seconds a mutant (test_bridge_faults/_streaming/test_wire stream over a pty
    # to an emulator process, ~30 s a mutant: hours for these modules; they are not selected)
    "safety": ("alpha5_planner/bridge/safety.py", ["tests/test_safety_mutants.py"]),
    "streamer": ("alpha5_planner/bridge/streamer.py", ["tests/test_streamer_mutants.py"]),
    "collision": ("alpha5_planner/collision/model.py", ["tests/test_collision.py", "tests/test_closed_forms.py"]),
    # the fields' pair bookkeeping (issue 16's "the fields"): FieldState's lazy update from its
    # lever bounds, the bounds it gives the descent, the descent's step certificate, the gradient
    # accumulation (the terms are keys repulsive/attractive, the compiled loops field_kernels)
    "field_state": ("alpha5_planner/fields/base.py", ["tests/test_fields.py", "tests/test_closed_forms.py", "tests/test_field_state_mutants.py"]),
    # the execution check and the setpoint schedule (issue 11): what reaches the arm. Pure, no pty.
    "execution": ("alpha5_planner/execution.py", ["tests/test_execution.py", "tests/test_execution_edges.py", "tests/test_execution_mutants.py"]),
    "schedule": ("alpha5_planner/bridge/schedule.py", ["tests/test_execution.py", "tests/test_execution_edges.py", "tests/test_execution_mutants.py"]),
    # the compiled field kernels (candidate pairs, bounds, the repulsion and the gradient assembly)
    "field_kernels": ("alpha5_planner/fields/_kernels.py", ["tests/test_fields.py", "tests/test_closed_forms.py"]),
    # the lever bounds the certified advancement steps by (issue 17): an unsound bound is a missed contact
    "motion_bounds": ("alpha5_planner/collision/motion_bounds.py", ["tests/test_motion_bounds.py", "tests/test_collision_paths.py"]),
    # plan()'s own final check of a planner's path (one sweep over two fresh models of the real
    # arm, its crude reach bounds, the clearances): the fast tests of those functions
    "final_check": ("alpha5_planner/planning/check.py", [
        "tests/test_final_check_mutants.py",
        "tests/test_culling.py::test_final_check_reach_filter_keeps_everything_the_arm_can_touch",
        "tests/test_culling.py::test_final_check_leaves_out_only_pairs_that_stay_beyond_its_bound",
        "tests/test_culling.py::test_final_check_keeps_every_pair_that_could_break_a_margin_above_its_bound",
        "tests/test_guards.py::test_plan_refuses_a_planners_bad_result",
        "tests/test_guards.py::test_plan_keeps_an_honest_failure_and_still_checks_its_path",
        "tests/test_clearance.py::test_free_space_has_no_obstacle_clearance_and_says_so",
        "tests/test_dense_check.py::test_final_check_models_follow_the_scene",
    ]),
    # collision.py's path checks only (conservative advancement, the dense check, densify): the
    # pty-free tests that check them against an independent dense sampling
    "collision_paths": ("alpha5_planner/collision/model.py", [
        "tests/test_collision.py",
        "tests/test_collision_paths.py",
        "tests/test_collision_mutants.py",
        "tests/test_motion_bounds.py",  # the second-order certificate's walks (how many Coal calls, the same verdicts)
        "tests/test_culling.py::test_segment_clear_against_a_dense_check",
        "tests/test_culling.py::test_check_path_carries_slack_across_vertices",
        "tests/test_culling.py::test_scan_compiled_matches_numpy",
        "tests/test_culling.py::test_margin_beyond_the_culling_distance_is_refused",
    ]),
}
# the numpy twin of the compiled bookkeeping (collision/scan.py's _scan_py; _scan is what runs
# with numba): its mutants run in the twin comparisons and in the tests that force it into
# _advance, the same tests as the path checks'
MODULES["collision_scan"] = ("alpha5_planner/collision/scan.py", MODULES["collision_paths"][1])

#: key -> mutmut mutant-name patterns (fnmatch) when only some functions of the module are mutated
FUNCTIONS: dict[str, list[str]] = {
    "scene_io": [
        *(f"alpha5_planner.scene.core.x_{f}__mutmut_*" for f in (
            "rpy_matrix", "_vec", "_positive", "_finite", "_mesh_scale", "_check_mesh_file", "_task_from_dict")),
        *(f"alpha5_planner.scene.core.x\u01c1Obstacle\u01c1{m}__mutmut_*" for m in (
            "from_dict", "to_dict", "position_at", "velocity_at",
            "point", "sphere", "box", "cylinder", "capsule", "halfspace", "floor")),
        *(f"alpha5_planner.scene.core.x\u01c1Scene\u01c1{m}__mutmut_*" for m in (
            "__init__", "add", "obstacle", "pose", "from_dict", "from_toml", "to_dict", "to_toml",
            "move", "copy", "remove", "set_time")),
    ],
    "final_check": [
        f"alpha5_planner.planning.check.x_{f}__mutmut_*" for f in ("_final_check", "_near_pairs", "_build_near_pairs", "_self_sweep", "_reach_split", "_shape_reach")
    ],
    "collision_paths": [
        "alpha5_planner.collision.model.x*CollisionModel*segment_clear__mutmut_*",
        "alpha5_planner.collision.model.x*CollisionModel*_advance__mutmut_*",
        "alpha5_planner.collision.model.x*CollisionModel*check_path__mutmut_*",
        "alpha5_planner.collision.model.x_densify__mutmut_*",
        "alpha5_planner.collision.model.x__subdivide__mutmut_*",
    ],
    "collision_scan": ["alpha5_planner.collision.scan.x__scan_py__mutmut_*"],
}


#: key -> environment of its test runs. Code compiled with numba from the mutated source would
#: compile mutmut's trampolines and fail for every mutant (false kills): these keys run their
#: tests with the JIT off, the same loops in Python.
ENV: dict[str, dict[str, str]] = {
    "motion_bounds": {"NUMBA_DISABLE_JIT": "1"},
    "field_kernels": {"NUMBA_DISABLE_JIT": "1"},
}

#: mutmut's default ``timeout_multiplier``: a mutant's tests get ``(estimate + 1 s) x multiplier``
#: of wall time (twice that of CPU time) before they count as a timeout (killed), where
#: ``estimate`` is what the same tests took in mutmut's clean run
TIMEOUT_MULTIPLIER = 15.0
#: key -> its own multiplier. The path checks' walks have many mutants that loop (a certificate
#: that never advances the walk): at mutmut's 15x each of them holds the run for 1.5-6 minutes
#: (their tests take 6-23 s), about two hours in all; at 4x a normal mutant still has four times
#: its clean run's time, and the key runs in about an hour. Pausing a run (SIGSTOP) counts as wall
#: time: give such a run ``--timeout-multiplier 60``.
TIMEOUT_MULTIPLIERS: dict[str, float] = {
    "collision_paths": 4.0,
    "collision_scan": 4.0,
}


def _tracked_files() -> list[str]:
    out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    return [f for f in out.splitlines() if not f.startswith(("notebooks/", "docs/")) or f.endswith(".md")]


def mutmut_config(key: str, timeout_multiplier: float | None = None) -> str:
    """The ``[tool.mutmut]`` table of ``key``'s scratch copy (its module, its tests, its timeout)."""
    module, tests = MODULES[key]
    if timeout_multiplier is None:
        timeout_multiplier = TIMEOUT_MULTIPLIERS.get(key, TIMEOUT_MULTIPLIER)
    # the repository's own addopts stay (-m "not slow": slow tests are never selected)
    return (
        "\n[tool.mutmut]\n"
        'source_paths = ["alpha5_planner"]\n'
        'also_copy = ["urdf/", "scripts/", "examples/", "docs/", "README.md", "Makefile"]\n'
        f'only_mutate = ["{module}"]\n'
        f"pytest_add_cli_args_test_selection = {json.dumps(tests)}\n"
        'pytest_add_cli_args = ["-p", "no:cacheprovider", "-x", "-q"]\n'
        "use_git_change_detection = false\n"
        f"timeout_multiplier = {float(timeout_multiplier)!r}\n"
    )


def _prepare(key: str, timeout_multiplier: float | None = None) -> Path:
    work = OUT / key
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    for f in _tracked_files():
        src = ROOT / f
        if src.is_file():
            dst = work / f
            dst.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, dst)
    for f in ("urdf/alpha5.urdf",):  # generated files the package needs, if untracked
        if (ROOT / f).exists() and not (work / f).exists():
            shutil.copy2(ROOT / f, work / f)
    text = (work / "pyproject.toml").read_text()
    text = re.sub(r"\n\[tool\.mutmut\][^\[]*", "\n", text)
    (work / "pyproject.toml").write_text(text + mutmut_config(key, timeout_multiplier))
    return work


def _results(work: Path, env, patterns=()) -> dict[str, list[str]]:
    out = subprocess.run([sys.executable, "-m", "mutmut", "results", "--all", "true"], cwd=work, env=env, capture_output=True, text=True)
    by: dict[str, list[str]] = {}
    for line in out.stdout.splitlines():
        m = re.match(r"\s*(\S+):\s*(.+?)\s*$", line)
        if m and (not patterns or any(fnmatch.fnmatch(m.group(1), p) for p in patterns)):
            by.setdefault(m.group(2), []).append(m.group(1))
    return by


def run(key: str, max_children: int, timeout_multiplier: float | None = None) -> dict:
    work = _prepare(key, timeout_multiplier)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    env["PYTHONPATH"] = str(work)
    env.setdefault("MPLBACKEND", "Agg")
    env.update(ENV.get(key, {}))
    t0 = time.monotonic()
    patterns = FUNCTIONS.get(key, [])
    proc = subprocess.run([sys.executable, "-m", "mutmut", "run", "--max-children", str(max_children), *patterns], cwd=work, env=env, capture_output=True, text=True)
    (work / "mutmut-run.log").write_text(proc.stdout + proc.stderr)
    by = _results(work, env, patterns)
    killed = len(by.get("killed", [])) + len(by.get("timeout", []))
    survived = by.get("survived", []) + by.get("no tests", [])  # a mutant no test runs is not killed
    counted = killed + len(survived)
    res = {
        "module": MODULES[key][0],
        "tests": MODULES[key][1],
        "functions": patterns,
        "mutants": sum(len(v) for v in by.values()),
        "killed": killed,
        "survived": len(survived),
        "no_tests": len(by.get("no tests", [])),
        "other": {k: len(v) for k, v in by.items() if k not in ("killed", "timeout", "survived", "no tests")},
        "score": killed / counted if counted else float("nan"),
        "survivors": survived,
        "seconds": round(time.monotonic() - t0, 1),
        "returncode": proc.returncode,
    }
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("modules", nargs="*", help=f"module keys (default: all): {', '.join(MODULES)}")
    ap.add_argument("--list", action="store_true", help="print the modules and their tests, then exit")
    ap.add_argument("--max-children", type=int, default=1, help="parallel mutant runs (default 1: a shared machine)")
    ap.add_argument("--timeout-multiplier", type=float, default=None, metavar="X",
                    help="a mutant's tests get (their clean run's time + 1 s) x X of wall time before they count "
                         f"as a timeout (killed); default {TIMEOUT_MULTIPLIER:g} (mutmut's), "
                         + ", ".join(f"{k} {v:g}" for k, v in TIMEOUT_MULTIPLIERS.items())
                         + "; raise it for a run that will be paused (SIGSTOP counts as wall time)")
    a = ap.parse_args(argv)
    if a.timeout_multiplier is not None and not (math.isfinite(a.timeout_multiplier) and a.timeout_multiplier >= 1.0):
        ap.error(f"--timeout-multiplier must be a number of at least 1 (a mutant needs at least its clean run's time), got {a.timeout_multiplier!r}")
    if a.max_children < 1:
        ap.error(f"--max-children must be at least 1, got {a.max_children}")
    if a.list:
        for k, (m, t) in MODULES.items():
            print(f"{k:16s} {m:45s} {' '.join(t)}" + (f"  (only {' '.join(FUNCTIONS[k])})" if k in FUNCTIONS else ""))
        return 0
    keys = a.modules or list(MODULES)
    bad = [k for k in keys if k not in MODULES]
    if bad:
        print(f"unknown module key(s) {bad}; allowed: {', '.join(MODULES)}", file=sys.stderr)
        return 2
    OUT.mkdir(parents=True, exist_ok=True)
    scores_file = OUT / "scores.json"
    for k in keys:
        print(f"[mutate] {k}: {MODULES[k][0]} against {' '.join(MODULES[k][1])}", flush=True)
        r = run(k, a.max_children, a.timeout_multiplier)
        scores = json.loads(scores_file.read_text()) if scores_file.exists() else {}  # another run may have written
        scores[k] = r
        scores_file.write_text(json.dumps(scores, indent=1))
        print(f"[mutate] {k}: {r['killed']}/{r['killed'] + r['survived']} killed ({100 * r['score']:.1f} %; {r['no_tests']} run by no test), other {r['other']}, {r['seconds']} s", flush=True)
        if r["returncode"]:
            print(f"[mutate] {k}: mutmut exited {r['returncode']}; see {OUT / k / 'mutmut-run.log'}", flush=True)
        for s in r["survivors"]:
            print(f"    survived: {s}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
