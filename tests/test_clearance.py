"""Clearance is two numbers, on the real arm: obstacle and self, each with the pair that was close."""

from __future__ import annotations

import json

import numpy as np
import pytest

from alpha5_planner.cli import main
from alpha5_planner.collision import CollisionModel, densify
from alpha5_planner.planning import plan
from alpha5_planner.scene import Scene, thesis_scene

START, GOAL = np.radians([5, 90, 125, 0]), np.radians([5, 195, 66, 0])


def _independent(robot, scene, path, self_pairs: bool):
    cm = CollisionModel(robot, scene if not self_pairs else Scene(), self_collision=self_pairs)
    qs = densify(path, 0.002)
    best = min(((cm.distances(q).min_distance, cm.distances(q).closest()) for q in qs), key=lambda t: t[0])
    return best[0], (best[1].arm_name, best[1].other_name)


@pytest.mark.parametrize("method", ["thesis", "pf"])
def test_obstacle_and_self_clearance_on_the_real_arm(robot, method):
    scene = thesis_scene()
    r = plan(robot, scene, START, GOAL, method=method, seed=0)
    d, pair = _independent(robot, scene, r.path, self_pairs=False)
    assert r.obstacle_clearance == pytest.approx(d, abs=1e-9) and r.obstacle_pair == pair
    assert pair[1] == "obstacle"
    d, pair = _independent(robot, scene, r.path, self_pairs=True)
    assert r.self_clearance == pytest.approx(d, abs=1e-9) and r.self_pair == pair
    assert r.min_clearance == min(r.obstacle_clearance, r.self_clearance)
    # the thesis's own point model says something else; what is reported is the real arm's
    if method == "thesis":
        assert r.obstacle_clearance < 0.07


def test_free_space_has_no_obstacle_clearance_and_says_so(robot, tmp_path, capsys, monkeypatch):
    r = plan(robot, None, START, GOAL, method="pf")
    assert r.obstacle_clearance == np.inf and r.obstacle_pair is None
    assert r.self_pair == ("mount_tube", "upper_arm_long") and 0.005 < r.self_clearance < 0.008
    j = r.to_json()
    assert j["obstacle_clearance_m"] is None and j["self_clearance_pair"] == ["mount_tube", "upper_arm_long"]
    assert j["min_clearance_m"] == pytest.approx(r.self_clearance)  # the old key is kept
    monkeypatch.chdir(tmp_path)
    assert main(["plan", "--start", "5", "90", "125", "0", "--goal", "5", "195", "66", "0", "--deg", "--method", "pf",
                 "--out", "p.json"]) == 0
    out = capsys.readouterr().out
    assert "obstacle clearance - (no obstacle pairs), self clearance 6.3 mm (mount_tube - upper_arm_long)" in out
    assert "min clearance" not in out
    assert json.loads((tmp_path / "p.json").read_text())["self_clearance_m"] == pytest.approx(r.self_clearance)


def test_info_names_both_pairs(capsys):
    assert main(["info"]) == 0
    out = capsys.readouterr().out
    assert "obstacle clearance 227.5 mm: shoulder_housing - obstacle" in out
    assert "self clearance 6.3 mm: mount_tube - upper_arm_long" in out
    with pytest.raises(SystemExit):
        main(["info", "--help"])
    assert "(0, -0.02, 0.293) m" in " ".join(capsys.readouterr().out.split())  # the default obstacle, in the help
