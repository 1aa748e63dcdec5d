"""The benchmark: its fixed query set, and a tiny run that writes the JSON and the docs."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from alpha5_planner.benchmark.queries import SCENE_NAMES, load_queries, load_scene, query_stats
from alpha5_planner.collision import CollisionModel
from alpha5_planner.exceptions import SceneError
from independent import path_clearance

import ompl  # noqa: E402,F401  (the dev extra installs it: a missing OMPL fails, never skips)


def test_query_set_is_large_feasible_looking_and_mostly_colliding(robot):
    qs = load_queries()
    assert len(qs) >= 200
    assert {q.scene for q in qs} == set(SCENE_NAMES)
    assert len({q.id for q in qs}) == len(qs)
    stats = query_stats(qs)
    assert stats["straight_line_collides"] > 0.5
    quick = load_queries(quick=True)
    assert 20 <= len(quick) <= 40 and {q.scene for q in quick} == set(SCENE_NAMES)
    for name in SCENE_NAMES:
        cm = CollisionModel(robot, load_scene(name))
        mine = [q for q in qs if q.scene == name]
        for q in mine:  # every endpoint inside the limits with >= 5 mm clearance
            assert robot.within_limits(q.start) and robot.within_limits(q.goal)
            assert cm.min_distance(q.start) >= 0.005 - 1e-9 and cm.min_distance(q.goal) >= 0.005 - 1e-9
        for q in mine[:5]:  # the recorded straight-line verdict is right
            assert (path_clearance(robot, load_scene(name), [q.start, q.goal], 0.002) <= 0) == q.straight_line_collides


def test_scenes_have_the_promised_obstacles():
    kinds = {n: sorted({o.kind for o in load_scene(n)}) for n in SCENE_NAMES}
    assert kinds["free"] == []
    assert kinds["tank_corner"] == ["halfspace"] and len(load_scene("tank_corner")) == 3
    assert kinds["clutter"] == ["box", "cylinder", "sphere"]
    with pytest.raises(SceneError, match="scenes are"):
        load_scene("ocean")


def test_quick_bench_writes_json_with_the_required_keys(tmp_path, capsys):
    from alpha5_planner.cli import main

    out = tmp_path / "bench.json"
    assert main(["bench", "--quick", "--limit", "3", "--methods", "ompl-rrtconnect", "rrt-star", "--no-progress",
                 "--no-micro", "--no-docs"]) == 2  # an unknown method is an error, not a silent skip
    assert "unknown method 'rrt-star'" in capsys.readouterr().err
    rc = main(["bench", "--quick", "--limit", "3", "--methods", "ompl-rrtconnect",
               "--out", str(out), "--docs", str(tmp_path / "docs"), "--no-progress", "--no-micro"])
    assert rc == 0
    rep = json.loads(out.read_text())
    assert "pf_iteration_us_p50" in rep and "floor_iteration_us_p50" in rep
    s = rep["ompl-rrtconnect"]
    for k in ("success_rate", "plan_time_ms_p50", "plan_time_ms_p95", "path_length_p50", "min_clearance_p50", "smoothness_p50"):
        assert k in s
    assert s["n"] == 3 and 0.0 <= s["success_rate"] <= 1.0 and s["success_rate"] == 1.0
    assert 0.0 < s["plan_time_ms_p50"] <= s["plan_time_ms_p95"]
    assert s["path_length_p50"] > 0.0 and s["min_clearance_min"] > 0.0
    assert rep["queries"]["n"] == 3
    md = (tmp_path / "docs" / "benchmark.md").read_text()
    assert "| ompl-rrtconnect | 3/3" in md
    for png in ("benchmark_plan_time.png", "benchmark_path_length.png", "benchmark_success.png"):
        assert (tmp_path / "docs" / png).stat().st_size > 1000


def test_bench_help_explains_the_options(capsys):
    from alpha5_planner.cli import main

    with pytest.raises(SystemExit):
        main(["bench", "--help"])
    text = capsys.readouterr().out
    for opt in ("--quick", "--out", "--methods", "--workers", "--docs", "--records"):
        assert opt in text


def test_unknown_method_is_refused():
    from alpha5_planner.benchmark.runner import run_benchmark
    from alpha5_planner.exceptions import PlanningError

    with pytest.raises(PlanningError, match="unknown method"):
        run_benchmark(load_queries(quick=True)[:1], ["rrt-star-please"], progress=False, micro=False)


def test_bench_runs_table_gives_ranges_and_same_run_ratios(tmp_path, capsys):
    """scripts/bench_runs.py over two real (quick) bench reports: a row per method, the plan-time
    medians as the min-max of the two runs, auto's median over each method's from the same run."""
    import importlib.util

    from alpha5_planner.cli import main

    files = []
    for k in range(2):
        f = tmp_path / f"r{k}.json"
        assert main(["bench", "--quick", "--limit", "2", "--methods", "auto", "pf", "--out", str(f), "--no-progress",
                     "--no-micro", "--no-docs"]) == 0
        files.append(f)
    capsys.readouterr()
    spec = importlib.util.spec_from_file_location("bench_runs", Path(__file__).resolve().parents[1] / "scripts" / "bench_runs.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.main([str(f) for f in files]) == 0
    text = capsys.readouterr().out
    reps = [json.loads(f.read_text()) for f in files]
    rows = {line.split("|")[1].strip(): line for line in text.splitlines() if line.startswith("| auto") or line.startswith("| pf")}
    assert set(rows) == {"auto", "pf"}
    lo = min(r["pf"]["plan_time_ms_p50"] for r in reps)
    hi = max(r["pf"]["plan_time_ms_p50"] for r in reps)
    assert (f"{lo:.1f}-{hi:.1f}" if f"{lo:.1f}" != f"{hi:.1f}" else f"{lo:.1f}") in rows["pf"]
    ratios = sorted(r["auto"]["plan_time_ms_p50"] / r["pf"]["plan_time_ms_p50"] for r in reps)
    assert f"{ratios[0]:.2f}" in rows["pf"] and "| 1.00 |" in rows["auto"]
    assert mod.main([str(tmp_path / "missing.json")]) == 2


def test_far_clutter_script_records_the_curve_and_the_bench_docs_show_it(tmp_path):
    """scripts/bench_far_clutter.py on a tiny curve (N = 0, 60): the far spheres are culled (few of
    the N x arm pairs kept), every query succeeds; the bench's docs then carry the curve with each
    row's ratio to the empty scene."""
    import importlib.util

    from alpha5_planner.cli import main

    spec = importlib.util.spec_from_file_location("bench_far_clutter", Path(__file__).resolve().parents[1] / "scripts" / "bench_far_clutter.py")
    far = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(far)
    docs = tmp_path / "docs"
    out = docs / "far-clutter-benchmark.json"
    assert far.main(["--counts", "0,60", "--queries", "2", "--repeats", "2", "--rounds", "2", "--configs", "5", "--out", str(out)]) == 0
    rows = json.loads(out.read_text())["rows"]
    assert [r["n"] for r in rows] == [0, 60]
    assert all(r["auto_success"] == r["queries"] == 2 and r["repeats"] == 2 and r["rounds"] == 2 for r in rows)
    with pytest.raises(SystemExit):
        far.main(["--rounds", "0"])
    n_arm = rows[0]["pairs"]
    assert rows[1]["pairs"] < n_arm + 60  # of 60 x 9 arm-sphere pairs, most are culled
    assert rows[0]["auto_ms_p50"] > 0 and rows[1]["auto_wait_ms_p50"] >= rows[1]["auto_ms_p50"]
    assert main(["bench", "--quick", "--limit", "1", "--methods", "ompl-rrtconnect", "--docs", str(docs),
                 "--no-progress", "--no-micro"]) == 0
    md = (docs / "benchmark.md").read_text()
    assert "## Far clutter" in md and "| 0 | " in md
    line = next(ln for ln in md.splitlines() if ln.startswith("| 60 | "))
    ratio = rows[1]["auto_ms_p50"] / rows[0]["auto_ms_p50"]
    assert f"({ratio:.2f})" in line


