"""The pick as an operator runs it (issue 24): the fish's role in each phase read from one Phase
type, margins with safe defaults, the fish sizes the jaws take, the grasp's tolerance, the other
fish as obstacles, several fish in one run, the base offset applied from the CLI, the base's
long swing said. Real model, real Coal, the real planners."""

from __future__ import annotations

import json
import math
import re

import numpy as np
import pytest

from alpha5_planner import params as P
from alpha5_planner.cli import main
from alpha5_planner.collision import CollisionModel
from alpha5_planner.pick import (
    Fish,
    FishRole,
    PickOptions,
    PickStatus,
    base_swing,
    base_swing_text,
    check_task,
    grasp_tolerance,
    pick,
    robot_with_jaws,
    task_scene,
)
from alpha5_planner.reach import shifted_scene
from alpha5_planner.task import scene_fish
from alpha5_planner.scene import Obstacle, Scene

FLOOR = -0.05
SMOLT = Fish(position=(0.12, 0.06, -0.038), yaw=1.2, name="smolt")
DROP = (0.05, 0.2, 0.15)


@pytest.fixture(scope="module")
def floor_scene():
    return Scene([Obstacle.floor(FLOOR)], name="floor")


@pytest.fixture(scope="module")
def task(robot, floor_scene):
    r = pick(robot, floor_scene, SMOLT, DROP)
    assert r.success, r.reason
    return r


def test_every_phase_carries_the_fishs_role_and_the_file_records_it(task):
    roles = {p.name: (p.fish, p.fish_end) for p in task.phases}
    assert roles["approach"] == (FishRole.OBSTACLE, None)
    assert roles["close"] == (FishRole.OBSTACLE, FishRole.HELD)
    assert roles["retreat"] == (FishRole.PAYLOAD, None) and roles["carry"] == (FishRole.PAYLOAD, None)
    assert roles["release"] == (FishRole.HELD, FishRole.IGNORED) and roles["return"] == (FishRole.IGNORED, None)
    doc = task.to_json()
    assert [p["fish"] for p in doc["phases"]] == [p.fish.value for p in task.phases]
    assert sum(p["seconds"] for p in doc["phases"]) == pytest.approx(task.execution_time_s)


def test_the_check_reads_the_role_not_the_phase_name(task, floor_scene):
    """Renamed phases are checked the same; a role changed to one that puts the fish in the way fails."""
    import dataclasses

    renamed = dataclasses.replace(task, phases=tuple(dataclasses.replace(p, name=f"step {k}") for k, p in enumerate(task.phases)))
    renamed = dataclasses.replace(renamed, trajectory=dataclasses.replace(task.trajectory, phase_names=tuple(
        p.name for p in renamed.phases)))
    assert check_task(renamed, floor_scene).ok
    # the retreat with the fish an obstacle instead of carried: the closed fingers are in it
    k = [p.name for p in task.phases].index("retreat")
    wrong = list(task.phases)
    wrong[k] = dataclasses.replace(wrong[k], fish=FishRole.OBSTACLE)
    assert not check_task(dataclasses.replace(task, phases=tuple(wrong)), floor_scene).ok


def test_the_grasp_keeps_its_margins_on_the_real_geometry(task, floor_scene):
    tol = grasp_tolerance(task, floor_scene)
    # 22 mm jaws round a 20 mm fish: the grasp margin is what the jaws allow (0.8 mm), the floor's 5 mm
    assert tol["across"] >= PickOptions().grasp_margin_for(SMOLT) - 1e-6
    assert tol["floor"] >= 0.005 - 1e-6
    assert tol["along"] == pytest.approx(SMOLT.length / 2 - SMOLT.radius - P.JAW_FINGER_SIZE[1] / 2, abs=1e-3)
    cm = CollisionModel(robot_with_jaws(P.JAW_MAX), Scene([Obstacle.floor(FLOOR), SMOLT.obstacle()]))
    approach = next(p for p in task.phases if p.name == "approach").path[:, :4]
    assert min(cm.min_distance(q) for q in approach) >= PickOptions().grasp_margin_for(SMOLT) - 1e-6


