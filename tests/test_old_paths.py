"""The module paths from before the rooms (issue 23) keep working for code outside the package:
each is the very module object of its new home (``alpha5_planner.ALIASES``), not a copy."""

from __future__ import annotations

import importlib
import subprocess
import sys

import pytest

import alpha5_planner

OLD_TO_NEW = {
    "alpha5_planner.goals": "alpha5_planner.task.goals",
    "alpha5_planner.cartesian": "alpha5_planner.task.cartesian",
    "alpha5_planner.reach": "alpha5_planner.task.reach",
    "alpha5_planner.pick": "alpha5_planner.task.pick",
    "alpha5_planner.pick_replay": "alpha5_planner.task.pick_replay",
    "alpha5_planner.pick_batch": "alpha5_planner.task.pick_batch",
    "alpha5_planner.payload": "alpha5_planner.collision.payload",
    "alpha5_planner.pointcloud": "alpha5_planner.scene.pointcloud",
    "alpha5_planner.collision.pointcloud": "alpha5_planner.scene.pointcloud",
    "alpha5_planner.motion_bounds": "alpha5_planner.collision.motion_bounds",
    "alpha5_planner.thesis_drive": "alpha5_planner.thesis.drive",
    "alpha5_planner.thesis_plots": "alpha5_planner.thesis.plots",
}


def test_the_alias_table_is_this_one():
    assert alpha5_planner.ALIASES == OLD_TO_NEW


@pytest.mark.parametrize("old", sorted(OLD_TO_NEW))
def test_each_old_path_is_the_new_module(old):
    new = importlib.import_module(OLD_TO_NEW[old])
    assert importlib.import_module(old) is new
    assert sys.modules[old] is new
    # the module keeps its own name and spec (the import system stamps the alias's spec; it is given back)
    assert new.__name__ == new.__spec__.name == OLD_TO_NEW[old]


def test_a_patch_through_one_name_is_seen_through_the_other(monkeypatch):
    import alpha5_planner.pick as old
    import alpha5_planner.task.pick as new

    monkeypatch.setattr(old, "GRASP_LIMIT_MARGIN", 0.123)
    assert new.GRASP_LIMIT_MARGIN == 0.123
    from alpha5_planner.goals import PositionGoal as A
    from alpha5_planner.task.goals import PositionGoal as B
    assert A is B


def test_planning_and_collision_give_every_name_of_their_core():
    import alpha5_planner.collision as collision
    import alpha5_planner.planning as planning
    from alpha5_planner.collision import model
    from alpha5_planner.planning import core

    for name in ("plan", "PlanResult", "Status", "Problem", "PLANNERS", "timed_trajectory", "check_plan_file",
                 "PLAN_CULL_BEYOND", "resolve_options", "invalid_result"):
        assert getattr(planning, name) is getattr(core, name), name
    for name in ("CollisionModel", "densify", "REACH_BOUND", "SUBSEGMENT", "path_clearance", "_scan_py", "PLANE_REFRESH"):
        assert getattr(collision, name) is getattr(model, name), name
    with pytest.raises(AttributeError, match="no attribute 'nothing_here'"):
        planning.nothing_here
    with pytest.raises(AttributeError, match="no attribute 'nothing_here'"):
        collision.nothing_here
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module("alpha5_planner.not_a_module")


def test_in_a_fresh_interpreter_the_scene_keeps_fish_tables_and_an_old_path_imports_first():
    """The scene imports nothing of the task: its [[fish]] tables are plain tables (and written back as
    they were) before and after the task room is imported (here through an old path, imported before
    its new one): the type does not depend on what was imported. The task room reads them as Fish
    objects (task.scene_fish), named as before."""
    code = (
        "import sys, alpha5_planner.scene as S\n"
        "sc = S.Scene.from_dict({'fish': [{'position': [0.3, 0, 0]}, {'name': 'cod', 'position': [0.4, 0, 0]}]})\n"
        "print('alpha5_planner.task' in sys.modules, type(sc.fish[0]).__name__, sc.to_dict()['fish'][1]['name'])\n"
        "import alpha5_planner.pick as p, alpha5_planner.task.pick as q, alpha5_planner.thesis_plots as t\n"
        "from alpha5_planner.pick import Fish\n"
        "import alpha5_planner.thesis.plots as u\n"
        "print(p is q, t is u, p.__spec__.name, Fish.__module__)\n"
        "from alpha5_planner.task import scene_fish\n"
        "print(type(sc.fish[0]).__name__, type(scene_fish(sc)[0]).__name__, [f.name for f in scene_fish(sc)], scene_fish(sc)[1].position.tolist())\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split("\n")
    assert out[0] == "False dict cod"
    assert out[1] == "True True alpha5_planner.task.pick alpha5_planner.task.pick"
    assert out[2] == "dict Fish ['fish0', 'cod'] [0.4, 0.0, 0.0]"
