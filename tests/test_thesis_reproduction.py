"""The thesis reproduced as it ran: limits none vs clip, the as-published Wolfe loop, the base
error's account, the thesis's way of driving the arm on the emulator, and the committed table."""

from __future__ import annotations

import importlib.util
import json
import math
from pathlib import Path

import numpy as np
import pytest

from alpha5_planner.bridge.emulator import Emulator, MotorController
from alpha5_planner.bridge.protocol import PacketID
from alpha5_planner.bridge.transport import Transport
from alpha5_planner.collision import CollisionModel
from alpha5_planner.exceptions import BridgeError
from alpha5_planner.fields.potential import thesis_arm_geometry, thesis_field
from alpha5_planner.planners.thesis import ThesisOptions
from alpha5_planner.planning import Status, plan
from alpha5_planner.scene import thesis_scene
from alpha5_planner.search.linesearch import wolfe_line_search
from alpha5_planner.search.published import correct_conditions, printed_conditions, published_line_search
from alpha5_planner.thesis.drive import joint_reference_test, stop_and_go, threshold_drive

ROOT = Path(__file__).resolve().parents[1]
D = np.radians
FREE_44 = (D([5, 90, 125, 0]), D([5, 195, 66, 0]))
PATH_A = (D([60, 100, 60, 0]), D([220, 110, 115, 0]))