def test_a_floor_margin_the_fish_cannot_have_is_a_failure_not_a_grasp_closer_to_the_floor(robot, floor_scene):
    r = pick(robot, floor_scene, SMOLT, DROP, options=PickOptions(floor_margin=0.02), find_base_offset=False)
    assert r.status is PickStatus.NO_GRASP


def test_a_fish_the_jaws_cannot_take_is_refused_naming_the_largest_radius(robot, floor_scene, capsys):
    fat = Fish(position=(0.12, 0.06, -0.038), radius=0.011, name="fat")
    r = pick(robot, floor_scene, fat, DROP)
    assert r.status is PickStatus.TOO_THICK and "largest radius they grip is 10.5 mm" in r.reason
    code = main(["pick", "--fish", "0.12", "0.06", "-0.038", "--fish-radius", "0.011", "--drop", "0.05", "0.2", "0.15"])
    err = capsys.readouterr().err
    assert code == 2 and "the largest radius is 0.0105 m" in err


def test_another_fish_beside_the_picked_one_is_an_obstacle(robot, floor_scene):
    # 30 mm beside the picked one across its axis (the second smolt): the grasp would put a
    # finger into it; the neighbour is an obstacle, so pick says there is no collision-free grasp
    beside = SMOLT.position + 0.03 * np.array([-math.sin(SMOLT.yaw), math.cos(SMOLT.yaw), 0.0])
    scene = Scene([Obstacle.floor(FLOOR)], fish=(SMOLT, Fish(position=beside, yaw=SMOLT.yaw, name="neighbour")), drop=DROP)
    assert "neighbour" in task_scene(scene, SMOLT) and "smolt" not in task_scene(scene, SMOLT)
    r = pick(robot, scene, SMOLT, DROP, find_base_offset=False)
    assert r.status is PickStatus.NO_GRASP and "collision" in r.reason


@pytest.mark.slow
def test_several_fish_in_one_run_quickest_first_each_file_replays_in_its_tank(tmp_path, capsys):
    far = SMOLT.position + 0.06 * np.array([-math.sin(SMOLT.yaw), math.cos(SMOLT.yaw), 0.0])
    scene = Scene([Obstacle.floor(FLOOR)], fish=(Fish(position=far, yaw=1.2, name="neighbour"), SMOLT), drop=DROP)
    scene.to_toml(tmp_path / "two.toml")
    code = main(["pick", "--scene", str(tmp_path / "two.toml"), "--all-fish", "--no-base-offset", "--start-jaws", "0.022",
                 "--out", str(tmp_path / "p.json")])
    out = capsys.readouterr().out
    assert code == 0, out
    times = dict(re.findall(r"(\w+) ([\d.]+) s", out.split("is the quickest next")[1].split("\n")[0]))
    first = min(times, key=lambda k: float(times[k]))
    assert out.index(f"pick {first!r}") < out.index(f"pick {({'smolt', 'neighbour'} - {first}).pop()!r}")
    assert "2 of 2 fish picked and dropped" in out
    second = ({"smolt", "neighbour"} - {first}).pop()
    d1 = json.loads((tmp_path / f"p-{first}.json").read_text())
    d2 = json.loads((tmp_path / f"p-{second}.json").read_text())
    assert d1["fish_in_tank"] == [second] and d2["fish_in_tank"] == []  # the first is in the basket by then


def test_the_base_offset_advice_is_applied_from_the_cli_and_moves_fish_and_drop(robot):
    scene = Scene([Obstacle.floor(-0.12)], fish=(Fish(position=(0.22, -0.12, -0.10), yaw=0.4, name="f"),), drop=(0.0, 0.25, 0.2))
    moved = shifted_scene(scene, (0.06, -0.02, -0.08))
    assert np.allclose(scene_fish(moved)[0].position, [0.16, -0.10, -0.02]) and np.allclose(moved.drop, [-0.06, 0.27, 0.28])
    assert np.allclose(scene_fish(moved)[0].grasp_point, [0.16, -0.10, -0.02])
    # a [[fish]] table as read moves too (the scene keeps it as read; the task room reads it)
    raw = Scene(fish=({"name": "r", "position": [0.1, 0.0, 0.0]},), drop=(0.0, 0.0, 0.0))
    assert np.allclose(scene_fish(shifted_scene(raw, (0.1, 0.0, 0.0)))[0].position, [0.0, 0.0, 0.0])


