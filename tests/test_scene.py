"""Scene files: every obstacle type, round trip, and clear errors for bad input."""

from __future__ import annotations

import numpy as np
import pytest

from alpha5_planner.collision import CollisionModel
from alpha5_planner.exceptions import ObstacleNotFoundError, SceneError
from alpha5_planner.scene import Obstacle, Scene

CUBE_STL = """solid cube
""" + "".join(
    f"facet normal 0 0 0\n outer loop\n  vertex {a}\n  vertex {b}\n  vertex {c}\n endloop\nendfacet\n"
    for a, b, c in [
        ("0 0 0", "1 0 0", "1 1 0"), ("0 0 0", "1 1 0", "0 1 0"), ("0 0 1", "1 1 1", "1 0 1"), ("0 0 1", "0 1 1", "1 1 1"),
        ("0 0 0", "1 0 1", "1 0 0"), ("0 0 0", "0 0 1", "1 0 1"), ("0 1 0", "1 1 0", "1 1 1"), ("0 1 0", "1 1 1", "0 1 1"),
        ("0 0 0", "0 1 0", "0 1 1"), ("0 0 0", "0 1 1", "0 0 1"), ("1 0 0", "1 1 1", "1 1 0"), ("1 0 0", "1 0 1", "1 1 1"),
    ]
) + "endsolid cube\n"

ALL_TYPES = """
name = "tank"
[[obstacles]]
name = "dead_fish"
type = "sphere"
position = [0.25, -0.02, 0.293]
radius = 0.03
[[obstacles]]
name = "pellet"
type = "point"
position = [0.0, -0.02, 0.293]
[[obstacles]]
name = "crate"
type = "box"
position = [0.3, 0.2, 0.0]
size = [0.1, 0.1, 0.05]
rpy = [0.0, 0.0, 0.3]
[[obstacles]]
name = "pipe"
type = "cylinder"
position = [-0.2, 0.25, 0.1]
radius = 0.02
length = 0.3
[[obstacles]]
name = "tether"
type = "capsule"
position = [0.1, -0.3, 0.2]
radius = 0.01
length = 0.2
velocity = [0.0, 0.05, 0.0]
until = 3.0
[[obstacles]]
name = "floor"
type = "halfspace"
normal = [0, 0, 2]
offset = -0.25
[[obstacles]]
name = "rock"
type = "mesh"
file = "cube.stl"
scale = 0.05
position = [0.3, -0.3, -0.1]
"""


def _write(tmp_path, text, name="scene.toml"):
    (tmp_path / "cube.stl").write_text(CUBE_STL)
    p = tmp_path / name
    p.write_text(text)
    return p


def test_every_obstacle_type_loads_and_gives_distances(tmp_path, robot):
    scene = Scene.from_toml(_write(tmp_path, ALL_TYPES))
    assert scene.name == "tank"
    assert [o.kind for o in scene] == ["sphere", "point", "box", "cylinder", "capsule", "halfspace", "mesh"]
    assert scene.obstacle("floor").spec["normal"] == [0.0, 0.0, 1.0]  # normalised
    cm = CollisionModel(robot, scene)
    D = cm.distances(np.radians([180, 150, 90, 0]))
    for name in scene.names:
        d = D.distance[[i for i, p in enumerate(D.pairs) if p.other_name == name]]
        assert d.size == cm.n_arm and np.all(np.isfinite(d))
    # the mesh cube (5 cm, corner at its position) is where the file and scale say
    rock = [i for i, p in enumerate(D.pairs) if p.other_name == "rock"]
    corner_far = D.point_other[rock]
    assert np.all(corner_far >= np.array([0.3, -0.3, -0.1]) - 1e-6) and np.all(corner_far <= np.array([0.35, -0.25, -0.05]) + 1e-6)


def test_toml_round_trip(tmp_path):
    scene = Scene.from_toml(_write(tmp_path, ALL_TYPES))
    out = tmp_path / "again.toml"
    scene.to_toml(out)
    again = Scene.from_toml(out)
    assert again.names == scene.names
    for a, b in zip(scene, again):
        assert a.kind == b.kind
        np.testing.assert_allclose(a.position, b.position)
        np.testing.assert_allclose(a.rotation, b.rotation)
        np.testing.assert_allclose(a.velocity, b.velocity)