def _script(name):
    import sys

    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(name, ROOT / "scripts" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod  # dataclasses in the script look their module up
    spec.loader.exec_module(mod)
    return mod


# -- limits: the thesis's own setting (none) against clipping ---------------------------------------


def test_limits_none_leaves_the_travel_and_fires_the_thesis_detector(robot):
    exp = _script("thesis_experiments")
    none = plan(robot, None, *PATH_A, method="thesis", options={"limits": "none"})
    clip = plan(robot, None, *PATH_A, method="thesis", options={"limits": "clip"})
    # unclipped, the shoulder goes past its 200 deg stop and U oscillates: U rose 3 times before step 400
    assert np.degrees(none.path[:, 1].max()) > 210
    assert exp.first_rises(none.potential) < 400
    assert not none.extras["path_check_ok"]  # the independent check sees the path leave the limits
    # clipped, the descent presses on the shoulder stop and U never rises
    assert np.all(clip.path >= robot.q_min - 1e-12) and np.all(clip.path <= robot.q_max + 1e-12)
    assert clip.path[-1][1] == pytest.approx(robot.q_max[1])
    assert exp.first_rises(clip.potential) is None
    # both with the base at the goal's + 180 deg
    for r in (none, clip):
        assert abs(np.degrees(r.path[-1][0] - PATH_A[1][0])) == pytest.approx(180.0, abs=0.5)


def test_limits_option_is_checked():
    with pytest.raises(ValueError, match="limits must be 'clip' or 'none'"):
        ThesisOptions(limits="project")


def test_walk_without_limits_is_not_clipped(robot):
    # the thesis's walk with limits none: every walk step is exactly +-q_v on all four joints
    q_v = D(1.0)
    r = plan(robot, None, *PATH_A, method="thesis-walk", options={"limits": "none", "walk_step": q_v}, seed=0)
    steps = np.abs(np.diff(r.path, axis=0))
    walk = np.isclose(np.linalg.norm(steps, axis=1), 2 * q_v)
    assert walk.sum() >= 4 * len(r.extras["walks"]) > 0
    np.testing.assert_allclose(steps[walk], q_v, rtol=1e-9)


# -- the as-published Wolfe loop -------------------------------------------------------------------


def _quadratic(x):
    x = np.asarray(x, dtype=float)
    return 0.5 * float(x @ x), x.copy()


def test_printed_inequalities_differ_from_wolfe_on_a_quadratic():
    # f = |x|^2 / 2 from x0 = (1, -1): tau0 = (-1, 1), p = tau0/|tau0|; a step of 1 along p
    x0 = np.array([1.0, -1.0])
    U0, g0 = _quadratic(x0)
    p = -g0 / np.linalg.norm(g0)
    U1, g1 = _quadratic(x0 + p)
    a_ok, c_ok = correct_conditions(U0, -g0, U1, -g1, 1.0, 1e-3, 0.9)
    assert a_ok and c_ok  # the correct Wolfe conditions accept alpha = 1
    arm, cur = printed_conditions(U0, -g0, U1, -g1, 1.0, 1e-3, 0.9)
    assert arm.all() and cur.tolist() == [True, False]  # the printed curvature is mixed
    # so the printed loop neither halves nor grows: it spins to its cap with alpha unchanged
    ls = published_line_search(_quadratic, x0, U0, g0, alpha=1.0, max_cycles=100)
    assert (ls.cycles, ls.suitable, ls.idle, ls.alpha) == (100, False, 100, 1.0)
    # and a correct strong-Wolfe search accepts the first trial
    phi = lambda a: (_quadratic(x0 + a * p)[0], float(_quadratic(x0 + a * p)[1] @ p))  # noqa: E731
    wolfe = wolfe_line_search(phi, U0, float(g0 @ p), alpha0=1.0, c1=1e-3)
    assert wolfe.converged and wolfe.alpha == 1.0 and wolfe.evaluations == 1


def test_printed_armijo_accepts_a_rise():
    # all torque components positive: the printed right-hand side U0 + c1 a tau_j is above U0,
    # so a step on which U rose passes (3.14), where the real Armijo condition demands a decrease
    tau0 = np.array([2.0, 1.0, 0.5, 0.0])
    U0, U1 = 1.0, 1.0 + 0.5e-3 * 0.5
    arm, _ = printed_conditions(U0, tau0[:3], U1, tau0[:3], 1.0, 10e-4, 0.9)
    assert arm.all()
    assert not correct_conditions(U0, tau0[:3], U1, tau0[:3], 1.0, 10e-4, 0.9)[0]


def test_as_published_planner_spins_to_the_cap_and_keeps_alpha0(robot):
    r = plan(robot, None, *FREE_44, method="thesis-wolfe-as-published",
             options={"limits": "none", "alpha0": 1.0, "max_iterations": 100})
    cycles, alphas = r.extras["cycles"], r.extras["alphas"]
    assert np.all(cycles == 100)  # "stuck in a loop updating alpha indefinitely": the 100-cycle cap every time
    assert alphas[0] == alphas[1] == 1.0  # the first steps are alpha0 = 1 rad: the large jumps
    k = np.log2(1.0 / alphas)  # alpha only ever halves (x1.5 never fires: the wrist's torque is 0)
    np.testing.assert_allclose(k, np.round(k), atol=1e-12)
    # the correct search from the same alpha0 changes the step on its first iteration
    w = plan(robot, None, *FREE_44, method="thesis-wolfe", options={"limits": "none"})
    assert w.extras["alphas"][0] != 1.0


def test_as_published_without_write_back_is_the_thesis_figure_5_37(robot):
    for a0 in (1.0, 0.1):
        r = plan(robot, None, *FREE_44, method="thesis-wolfe-as-published",
                 options={"limits": "none", "alpha0": a0, "max_iterations": 100, "published_write_back": False})
        assert np.all(r.extras["alphas"] == a0) and np.all(r.extras["cycles"] == 100)
        assert r.status is not Status.SUCCESS and r.iterations == 100  # never within 2 deg: it jumps about the goal
        assert np.linalg.norm(r.path - FREE_44[1], axis=1).min() > D(2.0)


# -- the base segment and the 180-degree account ------------------------------------------------------


def test_thesis_links_include_the_base_segment(robot):
    names = [g.name for g in thesis_arm_geometry(robot).geometryObjects]
    assert names[0] == "segment_base_link_dh1" and len(names) == 4
    # a point next to the base segment is nearest that segment, and repels the base joint
    scene = thesis_scene((0.015, -0.025, 0.03))
    cm = CollisionModel(robot, scene, self_collision=False, arm_geometry=thesis_arm_geometry(robot))
    q = D([90, 100, 60, 0])
    assert cm.distances(q).closest().arm_name == "segment_base_link_dh1"
    g = thesis_field(robot, scene, q).gradient(q)
    assert abs(g[0]) > 1.0 and np.all(np.abs(g[1:]) < 1e-6)  # only the base joint moves that segment


def test_base_error_account(robot):
    be = _script("thesis_base_error")
    _, row = be.analyse(robot, "A", "clip")
    assert row["on_limit"] == ["shoulder (max)"]
    assert row["base_error_deg"] == pytest.approx(180.0, abs=0.1)
    assert row["grad_norm_stationary_test"] < 1e-4  # a constrained stationary point on the stop
    assert row["frame_error_mm"]["dh1"] == pytest.approx(40.0, abs=0.5)  # 2 x the 20 mm offset
    (tw,) = be.twin(robot, "A")
    assert tw["q_deg"][:3] == pytest.approx([40.0, 197.0, 150.0], abs=0.5)
    assert tw["frame_error_mm"]["dh2"] > 80 and tw["frame_error_mm"]["dh3"] > 120  # not "almost where the goal does"
    assert tw["grad_norm"] > 100 * row["grad_norm_stationary_test"]  # and not where the descent ends


# -- the thesis's way of driving the arm, on the emulator -------------------------------------------


def test_threshold_drive_on_the_emulator(robot):
    q0 = D([5, 90, 125, 0])
    path = q0 + np.outer(np.linspace(0, 1, 21), D([0, 10, -5, 0]))
    th = D(1.0)
    with Emulator(initial_q=q0) as emu:
        with Transport(emu.start_pty()) as tr:
            r = threshold_drive(tr, path, th, hold=0.3)
            arm = emu.joint_positions()
            sent = [p for _, p in emu.received if p.packet_id == PacketID.POSITION]
    assert r.reached_end and np.linalg.norm(r.error_at_end) < th
    assert np.all(np.diff(r.index) >= 0) and r.index[-1] == len(path) - 1
    # each reference was switched only once the measured joints were within the threshold of it
    for i in range(1, len(r.index)):
        if r.index[i] > r.index[i - 1]:
            assert np.linalg.norm(r.q_meas[i - 1] - path[r.index[i] - 1]) < th
    np.testing.assert_allclose(arm, path[-1], atol=D(0.1))  # the emulated arm then holds the last point
    assert len(sent) >= 4 * len(np.unique(r.index))


def test_threshold_drive_refuses_a_path_outside_the_travel(robot):
    q0 = D([5, 90, 125, 0])
    with Emulator(initial_q=q0) as emu:
        with Transport(emu.start_pty()) as tr:
            with pytest.raises(BridgeError, match="leaves the joint travel"):
                threshold_drive(tr, np.array([q0, D([5, 230, 125, 0])]), D(1.0))
            assert not [p for _, p in emu.received if p.packet_id == PacketID.POSITION]


def test_joint_reference_test_of_section_3_1():
    with Emulator(initial_q=np.full(4, math.pi / 2)) as emu:
        with Transport(emu.start_pty()) as tr:
            r = joint_reference_test(tr)
            arm = emu.joint_positions()
    assert r.reached_end
    np.testing.assert_allclose(arm, np.full(4, math.pi), atol=D(0.5))
    # one joint at a time: each of the five references was in force in turn, in order
    assert list(np.unique(r.index)) == [0, 1, 2, 3, 4]


def test_threshold_drive_stops_and_goes_on_the_motor_model_where_streaming_does_not(robot):
    """Chapter 5.5's jagged motion: on the motor-like position loop (deadband, stiction) the
    thesis's driver at 10 Hz makes the arm reach each reference and stand still until the next
    tick; the project's streaming of the same path at 50 Hz does not stop. Counted from the
    emulator's own joints sampled at 200 Hz; the ideal loop does not stop under the same driver."""
    from alpha5_planner.bridge.streamer import StreamConfig, stream
    from alpha5_planner.execution import checker
    from alpha5_planner.planning import timed_trajectory
    from alpha5_planner.scene import Scene
    from alpha5_planner.thesis.drive import JointProbe

    q0, move = D([5, 90, 125, 0]), D([0, 20, -10, 0])
    path = q0 + np.outer(np.linspace(0, 1, 41), move)  # the thesis's spacing: 0.01 rad a step
    counts = {}
    for controller in ("motor", "ideal"):
        with Emulator(initial_q=q0, controller=controller) as emu:
            with Transport(emu.start_pty()) as tr, JointProbe(emu) as probe:
                r = threshold_drive(tr, path, D(2.0), rate_hz=10.0, hold=0.3, timeout=20.0)
        assert r.reached_end
        counts[controller] = stop_and_go(probe.t, probe.q, stopped=D(0.5))
    traj, _ = timed_trajectory(robot, Scene(), path)
    with Emulator(initial_q=q0, controller="motor") as emu:
        with Transport(emu.start_pty()) as tr, JointProbe(emu) as probe:
            res = stream(tr, traj, config=StreamConfig(settle_timeout=0.5), check=checker(robot, Scene()))
        arm = emu.joint_positions()
    streamed = stop_and_go(probe.t, probe.q, stopped=D(0.5))
    # about 9 stops on an idle machine (one a tick of the 2 s run); a loaded one blurs a few
    assert counts["motor"] >= 4, counts
    assert counts["ideal"] == 0 and streamed == 0, (counts, streamed)
    # the streamed arm ends at the goal within the motor's restart error (its deadband's hysteresis)
    assert np.all(np.abs(arm - path[-1]) <= MotorController().restart + 1e-6) and res.duration > 0


def test_stop_and_go_counts_speed_dips():
    t = np.linspace(0, 6, 601)
    v = 1.0 + 0.0 * t
    for c in (1.5, 3.0, 4.5):  # three stops of 0.2 s
        v[np.abs(t - c) < 0.1] = 0.0
    q = np.zeros((len(t), 4))
    q[:, 1] = np.concatenate([[0], np.cumsum(v[1:] * np.diff(t))])
    assert stop_and_go(t, q) == 3
    assert stop_and_go(t, np.outer(t, [0, 1, 0, 0])) == 0
    # a ripple down to 20 % of the speed is a stop by the relative test, not with an absolute floor
    v2 = 1.0 + 0.0 * t
    v2[(t % 1.0) < 0.2] = 0.2
    q2 = np.zeros((len(t), 4))
    q2[:, 1] = np.concatenate([[0], np.cumsum(v2[1:] * np.diff(t))])
    assert stop_and_go(t, q2) >= 4
    assert stop_and_go(t, q2, stopped=0.05) == 0 and stop_and_go(t, q, stopped=0.05) == 3


# -- the committed table is what the code gives ----------------------------------------------------

COMPARE = ("status", "success", "iterations", "final_error_deg", "base_error_deg", "clearance_real_mm", "walks",
           "first_stuck", "first_rise3", "at_limit", "outside_limits_deg", "final_deg", "path_length_rad",
           "walk_ee_max_mm", "ls_cycles_mean", "distinct_steps")


def _regenerate(robot, pick):
    exp = _script("thesis_experiments")
    committed = json.loads((ROOT / "docs" / "thesis-reproduction" / "results.json").read_text())
    key = lambda r: (r["test"], r["case"], r["method"], r["limits"], r["seed"])  # noqa: E731
    table = {key(r): r for r in committed}
    cases = [c for c in exp.cases(5, quick=False) if pick(c)]
    assert cases
    for c in cases:
        row, _, _ = exp.run_case(robot, c)
        want = table[key(row)]
        for f in COMPARE:
            if isinstance(want[f], float):
                assert row[f] == pytest.approx(want[f], rel=1e-6, abs=1e-6), (key(row), f)
            else:
                assert row[f] == want[f], (key(row), f)
    return len(cases)


def test_committed_table_fast_subset(robot):
    fast = {("4.3", "constant step 0.01"), ("4.1", "path A, gains 1111"), ("4.3", "Wolfe as published, alpha0 = 1.0, 100 iterations"),
            ("4.4", "obstacle (-0.23, -0.02, 0.293)")}
    n = _regenerate(robot, lambda c: (c.test, c.name) in fast and c.method in ("thesis", "thesis-wolfe-as-published"))
    assert n == 8


@pytest.mark.slow
def test_committed_table_whole(robot):
    committed = json.loads((ROOT / "docs" / "thesis-reproduction" / "results.json").read_text())
    assert _regenerate(robot, lambda c: True) == len(committed)
