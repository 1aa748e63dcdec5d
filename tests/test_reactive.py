"""Reactive mode: the field as a controller with its safety filter, in closed loop.

Simulated episodes run the emulator's arm dynamics in-process on a simulated clock; the bridge
episodes run ``alpha5 emulate`` in its own process on a real pseudo-terminal. Clearance is checked
independently of the controller: a fresh collision model, the recorded joints densified to 2 mm
of arm-point motion, the obstacles placed where they were at each instant.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from alpha5_planner import reactive as R
from alpha5_planner.bridge.emulator import EmulatorProcess
from alpha5_planner.bridge.recording import COLUMNS, load_recording
from alpha5_planner.cli import main
from alpha5_planner.collision import REACH_BOUND, CollisionModel
from alpha5_planner.exceptions import ObstacleNotFoundError, SceneError
from alpha5_planner.kinematics import Kinematics
from alpha5_planner.scene import Obstacle, Scene, thesis_scene

START = np.radians([60.0, 110.0, 100.0, 0.0])
GOAL = np.radians([130.0, 110.0, 100.0, 0.0])
EXAMPLES = __import__("pathlib").Path(__file__).resolve().parents[1] / "examples"


def crossing_scene():
    return Scene.from_toml(EXAMPLES / "crossing_fish.toml")


def charging_scene():
    return Scene.from_toml(EXAMPLES / "charging_fish.toml")


def dense_clearance(robot, scene, t, q, obstacle_log=None, resolution=0.002):
    """Independent check: smallest distance along the recorded run, obstacles where they were."""
    scene = scene.copy()
    cm = CollisionModel(robot, scene)
    worst = math.inf
    for i in range(1, len(t)):
        n = max(1, int(math.ceil(np.abs(q[i] - q[i - 1]).sum() * REACH_BOUND / resolution)))
        for f in np.arange(0 if i == 1 else 1, n + 1) / n:
            tt = t[i - 1] + f * (t[i] - t[i - 1])
            scene.set_time(tt)
            if obstacle_log is not None:
                lt, pos = obstacle_log
                for name, p in pos.items():
                    scene.move(name, [np.interp(tt, lt, p[:, j]) for j in range(3)])
            worst = min(worst, cm.min_distance(q[i - 1] + f * (q[i] - q[i - 1])))
    return worst


def predicted_clearances(robot, scene, t, q, qd, options, velocities=None):
    """Independent prediction check of one sent command: d + h (n . J_p qd - n . v_o) - margin per obstacle pair."""
    scene = scene.copy()
    scene.set_time(t)
    cm = CollisionModel(robot, scene, self_collision=False)
    D = cm.distances(q)
    kin = Kinematics(robot).update(q)
    out = []
    for k, p in enumerate(D.pairs):
        n = D.point_arm[k] - D.point_other[k]
        n /= np.linalg.norm(n)
        J = kin.point_jacobian(p.arm_joint, D.point_arm[k]) if p.arm_joint else np.zeros((3, 4))
        v_o = scene.obstacle(p.other_name).velocity_at(t)
        out.append(D.distance[k] + options.horizon * (n @ (J @ qd) - n @ v_o) - options.margin)
    return np.array(out)


# -- the safety filter alone --------------------------------------------------------------------


def test_least_distance_is_the_exact_projection(rng):
    # a half-space: the projection has a closed form
    for _ in range(20):
        a, x0 = rng.normal(size=4), rng.normal(size=4)
        b = float(a @ x0) + 1.0  # x0 violates a.x >= b
        x = R.least_distance(x0, a[None, :], np.array([b]))
        np.testing.assert_allclose(x, x0 + (b - a @ x0) / (a @ a) * a, atol=1e-9)
    # a box and random half-spaces: feasible, and no feasible point is nearer (KKT via random probes)
    G = np.vstack([rng.normal(size=(5, 4)), np.eye(4), -np.eye(4)])
    h = np.concatenate([rng.normal(size=5) * 0.1 - 1.0, -np.ones(4), -np.ones(4)])
    x0 = rng.normal(size=4) * 3
    x = R.least_distance(x0, G, h)
    assert x is not None and np.all(G @ x >= h - 1e-7)
    probes = x + rng.normal(size=(4000, 4)) * 0.05
    feasible = probes[np.all(probes @ G.T >= h, axis=1)]
    assert len(feasible) > 0
    assert np.linalg.norm(feasible - x0, axis=1).min() >= np.linalg.norm(x - x0) - 1e-9
    # infeasible: x1 >= 1 and x1 <= 0
    assert R.least_distance(np.zeros(4), np.array([[1.0, 0, 0, 0], [-1.0, 0, 0, 0]]), np.array([1.0, 0.0])) is None


def test_options_and_sources_reject_bad_input(robot):
    with pytest.raises(R.ReactiveError, match="rate_hz"):
        R.ReactiveOptions(rate_hz=0)
    with pytest.raises(R.ReactiveError, match="command"):
        R.ReactiveOptions(command="torque")
    with pytest.raises(SceneError, match="scripted track"):
        R.ScriptedSource({"fish": ([0.0, 1.0], [[0, 0, 0]])})
    with pytest.raises(ObstacleNotFoundError, match="obstacles are: fish"):
        R.ReactiveController(robot, crossing_scene(), GOAL, source=R.ScriptedSource({"shark": ([0.0], [[0, 0, 0]])}))
    with pytest.raises(SceneError, match="finite position"):
        R.PoseStream().push("fish", [0, float("nan"), 0])


def test_pose_stream_gives_latest_positions_and_velocities():
    s = R.PoseStream()
    s.push("fish", [0.0, 0.0, 0.2], stamp=1.0)
    s.push("fish", [0.0, 0.1, 0.2], stamp=1.5)
    np.testing.assert_allclose(s(0.0)["fish"], [0.0, 0.1, 0.2])
    np.testing.assert_allclose(s.velocities(0.0)["fish"], [0.0, 0.2, 0.0])


# -- closed-loop episodes in simulation -----------------------------------------------------------


def test_crossing_sphere_the_arm_yields_never_touches_and_reaches_after_it_passed(robot, tmp_path):
    scene = crossing_scene()
    rec = tmp_path / "cross.csv"
    res = R.simulate(robot, scene, START, GOAL, record=rec)
    assert res.outcome is R.Outcome.REACHED and res.exit_code == 0, res.message
    r = load_recording(rec)
    assert rec.read_text().splitlines()[0] == ",".join(COLUMNS)
    assert R.read_trailer(rec)["status"] == "reached"
    # never touches: independent dense check with the sphere where it was at each time
    assert dense_clearance(robot, scene, r.t, r.meas) > 0.005
    # it yields: the straight sweep would only turn the base; the arm moves out of the way
    assert np.max(np.abs(np.degrees(r.meas[:, 1] - START[1]))) > 5.0
    # ... and reaches the goal after the sphere has crossed the sweep (it stops at t = 2.5 s)
    assert r.t[-1] > 2.5
    assert np.linalg.norm(r.meas[-1] - GOAL) < math.radians(2.0)
    # timing recorded against the budget
    assert res.timing.budget == pytest.approx(0.01) and res.timing.compute_p50 > 0
    assert np.allclose(np.diff(res.log.t), 0.01)


def test_scripted_source_moves_obstacles_and_its_poses_are_logged(robot, tmp_path):
    # the same crossing, moved by a callback instead of the scene's velocity
    fish = crossing_scene().obstacle("fish")
    scene = Scene([Obstacle.sphere("fish", fish.position, 0.03)])
    src = R.ScriptedSource({"fish": ([0.0, 2.5], [fish.position, fish.position_at(2.5)])})
    rec = tmp_path / "cb.csv"
    res = R.simulate(robot, scene, START, GOAL, source=src, record=rec)
    assert res.reached, res.message
    obs_path, ticks_path = R.sidecar_paths(rec)
    lt, pos = R.load_obstacle_log(obs_path)
    r = load_recording(rec)
    np.testing.assert_allclose(lt, r.t, atol=1e-6)
    np.testing.assert_allclose(pos["fish"][-1], fish.position_at(2.5), atol=1e-6)
    assert dense_clearance(robot, scene, r.t, r.meas, (lt, pos)) > 0.005


def test_obstacle_faster_than_the_arm_holds_and_no_setpoint_breaks_the_prediction(robot, tmp_path):
    scene = charging_scene()
    rec = tmp_path / "held.csv"
    opts = R.ReactiveOptions()
    res = R.simulate(robot, scene, START, GOAL, opts, record=rec)
    assert res.outcome is R.Outcome.HELD and res.exit_code != 0
    assert "faster than the arm can retreat" in res.message
    assert R.read_trailer(rec)["status"] == "held"
    L = res.log
    first_hold = int(np.argmax(L.hold))
    assert L.hold[first_hold] and L.t[first_hold] > 0.1  # the arm was moving when it held
    assert np.all(L.qd[first_hold:] == 0.0) and np.all(L.hold[first_hold:])
    for i in range(first_hold):  # every motion command sent keeps the predicted clearance
        pred = predicted_clearances(robot, scene, L.t[i], L.q[i], L.qd[i], opts)
        assert pred.min() >= -1e-6, (L.t[i], pred.min())
    # the arm did stop: measured speed at the end of the recording is ~0
    r = load_recording(rec)
    assert np.all(np.abs(np.diff(r.meas[-5:], axis=0)) / 0.01 < 1e-3)


def test_static_trap_triggers_a_replan_and_the_goal_is_reached(robot):
    q0, qg = np.radians([5.0, 90.0, 125.0, 0.0]), np.radians([5.0, 195.0, 66.0, 0.0])
    scene = thesis_scene()
    res = R.simulate(robot, scene, q0, qg, R.ReactiveOptions(timeout=25.0))
    assert res.replans >= 1 and res.replan_log[0]["status"] == "success"
    assert "path" in res.log.mode
    assert res.reached, res.message
    assert dense_clearance(robot, scene, res.log.t, res.log.q) > 0.005


def test_interrupted_run_keeps_its_recording_and_leaves_the_arm_holding(robot, tmp_path):
    clock = R.SimClock()
    arm = R.SimulatedArm(START, clock)
    ctrl = R.ReactiveController(robot, crossing_scene(), GOAL)
    rec = tmp_path / "int.csv"

    def interrupt(t, cmd):
        if t >= 0.5:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        R.run(ctrl, arm, clock, record=rec, progress=interrupt)
    r = load_recording(rec)
    assert len(r) == 51 and R.read_trailer(rec)["status"] == "interrupted"
    from alpha5_planner.bridge.protocol import Mode

    clock.sleep_until(clock.now() + 1.0)
    q1 = arm.read()
    clock.sleep_until(clock.now() + 0.5)
    assert all(arm.model.devices[d].mode == Mode.STANDBY for d in (2, 3, 4, 5))
    np.testing.assert_allclose(arm.read(), q1, atol=1e-12)


def whole_episode_clearance(robot, ep, res):
    """Independent check over the whole episode: the run, then the arm standing where it stopped
    while the spheres go on until the last one stops."""
    t, q = res.log.t, res.log.q
    if ep.end > t[-1]:
        tail = np.arange(t[-1] + 0.01, ep.end + 0.01, 0.01)
        t, q = np.concatenate([t, tail]), np.vstack([q, np.repeat(q[-1:], len(tail), axis=0)])
    return dense_clearance(robot, ep.scene, t, q)


def test_whole_episode_check_goes_on_after_the_run_ended(robot):
    # the charging fish: the run ends held (no linger), and the fish goes on past the held arm afterwards
    scene = charging_scene()
    res = R.simulate(robot, scene, START, GOAL, R.ReactiveOptions(hold_linger=0.0))
    assert res.outcome is R.Outcome.HELD and res.duration < R.motion_end(scene)
    during = R.recording_clearance(robot, scene, res.log.t, res.log.q)
    whole = R.episode_clearance(robot, scene, res)
    assert whole < during  # the closest pass comes after the run ended: only the whole-episode check sees it
    ep = R.Episode(scene, START, GOAL, 0)
    assert whole == pytest.approx(whole_episode_clearance(robot, ep, res), abs=2e-3)


def test_random_dynamic_episodes_have_no_contact_over_the_whole_episode(robot):
    reached = 0
    for seed in range(10):
        ep = R.random_episode(robot, seed)
        res = R.simulate(robot, ep.scene, ep.q_start, ep.q_goal, R.ReactiveOptions(timeout=20.0))
        reached += res.reached
        assert whole_episode_clearance(robot, ep, res) > 0.0, (seed, res.message)
    assert reached >= 9  # seeded and deterministic: all 10 reach (see docs/reactive.md)


@pytest.mark.slow
def test_batch_of_100_random_dynamic_episodes_has_no_contact(robot):
    # the target: no contact in any of 100 seeded episodes, over the whole episode
    contacts, reached = [], 0
    for seed in range(100):
        ep = R.random_episode(robot, seed)
        res = R.simulate(robot, ep.scene, ep.q_start, ep.q_goal, R.ReactiveOptions(timeout=20.0))
        reached += res.reached
        if R.episode_clearance(robot, ep.scene, res) <= 0.0:
            contacts.append((seed, res.message))
    assert contacts == []
    assert reached >= 95  # seeded and deterministic: 99 reach, 1 stops by timeout (docs/reactive.md)


# -- the command line, simulated and through the emulator on a pty --------------------------------


def react_args(scene_file, rec, *where):
    return ["react", "--start", "60", "110", "100", "0", "--goal", "130", "110", "100", "0", "--deg",
            "--scene", str(scene_file), "--record", str(rec), *where]


def test_cli_simulate_exit_codes(tmp_path, capsys):
    assert main(react_args(EXAMPLES / "crossing_fish.toml", tmp_path / "a.csv", "--simulate")) == 0
    assert main(react_args(EXAMPLES / "charging_fish.toml", tmp_path / "b.csv", "--simulate")) == 3
    out = capsys.readouterr().out
    assert "reached" in out and "held" in out and "compute p50" in out
    assert main(react_args(tmp_path / "missing.toml", tmp_path / "c.csv", "--simulate")) == 2


@pytest.mark.parametrize("scene_file, outcome", [("crossing_fish.toml", "reached"), ("charging_fish.toml", "held")])
def test_emulator_over_a_pty_behaves_as_in_simulation(robot, tmp_path, scene_file, outcome):
    rec = tmp_path / "emu.csv"
    with EmulatorProcess(["--pty", "--initial-q", "60", "110", "100", "0", "--deg"]) as emu:
        rc = main(react_args(EXAMPLES / scene_file, rec, "--port", emu.path))
    trailer = R.read_trailer(rec)
    assert trailer["status"] == outcome, trailer
    assert rc == (0 if outcome == "reached" else 3)
    sim = R.simulate(robot, Scene.from_toml(EXAMPLES / scene_file), START, GOAL)
    assert str(sim.outcome) == outcome
    r = load_recording(rec)
    scene = Scene.from_toml(EXAMPLES / scene_file)
    if outcome == "reached":
        assert dense_clearance(robot, scene, r.t, r.meas) > 0.003
        assert np.linalg.norm(r.meas[-1] - GOAL) < math.radians(2.0)
        assert abs(r.t[-1] - sim.duration) < 1.0  # same behaviour, same time to the goal within 1 s
    else:
        t_hold_sim = sim.log.t[int(np.argmax(sim.log.hold))]
        assert "held at t = " in trailer["message"]
        t_hold = float(trailer["message"].split("held at t = ")[1].split(" s")[0])
        assert abs(t_hold - t_hold_sim) < 0.15


@pytest.mark.slow
def test_static_trap_through_the_emulator_replans_and_reaches(tmp_path):
    rec = tmp_path / "trap.csv"
    with EmulatorProcess(["--pty", "--initial-q", "5", "90", "125", "0", "--deg"]) as emu:
        rc = main(["react", "--start", "5", "90", "125", "0", "--goal", "5", "195", "66", "0", "--deg",
                   "--scene", str(EXAMPLES / "static_trap.toml"), "--record", str(rec), "--port", emu.path])
    trailer = R.read_trailer(rec)
    assert rc == 0 and trailer["status"] == "reached" and int(trailer["replans"]) >= 1, trailer