@pytest.mark.parametrize(
    "body, message",
    [
        ('name = "x"\ntype = "cone"\nposition = [0,0,0]', r"obstacle 'x': unknown type 'cone'; types are: point, sphere"),
        ('name = "fish"\ntype = "sphere"\nposition = [0,0,0]', r"obstacle 'fish' \(sphere\): missing field 'radius'"),
        ('name = "crate"\ntype = "box"\nsize = [1,1,1]', r"obstacle 'crate' \(box\): missing field 'position'"),
        ('type = "sphere"\nposition = [0,0,0]\nradius = 1', r"an obstacle has no 'name'"),
        ('name = "fish"\nposition = [0,0,0]', r"obstacle 'fish': missing field 'type'"),
        ('name = "fish"\ntype = "sphere"\nposition = [0,0]\nradius = 0.1', r"obstacle 'fish': field 'position' must be 3 finite numbers"),
        ('name = "fish"\ntype = "sphere"\nposition = [0,0,0]\nradius = -0.1', r"obstacle 'fish': field 'radius' must be a positive"),
        ('name = "fish"\ntype = "sphere"\nposition = [0,0,0]\nradius = 0.1\ncolour = "red"', r"obstacle 'fish' \(sphere\): unknown field 'colour'"),
        ('name = "rock"\ntype = "mesh"\nposition = [0,0,0]\nfile = "nope.stl"', r"obstacle 'rock': mesh file '.*nope.stl' does not exist"),
    ],
)
def test_bad_scene_files_name_the_obstacle_and_field(tmp_path, body, message):
    with pytest.raises(SceneError, match=message):
        Scene.from_toml(_write(tmp_path, "[[obstacles]]\n" + body + "\n"))


def test_bad_files_and_names(tmp_path):
    with pytest.raises(SceneError, match="does not exist"):
        Scene.from_toml(tmp_path / "missing.toml")
    with pytest.raises(SceneError, match="not valid TOML"):
        Scene.from_toml(_write(tmp_path, "[[obstacles]\nname="))
    scene = Scene([Obstacle.sphere("fish", (0, 0, 0), 0.1)])
    with pytest.raises(ObstacleNotFoundError, match="no obstacle named 'shark'.*obstacles are: fish"):
        scene.move("shark", (0, 0, 0))
    with pytest.raises(SceneError, match="already has an obstacle named 'fish'"):
        scene.add(Obstacle.point("fish", (0, 0, 0)))
    with pytest.raises(SceneError, match="half-space"):
        Scene([Obstacle.floor(-0.2)]).move("floor", (0, 0, 0))


def test_example_scenes_load_and_leave_the_thesis_endpoints_free(robot):
    from pathlib import Path

    examples = sorted((Path(__file__).resolve().parents[1] / "examples").glob("*.toml"))
    assert examples
    for path in examples:
        scene = Scene.from_toml(path)
        assert len(scene) > 0
        if path.name == "tank.toml":  # the README's example plans between these
            cm = CollisionModel(robot, scene)
            for q in (np.radians([5, 90, 125, 0]), np.radians([5, 195, 66, 0])):
                assert not cm.in_collision(q), (path.name, q)


def test_the_task_tables_are_plain_data_whatever_is_imported(tmp_path):
    """The scene keeps [[fish]] and [drop] as plain tables (Scene.tables), written back as read; the
    drop point can be set (and cleared); a copy has tables of its own."""
    s = Scene.from_dict({"fish": [{"position": [0.3, 0, 0], "weight": 3}], "drop": {"position": [0, 1, 2]}})
    assert s.tables == {"fish": [{"position": [0.3, 0, 0], "weight": 3, "name": "fish0"}], "drop": {"position": [0.0, 1.0, 2.0]}}
    assert s.fish == ({"position": [0.3, 0, 0], "weight": 3, "name": "fish0"},)  # not read: the task room reads it
    s.to_toml(tmp_path / "t.toml")
    assert Scene.from_toml(tmp_path / "t.toml").tables == s.tables
    c = s.copy()
    s.drop = (0.1, 0.2, 0.3)
    assert s.drop.tolist() == [0.1, 0.2, 0.3] and c.drop.tolist() == [0.0, 1.0, 2.0]
    c.tables["fish"][0]["position"][0] = 9.0
    assert s.fish[0]["position"][0] == 0.3
    with pytest.raises(SceneError, match="drop point must be 3 finite numbers"):
        s.drop = (0.1, float("nan"), 0.3)
    s.drop = None
    assert s.drop is None and "drop" not in s.to_dict()
