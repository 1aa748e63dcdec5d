"""The compiled kernels are loaded before a real-time loop, never inside it (alpha5_planner.warmup).

Each check runs in a fresh interpreter: in the test process other tests have long since loaded
every kernel. numba records each kernel's compiled (or cache-loaded) signatures on its dispatcher;
a kernel that gains one while the loop runs was compiled or loaded by a tick, which then sent
nothing to the arm for 0.3-0.5 s (seconds after an install).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def _fresh(code: str, **env) -> dict:
    """Run ``code`` in a new interpreter; it prints one JSON line last."""
    e = {k: v for k, v in os.environ.items() if k != "NUMBA_DISABLE_JIT"}
    e.update(env)
    r = subprocess.run([sys.executable, "-c", textwrap.dedent(code)], capture_output=True, text=True, cwd=ROOT, env=e,
                       timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    return json.loads(r.stdout.strip().splitlines()[-1])


def test_warm_up_loads_every_kernel_once():
    out = _fresh("""
        import json
        from alpha5_planner import warmup
        ks = warmup.kernels()
        before = {k: len(f.signatures) for k, f in ks.items()}
        first = warmup.warm_up()
        after = {k: len(f.signatures) for k, f in ks.items()}
        print(json.dumps({"before": before, "after": after, "first": first, "second": warmup.warm_up()}))
    """)
    assert set(out["before"]) == {"_kernels.candidates", "_kernels.settle", "_kernels.repulse", "_kernels.joint_gradient",
                                  "_kernels.shifted_bounds", "_kernels.segment_certified", "motion_bounds._axis_profile",
                                  "motion_bounds._pair_rates", "collision._scan"}
    assert not any(out["before"].values())  # a fresh process: nothing loaded yet
    assert all(n >= 1 for n in out["after"].values()), out["after"]
    assert out["first"] > 0.0 and out["second"] == 0.0


def test_without_numba_there_is_nothing_to_warm_up():
    out = _fresh("""
        import json
        from alpha5_planner import warmup
        print(json.dumps({"kernels": list(warmup.kernels()), "t": warmup.warm_up()}))
    """, NUMBA_DISABLE_JIT="1")
    assert out["kernels"] == [] and out["t"] >= 0.0


@pytest.mark.parametrize("case", ["crossing_fish", "static_trap"])
def test_a_reactive_run_on_a_link_loads_every_kernel_before_it_reads_the_arm_and_none_while_it_runs(case):
    """``run_bridge`` to the emulator on a pty: the fish crossing the arm's way (repulsion from the
    first approach on) and the thesis's trap (stuck, a replan in its worker thread: the descent,
    the advancement and plan()'s final check). Every kernel is loaded when the bridge first reads
    the arm, and no kernel gains a signature during the run."""
    out = _fresh(f"""
        import json
        import numpy as np
        import alpha5_planner.reactive.loop as loop
        from alpha5_planner import reactive as R, warmup
        from alpha5_planner.bridge.emulator import Emulator
        from alpha5_planner.bridge.transport import Transport
        from alpha5_planner.robot import load_robot
        from alpha5_planner.scene import Scene

        ks = warmup.kernels()
        seen = {{}}

        class Watched(loop.BridgeArm):
            def __init__(self, *a, **kw):
                seen["connect"] = {{k: len(f.signatures) for k, f in ks.items()}}
                super().__init__(*a, **kw)

        loop.BridgeArm = Watched
        robot = load_robot()
        if "{case}" == "static_trap":
            start, goal = np.radians([5.0, 90.0, 125.0, 0.0]), np.radians([5.0, 195.0, 66.0, 0.0])
        else:
            start, goal = np.radians([60.0, 110.0, 100.0, 0.0]), np.radians([130.0, 110.0, 100.0, 0.0])
        scene = Scene.from_toml("examples/{case}.toml")
        with Emulator(initial_q=start) as emu:
            with Transport(emu.start_pty()) as tr:
                res = R.run_bridge(robot, scene, tr, goal, R.ReactiveOptions(), q_start=start, feedback_timeout=1.0)  # the most allowed
        end = {{k: len(f.signatures) for k, f in ks.items()}}
        print(json.dumps({{"connect": seen["connect"], "end": end, "outcome": str(res.outcome), "replans": res.replans}}))
    """)
    assert out["outcome"] == "reached", out
    if case == "static_trap":
        assert out["replans"] >= 1
    assert all(n >= 1 for n in out["connect"].values()), out["connect"]
    assert out["end"] == out["connect"]


@pytest.mark.slow
def test_a_fresh_process_with_an_empty_compile_cache_plans_within_a_time_limit_the_compile_alone_exceeds(tmp_path):
    """issue 24: on an empty cache the first compile (10-30 s) counted against ``auto``'s 10 s limit
    and ``make demo`` failed, blaming the geometry. ``plan`` now loads the kernels before any clock
    starts: the thesis's test 4.4 (which needs the escape) succeeds with a 1.5 s limit in a process
    whose numba cache is empty, and the result says the call compiled first."""
    out = _fresh("""
        import json
        import numpy as np
        import alpha5_planner as a5
        from alpha5_planner.scene import thesis_scene
        from alpha5_planner import warmup
        robot = a5.load_robot()
        r = a5.plan(robot, thesis_scene((0.0, -0.02, 0.293)), np.radians([5, 90, 125, 0]), np.radians([5, 195, 66, 0]),
                    method="auto", options={"time_limit": 1.5}, seed=0)
        print(json.dumps({"status": r.status.value, "escapes": len(r.extras["escapes"]),
                          "warm": warmup.is_warm(), "compiled_first": "warm_up_s" in r.extras}))
    """, NUMBA_CACHE_DIR=str(tmp_path / "numba-cache"))
    assert out["status"] == "success", out
    assert out["escapes"] >= 1  # the descent was stuck: the escape's budget was the one at stake
    assert out["warm"] and out["compiled_first"]
    assert any((tmp_path / "numba-cache").rglob("*.nbi"))  # the cache really started empty and was filled here


def test_plan_loads_the_kernels_before_its_clock_and_says_so_once():
    """In a process whose kernels are loaded already, plan() does not warm up again (no
    ``warm_up_s`` in the result)."""
    import numpy as np

    import alpha5_planner as a5
    from alpha5_planner import warmup
    from alpha5_planner.scene import Scene

    warmup.warm_up()
    r = a5.plan(a5.load_robot(), Scene(), np.radians([5, 90, 125, 0]), np.radians([35, 110, 100, 40]), seed=0)
    assert r.success and "warm_up_s" not in r.extras and warmup.is_warm()


def test_once_warmed_up_plan_does_not_call_up_to_the_warm_up(monkeypatch):
    """The walk of one pick (docs/architecture.md): the command warms up first, which marks the
    kernels loaded in planning.core; plan() then makes no call up to the warm-up room at all (the
    name it would call is made one that cannot be imported: the plan still runs)."""
    import numpy as np

    import alpha5_planner as a5
    from alpha5_planner import warmup
    from alpha5_planner.planning import core
    from alpha5_planner.scene import Scene

    warmup.warm_up()
    assert core._kernels_loaded
    monkeypatch.setattr(core, "WARM_UP", "alpha5_planner.no_such_room:warm_up")
    r = a5.plan(a5.load_robot(), Scene(), np.radians([5, 90, 125, 0]), np.radians([35, 110, 100, 40]), seed=0)
    assert r.success
    monkeypatch.setattr(core, "_kernels_loaded", False)  # where nothing loaded them, plan() does call it
    with pytest.raises(ModuleNotFoundError, match="no_such_room"):
        a5.plan(a5.load_robot(), Scene(), np.radians([5, 90, 125, 0]), np.radians([35, 110, 100, 40]), seed=0)