def test_iteration_script_measures_another_version_side_by_side(tmp_path, capsys):
    """scripts/bench_iteration.py --against REF: the other version really runs from its own tree
    (the code issue 17 was written on computed 6.85 pairs an iteration on these descents, this tree
    fewer), this tree's figures are those of the package measured in this process, and the ratio is
    this tree's median over the other's; a ref that is not one is refused with its name."""
    import importlib.util
    import subprocess

    from alpha5_planner.benchmark.iteration import benchmark_iteration

    root = Path(__file__).resolve().parents[1]
    if subprocess.run(["git", "-C", str(root), "cat-file", "-e", "8c4269c^{commit}"], capture_output=True).returncode:
        pytest.skip("not a git clone with the project's history (8c4269c)")
    spec = importlib.util.spec_from_file_location("bench_iteration", root / "scripts" / "bench_iteration.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    out = tmp_path / "ab.json"
    assert mod.main(["--against", "8c4269c", "--queries", "1", "--repeats", "1", "--rounds", "1", "--out", str(out)]) == 0
    rep = json.loads(out.read_text())
    (r,) = rep["rounds"]
    here = benchmark_iteration(queries=1, repeats=1)
    assert r["this"]["computed_pairs_mean"] == pytest.approx(here["computed_pairs_mean"], rel=1e-12)
    assert r["this"]["iterations"] == here["iterations"]
    assert r["other"]["computed_pairs_mean"] > r["this"]["computed_pairs_mean"]
    assert rep["ratio_p50"] == [pytest.approx(r["this"]["pf_iteration_us_p50"] / r["other"]["pf_iteration_us_p50"])]
    assert f"{rep['ratio_p50'][0]:.2f}x" in capsys.readouterr().out
    with pytest.raises(SystemExit, match="'no-such-ref': not a commit"):
        mod.main(["--against", "no-such-ref", "--rounds", "1"])