def test_fish_yaw_is_radians_unless_deg(tmp_path, capsys):
    # a fish out of reach: refused at once (exit 3), the file written with the fish as understood
    args = ["pick", "--fish", "0.9", "0.0", "0.0", "--drop", "0.05", "0.2", "0.15", "--no-base-offset", "--out"]
    assert main(args + [str(tmp_path / "r.json"), "--fish-yaw", "1.2"]) == 3
    assert main(args + [str(tmp_path / "d.json"), "--fish-yaw", "68.75", "--deg"]) == 3
    capsys.readouterr()
    yr = json.loads((tmp_path / "r.json").read_text())["fish"]["yaw"]
    yd = json.loads((tmp_path / "d.json").read_text())["fish"]["yaw"]
    assert yr == pytest.approx(1.2) and yd == pytest.approx(math.radians(68.75))


def test_the_long_way_round_the_base_stop_is_said_with_what_would_save_it(robot, floor_scene):
    # from a rest pose with the base at 330 deg, the drop at a bearing the other side of the stop
    r = pick(robot, floor_scene, Fish(position=(0.12, -0.04, -0.038), yaw=1.2), (0.1, 0.15, 0.15),
             q_start=np.radians([330, 90, 125, 0]))
    assert r.success, r.reason
    b = base_swing(r)
    assert b["long_way"] and b["heading_travel_deg"] < b["total_deg"] - 100
    text = base_swing_text(r)
    assert "the long way round its stop" in text and "ROV turned" in text
    assert base_swing_text(pick(robot, floor_scene, SMOLT, DROP)) == ""  # a short swing: nothing said


def test_a_drop_point_inside_an_obstacle_is_named(robot):
    basket = Obstacle.box("basket_wall", (0.05, 0.2, 0.1), (0.1, 0.02, 0.2))
    scene = Scene([Obstacle.floor(FLOOR), basket])
    r = pick(robot, scene, SMOLT, (0.05, 0.2, 0.15))
    assert r.status is PickStatus.NO_DROP and "is inside basket_wall" in r.reason


def test_reachable_cells_of_the_reach_map_keep_the_margin(robot):
    from alpha5_planner.reach import REACHABLE, reach_map

    tank = Scene([Obstacle.floor(-0.12)])
    tight = reach_map(robot, tank, at=-0.105, step=0.02, margin=0.0)
    safe = reach_map(robot, tank, at=-0.105, step=0.02, margin=0.005)  # alpha5 reach's default
    assert np.nanmin(safe.clearance[safe.cls == REACHABLE], initial=1.0) > 0.005
    assert (safe.cls == REACHABLE).sum() < (tight.cls == REACHABLE).sum()  # the ring's 0.1-5 mm cells are out


def test_the_reach_command_marks_the_fish_and_skips_the_offset_search_on_request(tmp_path, capsys):
    scene = Scene([Obstacle.floor(FLOOR), Obstacle.box("crate", (0.2, -0.2, 0.0), (0.05, 0.05, 0.1))],
                  fish=(SMOLT, Fish(position=(0.6, 0.0, -0.038), name="far")), drop=DROP)
    scene.to_toml(tmp_path / "s.toml")
    code = main(["reach", "--scene", str(tmp_path / "s.toml"), "--step", "0.05", "--no-base-offset",
                 "--out", str(tmp_path / "m.png")])
    out = capsys.readouterr().out
    assert code == 0 and (tmp_path / "m.png").is_file()
    assert "fish 'smolt': has a collision-free grasp" in out
    assert "fish 'far': no collision-free grasp from here (base offsets not searched" in out
    assert "961" not in out and re.search(r"(\d+) points at 5 cm", out)  # the map grew to take in the far fish
    n = int(re.search(r"(\d+) points at 5 cm", out).group(1))
    assert n > int((2 * 0.45 / 0.05 + 1) ** 2)
