"""Batch runs: stable task identity, the same results on a process pool and a Dask cluster,
and a resumed run that ends with the same file as an uninterrupted one."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import pytest

import alpha5_planner
from alpha5_planner.batch import SerialExecutor, Task, canonical, read_results, run_batch, scene_spec
from alpha5_planner.exceptions import PlanningError
from alpha5_planner.queries import load_queries
from alpha5_planner.scene import thesis_scene

import ompl  # noqa: E402,F401  (the dev extra installs it: a missing OMPL fails, never skips)

OPTS = {"time_limit": 5.0, "simplify": False}


@pytest.fixture(scope="module")
def tasks():
    qs = load_queries(quick=True)
    picked = [qs[0], qs[1], qs[10], qs[20]]  # free, free, tank corner, clutter
    out = [Task.make(q.start, q.goal, q.scene, "ompl-rrtconnect", OPTS, tags={"query": q.id}) for q in picked]
    # and one with an inline scene (the thesis's point obstacle), as sweeps build them
    out.append(Task.make([0.0873, 1.5708, 2.1817, 0.0], [0.0873, 3.4034, 1.1519, 0.0], scene_spec(thesis_scene()),
                         "ompl-rrtconnect", OPTS, tags={"query": "thesis-4.4"}))
    return out


def test_task_identity_is_content_hashed_and_stable(tasks):
    t = tasks[0]
    same = Task.make(list(t.q_start), list(t.q_goal), t.scene, t.method, dict(reversed(list(OPTS.items()))), tags=t.tags_dict)
    assert same.key == t.key and same.seed == t.seed  # option order does not matter
    assert Task.make(t.q_start, t.q_goal, t.scene, t.method, OPTS, repeat=1, tags=t.tags_dict).seed != t.seed
    assert Task.make(t.q_start, t.q_goal, t.scene, "pf", OPTS, tags=t.tags_dict).key != t.key
    assert 0 <= t.seed < 2**63
    # not Python's salted hash(): another interpreter with another hash seed agrees
    code = ("from alpha5_planner.batch import Task; import json, sys; d = json.loads(sys.argv[1]); "
            "print(Task.make(d['q_start'], d['q_goal'], d['scene'], d['method'], d['options'], tags=d['tags']).key)")
    env = dict(os.environ, PYTHONHASHSEED="12345")
    out = subprocess.run([sys.executable, "-c", code, json.dumps(t.identity())], capture_output=True, text=True, env=env, check=True)
    assert out.stdout.strip() == t.key


def test_bad_tasks_raise():
    with pytest.raises(PlanningError, match="4 joint values"):
        Task.make([0, 0, 0], [0, 0, 0, 0], "free", "pf")
    with pytest.raises(PlanningError, match="Task objects"):
        run_batch([{"q_start": [0, 0, 0, 0]}], None, SerialExecutor(), progress=False)


def test_process_pool_and_dask_local_cluster_give_the_same_results(tasks, tmp_path):
    import distributed  # the dev extra installs it: missing, the test fails
    with ProcessPoolExecutor(max_workers=2) as pool:
        a = run_batch(tasks, tmp_path / "pool.jsonl", pool, progress=False)
    assert all(r["success"] for r in a), [r["message"] for r in a]
    assert [r["key"] for r in a] == [t.key for t in tasks]  # task order
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None) as cluster, \
            distributed.Client(cluster) as client:
        b = run_batch(tasks, tmp_path / "dask.jsonl", client.get_executor(), progress=False)
    assert canonical(a) == canonical(b)
    assert canonical(read_results(tmp_path / "pool.jsonl")) == canonical(read_results(tmp_path / "dask.jsonl"))


def test_interrupted_run_resumed_gives_the_uninterrupted_file(tasks, tmp_path):
    full = tmp_path / "full.jsonl"
    ref = run_batch(tasks, full, SerialExecutor(), progress=False)

    part = tmp_path / "part.jsonl"

    class Stop(Exception):
        pass

    def stop_after_two(i, rec):
        if len(read_results(part)) >= 2:
            raise Stop

    with pytest.raises(Stop):
        run_batch(tasks, part, SerialExecutor(), progress=False, on_result=stop_after_two)
    assert len(read_results(part)) == 2
    # a writer killed mid-line leaves a partial record: it is dropped on resume
    with open(part, "a") as f:
        f.write('{"key": "half a rec')
    seen = []
    res = run_batch(tasks, part, ProcessPoolExecutor(max_workers=2), progress=False, on_result=lambda i, r: seen.append(i))
    assert sorted(seen) == [2, 3, 4]  # only the three missing tasks ran
    assert canonical(read_results(part)) == canonical(read_results(full))
    assert canonical(res) == canonical(ref)
    assert part.read_text().endswith("\n") and len(part.read_text().splitlines()) == len(tasks)
    # a second rerun runs nothing
    again = []
    run_batch(tasks, part, SerialExecutor(), progress=False, on_result=lambda i, r: again.append(i))
    assert again == []


def test_killed_subprocess_resumes(tasks, tmp_path):
    """Kill a process in the middle of a batch; the rerun completes the same file."""
    import signal
    import time

    out = tmp_path / "killed.jsonl"
    code = (
        "import pickle, sys; from alpha5_planner.batch import run_batch, SerialExecutor; "
        "tasks = pickle.load(open(sys.argv[1], 'rb')); "
        "run_batch(tasks, sys.argv[2], SerialExecutor(), progress=False, "
        "on_result=lambda i, r: __import__('time').sleep(30) if i == 1 else None)"
    )
    import pickle

    tp = tmp_path / "tasks.pkl"
    tp.write_bytes(pickle.dumps(tasks))
    proc = subprocess.Popen([sys.executable, "-c", code, str(tp), str(out)])
    try:
        deadline = time.monotonic() + 60
        while len(read_results(out)) < 2 and time.monotonic() < deadline and proc.poll() is None:
            time.sleep(0.1)
        assert len(read_results(out)) == 2
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    ref = run_batch(tasks, tmp_path / "ref.jsonl", SerialExecutor(), progress=False)
    run_batch(tasks, out, SerialExecutor(), progress=False)
    assert canonical(read_results(out)) == canonical(ref)


def test_sweep_script_writes_results_and_a_heat_map(tmp_path):
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location("sweep", Path(__file__).parents[1] / "scripts" / "sweep.py")
    sweep = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(sweep)
    out = tmp_path / "s.jsonl"
    argv = ["--method", "ompl-rrtconnect", "--param", "simplify", "--values", "[false, true]",
            "--obstacle-x=-0.2,0.0", "--out", str(out), "--workers", "1", "--no-progress"]
    assert sweep.main(argv) == 0
    recs = read_results(out)
    assert len(recs) == 4 and all(r["success"] for r in recs)
    assert {r["task"]["tags"]["obstacle_x"] for r in recs} == {-0.2, 0.0}
    assert out.with_suffix(".png").stat().st_size > 1000
    before = out.read_text()
    assert sweep.main(argv) == 0
    assert out.read_text() == before  # resumed: nothing ran again


def test_a_task_names_a_packaged_scene_without_loading_the_benchmark():
    # the packaged scenes and queries are a room of their own (alpha5_planner.queries); the
    # benchmark's old module re-exports the very same objects
    code = ("import sys\n"
            "from alpha5_planner.batch import load_task_scene\n"
            "s = load_task_scene('tank_corner')\n"
            "assert len(s) == 3 and 'alpha5_planner.benchmark' not in sys.modules, (len(s), sorted(sys.modules))\n"
            "import alpha5_planner.benchmark.queries as old, alpha5_planner.queries as new\n"
            "assert old.load_queries is new.load_queries and old.scenes_dir() == new.scenes_dir()\n"
            "assert len(new.load_queries(scenes=['tank_corner'])) == 70\n")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                       env={**os.environ, "PYTHONPATH": str(Path(alpha5_planner.__file__).resolve().parents[1])})
    assert r.returncode == 0, r.stderr
