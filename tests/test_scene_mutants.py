"""Scene files, exactly (issue 16): every message a bad table gets, every default, every text written.

The round-trip tests (``test_scene_roundtrip.py``) show that what is written reads back the same;
these pin down *what* is read and written: the whole message of every refusing branch of
``Obstacle.from_dict``, ``Scene.from_dict``, ``Scene.from_toml`` and the validators (an error
message is part of the contract: what was wrong and what is allowed), the defaults a table may
leave out, the TOML text ``to_toml`` writes for each obstacle type and each optional field, and the
scene editing methods (``move``, ``copy``, ``remove``, ``set_time``, the shape shortcuts).
Real files in ``tmp_path`` for meshes, clouds and scene files; nothing is mocked.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import coal
import numpy as np
import pytest

from alpha5_planner.exceptions import ObstacleNotFoundError, SceneError
from alpha5_planner.task import scene_fish
from alpha5_planner.task.pick import Fish
from alpha5_planner.scene import MAX_MESH_BYTES, OBSTACLE_TYPES, Obstacle, Scene, _finite, _mesh_scale, _positive, _vec

from test_scene import CUBE_STL  # the unit cube, corner at the origin, as an ASCII STL

TYPES = "point, sphere, box, cylinder, capsule, halfspace, mesh, pointcloud"


def _refused(call, *args, **kw) -> str:
    with pytest.raises(SceneError) as e:
        call(*args, **kw)
    return str(e.value)


def _obstacle_refused(table: dict, base_dir=None) -> str:
    return _refused(Obstacle.from_dict, table, base_dir)


@pytest.fixture
def cube(tmp_path) -> Path:
    p = tmp_path / "rock.stl"
    p.write_text(CUBE_STL)
    return p


@pytest.fixture
def cloud(tmp_path) -> Path:
    p = tmp_path / "cloud.npy"
    np.save(p, np.array([[x, y, 0.0] for x in (0.0, 0.02) for y in (0.0, 0.02)]))
    return p


def _aabb(g) -> tuple[list, list]:
    g.computeLocalAABB()
    return np.asarray(g.aabb_local.min_).tolist(), np.asarray(g.aabb_local.max_).tolist()


# -- the validators ----------------------------------------------------------------------------


def test_vec_messages_and_values():
    assert _refused(_vec, "o", "rpy", "fast") == "obstacle 'o': field 'rpy' must be 3 numbers, got 'fast'"  # ValueError
    assert _refused(_vec, "o", "rpy", {"a": 1}) == "obstacle 'o': field 'rpy' must be 3 numbers, got {'a': 1}"  # TypeError
    assert _refused(_vec, "o", "rpy", ["a", "b", "c"]) == "obstacle 'o': field 'rpy' must be 3 numbers, got ['a', 'b', 'c']"
    assert _refused(_vec, "o", "size", [1, 2]) == "obstacle 'o': field 'size' must be 3 finite numbers, got [1, 2]"
    assert _refused(_vec, "o", "size", [1, math.nan, 2]) == "obstacle 'o': field 'size' must be 3 finite numbers, got [1, nan, 2]"
    assert _refused(_vec, "o", "size", [1, 2, math.inf]) == "obstacle 'o': field 'size' must be 3 finite numbers, got [1, 2, inf]"
    assert _refused(_vec, "o", "q", [1, 2, 3], 4) == "obstacle 'o': field 'q' must be 4 finite numbers, got [1, 2, 3]"
    v = _vec("o", "position", [1, 2, 3])
    assert v.dtype == np.float64 and v.tolist() == [1.0, 2.0, 3.0]
    assert _vec("o", "q", [1, 2, 3, 4], 4).tolist() == [1.0, 2.0, 3.0, 4.0]


def test_finite_and_positive_messages_and_values():
    assert _refused(_finite, "o", "f", "x") == "obstacle 'o': field 'f' must be a number, got 'x'"  # the default "what"
    assert _refused(_finite, "o", "f", True, "a count") == "obstacle 'o': field 'f' must be a count, got True"  # bool is no number
    assert _refused(_finite, "o", "f", math.nan) == "obstacle 'o': field 'f' must be a number, got nan"
    assert _refused(_finite, "o", "f", -math.inf) == "obstacle 'o': field 'f' must be a number, got -inf"
    assert _refused(_finite, "o", "f", None) == "obstacle 'o': field 'f' must be a number, got None"
    assert _refused(_finite, "o", "f", -0.5, "a time", 0.0) == "obstacle 'o': field 'f' must be a time, got -0.5"
    assert _refused(_finite, "o", "f", 1.5, "a time", 2.0) == "obstacle 'o': field 'f' must be a time, got 1.5"
    for value in (2, 2.0, np.int64(2), np.float32(2.0), np.float64(2.0)):
        v = _finite("o", "f", value)
        assert type(v) is float and v == 2.0
    assert _finite("o", "f", -3) == -3.0  # no minimum: any finite number
    assert _finite("o", "f", 0.0, "a time", 0.0) == 0.0 and _finite("o", "f", 2.0, "a time", 2.0) == 2.0  # the minimum is allowed
    assert _finite("o", "f", 0.5, "a time", 0.0) == 0.5
    assert _refused(_positive, "o", "radius", 0.0) == "obstacle 'o': field 'radius' must be a positive number of metres, got 0.0"
    assert _refused(_positive, "o", "radius", -1) == "obstacle 'o': field 'radius' must be a positive number of metres, got -1"
    assert _refused(_positive, "o", "radius", "big") == "obstacle 'o': field 'radius' must be a positive number of metres, got 'big'"
    assert _positive("o", "radius", 0.5) == 0.5 and _positive("o", "radius", 1e-9) == 1e-9 and _positive("o", "radius", 3) == 3.0


def test_mesh_scale_messages_and_values():
    per_unit = "must be a positive number of metres per file unit"
    assert _refused(_mesh_scale, "m", "big") == f"obstacle 'm': field 'scale' {per_unit} (e.g. 0.001 for mm), or three, got 'big'"
    assert _refused(_mesh_scale, "m", 0.0) == f"obstacle 'm': field 'scale' {per_unit}, got 0.0"
    assert _refused(_mesh_scale, "m", -2) == f"obstacle 'm': field 'scale' {per_unit}, got -2"
    assert _refused(_mesh_scale, "m", [1.0, 0.0, 1.0]) == "obstacle 'm': field 'scale' must be positive (metres per file unit), got [1.0, 0.0, 1.0]"
    assert _refused(_mesh_scale, "m", (1.0, 1.0, -1.0)) == "obstacle 'm': field 'scale' must be positive (metres per file unit), got (1.0, 1.0, -1.0)"
    assert _refused(_mesh_scale, "m", [1.0, 2.0]) == "obstacle 'm': field 'scale' must be 3 finite numbers, got [1.0, 2.0]"
    assert _mesh_scale("m", 0.001).tolist() == [0.001] * 3
    assert _mesh_scale("m", [1, 2, 3]).tolist() == [1.0, 2.0, 3.0]
    assert _mesh_scale("m", (0.5, 0.5, 0.25)).tolist() == [0.5, 0.5, 0.25]


# -- Obstacle.from_dict: each refusing branch, the whole message -------------------------------


def test_an_obstacle_that_is_not_a_table_or_has_no_name():
    assert _obstacle_refused([1, 2]) == "an obstacle must be a table of fields, got [1, 2]"
    no_name = "an obstacle has no 'name' (a non-empty string); its fields are "
    assert _obstacle_refused({"type": "point", "position": [0, 0, 0]}) == no_name + "['position', 'type']"
    assert _obstacle_refused({"name": "", "type": "point"}) == no_name + "['name', 'type']"
    assert _obstacle_refused({"name": 7, "type": "point"}) == no_name + "['name', 'type']"


def test_type_missing_or_unknown():
    assert _obstacle_refused({"name": "o", "position": [0, 0, 0]}) == f"obstacle 'o': missing field 'type' (one of {TYPES})"
    assert _obstacle_refused({"name": "o", "type": "cone"}) == f"obstacle 'o': unknown type 'cone'; types are: {TYPES}"
    assert _obstacle_refused({"name": "o", "type": None}) == f"obstacle 'o': missing field 'type' (one of {TYPES})"


@pytest.mark.parametrize("table, message", [
    ({"type": "point"}, "obstacle 'o' (point): missing field 'position'; a point needs position"),
    ({"type": "sphere", "position": [0, 0, 0]}, "obstacle 'o' (sphere): missing field 'radius'; a sphere needs position, radius"),
    ({"type": "sphere", "radius": 1.0}, "obstacle 'o' (sphere): missing field 'position'; a sphere needs position, radius"),
    ({"type": "box", "position": [0, 0, 0]}, "obstacle 'o' (box): missing field 'size'; a box needs position, size"),
    ({"type": "cylinder", "position": [0, 0, 0]}, "obstacle 'o' (cylinder): missing field 'radius'; a cylinder needs position, radius, length"),
    ({"type": "cylinder", "radius": 0.1}, "obstacle 'o' (cylinder): missing field 'position'; a cylinder needs position, radius, length"),
    ({"type": "capsule", "position": [0, 0, 0], "radius": 0.1}, "obstacle 'o' (capsule): missing field 'length'; a capsule needs position, radius, length"),
    ({"type": "halfspace", "offset": 0.0}, "obstacle 'o' (halfspace): missing field 'normal'; a halfspace needs normal, offset"),
    ({"type": "halfspace"}, "obstacle 'o' (halfspace): missing field 'normal'; a halfspace needs normal, offset"),
    ({"type": "mesh", "position": [0, 0, 0]}, "obstacle 'o' (mesh): missing field 'file'; a mesh needs position, file"),
    ({"type": "mesh"}, "obstacle 'o' (mesh): missing field 'position'; a mesh needs position, file"),
    ({"type": "pointcloud", "file": "c.npy"}, "obstacle 'o' (pointcloud): missing field 'resolution'; a pointcloud needs file, resolution"),
])
def test_a_missing_field_is_named_with_what_the_type_needs(table, message):
    assert _obstacle_refused({"name": "o", **table}) == message


@pytest.mark.parametrize("table, message", [
    ({"type": "point", "position": [0, 0, 0], "radius": 1.0},
     "obstacle 'o' (point): unknown field 'radius'; allowed: name, position, rpy, type, until, velocity"),
    ({"type": "sphere", "position": [0, 0, 0], "radius": 0.1, "zeta": 1, "colour": "red"},
     "obstacle 'o' (sphere): unknown field 'colour'; allowed: name, position, radius, rpy, type, until, velocity"),
    ({"type": "box", "position": [0, 0, 0], "size": [1, 1, 1], "q": [0, 0, 0, 0]},
     "obstacle 'o' (box): unknown field 'q'; allowed: name, position, rpy, size, type, until, velocity"),
    ({"type": "halfspace", "normal": [0, 0, 1], "offset": 0.0, "length": 1.0},
     "obstacle 'o' (halfspace): unknown field 'length'; allowed: name, normal, offset, position, rpy, type, until, velocity"),
    # scale is metres per file unit: only the types read from a file take it (a sphere ignored it)
    ({"type": "sphere", "position": [0, 0, 0], "radius": 0.1, "scale": 0.001},
     "obstacle 'o' (sphere): unknown field 'scale'; allowed: name, position, radius, rpy, type, until, velocity"),
    ({"type": "capsule", "position": [0, 0, 0], "radius": 0.1, "length": 0.2, "scale": 1.0},
     "obstacle 'o' (capsule): unknown field 'scale'; allowed: length, name, position, radius, rpy, type, until, velocity"),
    ({"type": "pointcloud", "file": "c.npy", "resolution": 0.01, "radius": 1.0},
     "obstacle 'o' (pointcloud): unknown field 'radius'; allowed: file, name, position, q, resolution, rpy, scale, self_margin, type, until, velocity"),
])
def test_an_unknown_field_is_named_with_the_allowed_ones(table, message):
    assert _obstacle_refused({"name": "o", **table}) == message


@pytest.mark.parametrize("extra, message", [
    ({"position": [0, 0]}, "obstacle 'o': field 'position' must be 3 finite numbers, got [0, 0]"),
    ({"rpy": [0, 0]}, "obstacle 'o': field 'rpy' must be 3 finite numbers, got [0, 0]"),
    ({"rpy": "up"}, "obstacle 'o': field 'rpy' must be 3 numbers, got 'up'"),
    ({"velocity": "fast"}, "obstacle 'o': field 'velocity' must be 3 numbers, got 'fast'"),
    ({"velocity": [0, 0, math.nan]}, "obstacle 'o': field 'velocity' must be 3 finite numbers, got [0, 0, nan]"),
    ({"until": -1.0}, "obstacle 'o': field 'until' must be a time >= 0 s (a number), got -1.0"),
    ({"until": math.inf}, "obstacle 'o': field 'until' must be a time >= 0 s (a number), got inf"),
    ({"until": "soon"}, "obstacle 'o': field 'until' must be a time >= 0 s (a number), got 'soon'"),
    ({"radius": 0.0}, "obstacle 'o': field 'radius' must be a positive number of metres, got 0.0"),
    ({"radius": "big"}, "obstacle 'o': field 'radius' must be a positive number of metres, got 'big'"),
])
def test_a_bad_value_of_a_sphere_is_refused_with_what_is_allowed(extra, message):
    table = {"name": "o", "type": "sphere", "position": [0, 0, 0], "radius": 0.1, **extra}
    assert _obstacle_refused(table) == message


@pytest.mark.parametrize("table, message", [
    ({"type": "box", "position": [0, 0, 0], "size": [0.1, 0.0, 0.1]},
     "obstacle 'o': field 'size' must be 3 positive extents in metres, got [0.1, 0.0, 0.1]"),
    ({"type": "box", "position": [0, 0, 0], "size": [0.1, 0.1, -0.1]},
     "obstacle 'o': field 'size' must be 3 positive extents in metres, got [0.1, 0.1, -0.1]"),
    ({"type": "box", "position": [0, 0, 0], "size": [0.1, 0.1]}, "obstacle 'o': field 'size' must be 3 finite numbers, got [0.1, 0.1]"),
    ({"type": "cylinder", "position": [0, 0, 0], "radius": 0.0, "length": 0.2},
     "obstacle 'o': field 'radius' must be a positive number of metres, got 0.0"),
    ({"type": "cylinder", "position": [0, 0, 0], "radius": 0.1, "length": 0.0},
     "obstacle 'o': field 'length' must be a positive number of metres, got 0.0"),
    ({"type": "capsule", "position": [0, 0, 0], "radius": -0.1, "length": 0.2},
     "obstacle 'o': field 'radius' must be a positive number of metres, got -0.1"),
    ({"type": "capsule", "position": [0, 0, 0], "radius": 0.1, "length": -0.2},
     "obstacle 'o': field 'length' must be a positive number of metres, got -0.2"),
    ({"type": "halfspace", "normal": [0, 0, 0], "offset": 0.0}, "obstacle 'o': field 'normal' must be a non-zero vector"),
    ({"type": "halfspace", "normal": [0, 0], "offset": 0.0}, "obstacle 'o': field 'normal' must be 3 finite numbers, got [0, 0]"),
    ({"type": "halfspace", "normal": [0, 0, 1], "offset": "low"}, "obstacle 'o': field 'offset' must be a finite number of metres, got 'low'"),
    ({"type": "halfspace", "normal": [0, 0, 1], "offset": math.nan}, "obstacle 'o': field 'offset' must be a finite number of metres, got nan"),
    ({"type": "halfspace", "normal": [0, 0, 1], "offset": 0.0, "position": [1, 2]},
     "obstacle 'o': field 'position' must be 3 finite numbers, got [1, 2]"),
])
def test_a_bad_shape_value_is_refused_with_what_is_allowed(table, message):
    assert _obstacle_refused({"name": "o", **table}) == message


def test_a_point_cloud_takes_no_velocity(tmp_path, cloud):
    table = {"name": "o", "type": "pointcloud", "file": cloud.name, "resolution": 0.01, "velocity": [0, 0, 0]}
    assert _obstacle_refused(table, tmp_path) == "obstacle 'o': a point cloud is sensed where it is; it takes no 'velocity'"


def test_bad_mesh_files_are_named(tmp_path, cube):
    mesh = {"name": "m", "type": "mesh", "position": [0, 0, 0]}
    assert _obstacle_refused({**mesh, "file": 3}) == "obstacle 'm': field 'file' must be the mesh's file name (a string), got 3"
    assert _obstacle_refused({**mesh, "file": ""}) == "obstacle 'm': field 'file' must be the mesh's file name (a string), got ''"
    assert _obstacle_refused({**mesh, "file": "nope.stl"}, tmp_path) == f"obstacle 'm': mesh file '{tmp_path / 'nope.stl'}' does not exist"
    (tmp_path / "dir.stl").mkdir()
    assert _obstacle_refused({**mesh, "file": "dir.stl"}, tmp_path) == f"obstacle 'm': mesh file '{tmp_path / 'dir.stl'}' is a folder"
    assert _obstacle_refused({**mesh, "file": cube.name, "scale": 0}, tmp_path) == (
        "obstacle 'm': field 'scale' must be a positive number of metres per file unit, got 0")
    (tmp_path / "junk.stl").write_text("junk")
    msg = _obstacle_refused({**mesh, "file": "junk.stl"}, tmp_path)
    assert msg.startswith(f"obstacle 'm': cannot read mesh file '{tmp_path / 'junk.stl'}': ") and len(msg) > len(
        f"obstacle 'm': cannot read mesh file '{tmp_path / 'junk.stl'}': ") + 10  # Coal's own reason follows


def test_a_mesh_file_over_the_size_limit_is_refused_before_coal_reads_it(tmp_path):
    """A sparse file (no disk written): 1 byte over the limit is refused with its size and the limit;
    exactly at the limit it goes on to Coal (which cannot read these zeros, and says so)."""
    assert MAX_MESH_BYTES == 16 * 2**20
    mesh = {"name": "m", "type": "mesh", "position": [0, 0, 0]}
    for name, size in (("over.stl", MAX_MESH_BYTES + 1), ("at.stl", MAX_MESH_BYTES), ("huge.stl", 40 * 2**20 + 3 * 2**17)):
        with open(tmp_path / name, "wb") as f:
            f.truncate(size)
    limit = ("MB limit (alpha5_planner.scene.MAX_MESH_BYTES): decimate it (a tank wall needs a few thousand triangles)")
    assert _obstacle_refused({**mesh, "file": "over.stl"}, tmp_path) == (
        f"obstacle 'm': mesh file '{tmp_path / 'over.stl'}' is 16.0 MB, more than the 16 {limit}")
    assert _obstacle_refused({**mesh, "file": "huge.stl"}, tmp_path) == (
        f"obstacle 'm': mesh file '{tmp_path / 'huge.stl'}' is 40.4 MB, more than the 16 {limit}")
    assert _obstacle_refused({**mesh, "file": "at.stl"}, tmp_path).startswith(
        f"obstacle 'm': cannot read mesh file '{tmp_path / 'at.stl'}': ")


# -- Obstacle.from_dict: what each table builds, the defaults, and to_dict ----------------------


def test_defaults_of_a_table_that_leaves_the_options_out():
    o = Obstacle.from_dict({"name": "p", "type": "point", "position": [1, 2, 3]})
    assert (o.name, o.kind) == ("p", "point") and o.position.dtype == np.float64 and o.position.tolist() == [1.0, 2.0, 3.0]
    assert isinstance(o.geometry, coal.Sphere) and o.geometry.radius == 0.0
    assert np.array_equal(o.rotation, np.eye(3)) and np.array_equal(o.velocity, np.zeros(3)) and o.until is None
    assert not o.moving and o.spec == {"name": "p", "type": "point", "position": [1, 2, 3]}
    h = Obstacle.from_dict({"name": "h", "type": "halfspace", "normal": [0, 3, 4], "offset": 2})
    assert h.position.tolist() == [0.0, 0.0, 0.0]  # a half-space has no position: the origin
    assert np.asarray(h.geometry.n).tolist() == pytest.approx([0.0, 0.6, 0.8], abs=1e-15) and h.geometry.d == 2.0
    assert h.spec == {"name": "h", "type": "halfspace", "normal": [0.0, 0.6, 0.8], "offset": 2.0}
    assert type(h.spec["offset"]) is float
    placed = Obstacle.from_dict({"name": "h", "type": "halfspace", "normal": [0, 0, 1], "offset": 0, "position": [1, 2, 3]})
    assert placed.position.tolist() == [1.0, 2.0, 3.0]


def test_the_table_is_copied_and_the_options_are_read():
    d = {"name": "s", "type": "sphere", "position": [0, 0, 1], "radius": 0.5, "rpy": [0, 0, math.pi / 2],
         "velocity": [0.1, 0, 0], "until": 0.0}
    o = Obstacle.from_dict(d)
    d["radius"] = 9.0
    assert o.spec["radius"] == 0.5 and o.geometry.radius == 0.5
    np.testing.assert_allclose(o.rotation, [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-15)
    assert o.velocity.tolist() == [0.1, 0.0, 0.0] and o.until == 0.0 and type(o.until) is float
    assert Obstacle.from_dict({**d, "until": 2}).until == 2.0
    assert Obstacle.from_dict({**d, "until": 0.5}).until == 0.5
    box = Obstacle.from_dict({"name": "b", "type": "box", "position": [0, 0, 0], "size": [0.1, 0.2, 0.4]})
    assert np.asarray(box.geometry.halfSide).tolist() == pytest.approx([0.05, 0.1, 0.2])
    for kind, cls in (("cylinder", coal.Cylinder), ("capsule", coal.Capsule)):
        g = Obstacle.from_dict({"name": "c", "type": kind, "position": [0, 0, 0], "radius": 0.1, "length": 0.4}).geometry
        assert type(g) is cls and g.radius == 0.1 and g.halfLength == pytest.approx(0.2)


def test_a_mesh_is_found_beside_the_scene_or_the_working_folder_and_scaled(tmp_path, cube, monkeypatch):
    mesh = {"name": "m", "type": "mesh", "position": [0, 0, 0]}
    o = Obstacle.from_dict({**mesh, "file": "rock.stl"}, tmp_path)
    assert o.spec["file"] == str(cube) and _aabb(o.geometry) == ([0, 0, 0], [1, 1, 1])  # scale 1 by default
    assert Obstacle.from_dict({**mesh, "file": str(cube)}, tmp_path / "elsewhere").spec["file"] == str(cube)  # absolute
    monkeypatch.chdir(tmp_path)  # no base folder: relative to the working folder
    o = Obstacle.from_dict({**mesh, "file": "rock.stl"})
    assert o.spec["file"] == "rock.stl" and o.geometry.num_vertices > 0
    lo, hi = _aabb(Obstacle.from_dict({**mesh, "file": "rock.stl", "scale": 0.5}).geometry)
    assert lo == [0, 0, 0] and hi == pytest.approx([0.5] * 3)
    lo, hi = _aabb(Obstacle.from_dict({**mesh, "file": "rock.stl", "scale": [1, 2, 3]}).geometry)
    assert hi == pytest.approx([1, 2, 3])


def test_a_point_cloud_is_found_beside_the_scene_and_needs_no_position(tmp_path, cloud):
    o = Obstacle.from_dict({"name": "c", "type": "pointcloud", "file": "cloud.npy", "resolution": 0.01}, tmp_path)
    assert isinstance(o.geometry, coal.OcTree) and o.position.tolist() == [0.0, 0.0, 0.0] and o.spec["file"] == str(cloud)
    assert o.spec["_points"] == 4 and o.spec["_points_removed"] == 0
    assert o.to_dict() == {"name": "c", "type": "pointcloud", "file": str(cloud), "resolution": 0.01, "position": [0.0, 0.0, 0.0]}
    placed = Obstacle.from_dict({"name": "c", "type": "pointcloud", "file": "cloud.npy", "resolution": 0.01,
                                 "position": [0, 0, 1], "rpy": [0, 0, math.pi]}, tmp_path)
    assert placed.position.tolist() == [0.0, 0.0, 1.0]
    np.testing.assert_allclose(placed.rotation, np.diag([-1.0, -1.0, 1.0]), atol=1e-15)


def test_to_dict_writes_the_position_but_never_load_notes_or_a_half_space_position():
    o = Obstacle("o", "sphere", coal.Sphere(1.0), np.array([1, 2, 3]), spec={"name": "o", "type": "sphere", "radius": 1.0, "_note": 3})
    d = o.to_dict()
    assert d == {"name": "o", "type": "sphere", "radius": 1.0, "position": [1.0, 2.0, 3.0]}
    assert all(type(v) is float for v in d["position"])
    assert "_note" in o.spec  # not removed from the obstacle, only not written
    h = Obstacle.floor(-0.25)
    assert h.to_dict() == {"name": "floor", "type": "halfspace", "normal": [0.0, 0.0, 1.0], "offset": -0.25}


# -- motion ----------------------------------------------------------------------------------


def test_position_and_velocity_at_are_copies_and_clamped():
    still = Obstacle.sphere("s", (1.0, 2.0, 3.0), 0.1)
    p = still.position_at(5.0)
    assert p.tolist() == [1.0, 2.0, 3.0]
    p[0] = 9.0
    assert still.position[0] == 1.0
    v = still.velocity_at(1.0)
    v[0] = 9.0
    assert still.velocity.tolist() == [0.0, 0.0, 0.0]
    moving = Obstacle.sphere("m", (0.0, 0.0, 0.0), 0.1, velocity=[1.0, 0.0, 0.0])
    assert moving.position_at(-2.0).tolist() == [0.0, 0.0, 0.0] and moving.position_at(0.5).tolist() == [0.5, 0.0, 0.0]
    assert moving.position_at(1000.0).tolist() == [1000.0, 0.0, 0.0]  # no until: never stops
    v = moving.velocity_at(1000.0)
    assert v.tolist() == [1.0, 0.0, 0.0]
    v[0] = 9.0
    assert moving.velocity[0] == 1.0
    stops = Obstacle.sphere("u", (0.0, 0.0, 0.0), 0.1, velocity=[1.0, 0.0, 0.0], until=2.0)
    assert stops.position_at(1.5).tolist() == [1.5, 0.0, 0.0] and stops.position_at(3.0).tolist() == [2.0, 0.0, 0.0]
    assert stops.velocity_at(1.9).tolist() == [1.0, 0.0, 0.0] and stops.velocity_at(2.0).tolist() == [0.0, 0.0, 0.0]


# -- the shape shortcuts ---------------------------------------------------------------------


def test_the_shape_shortcuts_build_the_tables_they_name():
    assert Obstacle.point("p", (1, 2, 3)).spec == {"name": "p", "type": "point", "position": [1, 2, 3]}
    assert Obstacle.sphere("s", (1, 2, 3), 0.5, until=1.0).spec == {"name": "s", "type": "sphere", "position": [1, 2, 3], "radius": 0.5, "until": 1.0}
    assert Obstacle.box("b", (1, 2, 3), (0.1, 0.2, 0.3)).spec == {"name": "b", "type": "box", "position": [1, 2, 3], "size": [0.1, 0.2, 0.3]}
    assert Obstacle.box("b", (1, 2, 3), (0.1, 0.2, 0.3), rpy=(0, 0, 1), until=2.0).spec == {
        "name": "b", "type": "box", "position": [1, 2, 3], "size": [0.1, 0.2, 0.3], "until": 2.0, "rpy": [0, 0, 1]}
    for kind in ("cylinder", "capsule"):
        make = getattr(Obstacle, kind)
        assert make("c", (1, 2, 3), 0.1, 0.4).spec == {"name": "c", "type": kind, "position": [1, 2, 3], "radius": 0.1, "length": 0.4}
        assert make("c", (1, 2, 3), 0.1, 0.4, rpy=(1, 0, 0), velocity=[0, 0, 1]).spec == {
            "name": "c", "type": kind, "position": [1, 2, 3], "radius": 0.1, "length": 0.4, "velocity": [0, 0, 1], "rpy": [1, 0, 0]}
    assert Obstacle.halfspace("w", (2, 0, 0), 0.5).spec == {"name": "w", "type": "halfspace", "normal": [1.0, 0.0, 0.0], "offset": 0.5}
    f = Obstacle.floor(-0.3)
    assert (f.name, f.kind, f.spec) == ("floor", "halfspace", {"name": "floor", "type": "halfspace", "normal": [0.0, 0.0, 1.0], "offset": -0.3})
    assert Obstacle.floor(0.1, name="bed").name == "bed"
    assert [type(o.geometry) for o in (Obstacle.point("p", (0, 0, 0)), Obstacle.box("b", (0, 0, 0), (1, 1, 1)),
                                       Obstacle.cylinder("c", (0, 0, 0), 1, 1), Obstacle.capsule("k", (0, 0, 0), 1, 1))] == [
        coal.Sphere, coal.Box, coal.Cylinder, coal.Capsule]


# -- Scene: contents and editing ---------------------------------------------------------------


def test_a_new_scene_and_adding_obstacles():
    s = Scene()
    assert (s.name, s.fish, s.drop, s.version, s.time, len(s)) == ("scene", (), None, 0, 0.0, 0)
    assert str(_refused(s.obstacle, "x")) == "no obstacle named 'x' in scene 'scene'; obstacles are: (none)"
    a, b = Obstacle.point("a", (1, 0, 0)), Obstacle.sphere("b", (0, 1, 0), 0.1, velocity=[0, 0, 1])
    s = Scene([a, b], name="tank", fish=[Fish((0.3, 0, 0))], drop=[1, 2, 3])
    assert s.names == ("a", "b") and s.obstacles == (a, b) and s.version == 2 and s.obstacle("b") is b
    assert s.drop.dtype == np.float64 and s.drop.tolist() == [1.0, 2.0, 3.0] and isinstance(s.fish, tuple) and len(s.fish) == 1
    with pytest.raises(ObstacleNotFoundError) as e:
        s.obstacle("x")
    assert str(e.value) == "no obstacle named 'x' in scene 'tank'; obstacles are: a, b"
    assert _refused(s.add, Obstacle.point("a", (0, 0, 0))) == "scene 'tank' already has an obstacle named 'a'"
    assert s.version == 2
    s.set_time(2.0)
    c = s.add(Obstacle.sphere("c", (0, 0, 0), 0.1, velocity=[1, 0, 0]))
    assert s.obstacle("c") is c and s.version == 4  # set_time moved b (3), the add (4)
    assert s.pose("c")[0].tolist() == [2.0, 0.0, 0.0]  # added at the scene's time
    assert s.pose("b")[0].tolist() == [0.0, 1.0, 2.0]


def test_pose_move_and_remove():
    s = Scene([Obstacle.box("b", (1, 2, 3), (1, 1, 1), rpy=(0, 0, math.pi / 2)), Obstacle.floor(-1.0)], name="t")
    p, R = s.pose("b")
    p[0], R[0, 0] = 9.0, 9.0
    p2, R2 = s.pose("b")
    assert p2.tolist() == [1.0, 2.0, 3.0] and R2[0, 0] != 9.0  # copies
    v = s.version
    s.move("b", (0, 0, 1))
    p3, R3 = s.pose("b")
    assert p3.tolist() == [0.0, 0.0, 1.0] and np.array_equal(R3, R2) and s.version == v + 1  # rpy None keeps the rotation
    s.move("b", [1, 1, 1], rpy=[0, 0, 0])
    assert s.pose("b")[0].tolist() == [1.0, 1.0, 1.0] and np.array_equal(s.pose("b")[1], np.eye(3)) and s.version == v + 2
    assert s.obstacle("b").position.tolist() == [1.0, 2.0, 3.0]  # the obstacle keeps its table's pose
    assert _refused(s.move, "floor", (0, 0, 0)) == "obstacle 'floor' is a half-space; it has no position to move"
    assert _refused(s.move, "b", (0, 0)) == "obstacle 'b': field 'position' must be 3 finite numbers, got (0, 0)"
    assert _refused(s.move, "b", (0, 0, 0), rpy="x") == "obstacle 'b': field 'rpy' must be 3 numbers, got 'x'"
    with pytest.raises(ObstacleNotFoundError):
        s.move("nope", (0, 0, 0))
    with pytest.raises(ObstacleNotFoundError):
        s.pose("nope")
    v = s.version
    s.remove("b")
    assert s.names == ("floor",) and s.version == v + 1 and "b" not in s
    with pytest.raises(ObstacleNotFoundError) as e:
        s.remove("b")
    assert str(e.value) == "no obstacle named 'b' in scene 't'; obstacles are: floor"
    s.add(Obstacle.point("b", (5, 5, 5)))  # the name is free again, with its own pose
    assert s.pose("b")[0].tolist() == [5.0, 5.0, 5.0]


def test_set_time_moves_only_moving_obstacles_and_copy_is_independent():
    s = Scene([Obstacle.point("still", (0, 0, 0)), Obstacle.box("m", (0, 0, 0), (1, 1, 1), rpy=(0, 0, 1), velocity=[1, 0, 0], until=3.0)],
              name="t", fish=[Fish((0.3, 0, 0))], drop=(0, 0, 1))
    v = s.version
    s.move("still", (0, 0, 5))
    s.set_time(2)
    assert s.time == 2.0 and type(s.time) is float and s.version == v + 2
    assert s.pose("m")[0].tolist() == [2.0, 0.0, 0.0] and s.pose("still")[0].tolist() == [0.0, 0.0, 5.0]
    np.testing.assert_allclose(s.pose("m")[1], s.obstacle("m").rotation)
    s.set_time(10.0)
    assert s.pose("m")[0].tolist() == [3.0, 0.0, 0.0]  # until
    still = Scene([Obstacle.point("p", (0, 0, 0))])
    still.set_time(4.0)
    assert still.version == 1 and still.time == 4.0  # nothing moved: nothing to rebuild
    c = s.copy()
    assert (c.name, c.fish, c.time, c.names) == ("t", s.fish, 10.0, s.names) and c.drop.tolist() == [0.0, 0.0, 1.0]
    assert c.pose("still")[0].tolist() == [0.0, 0.0, 5.0] and c.pose("m")[0].tolist() == [3.0, 0.0, 0.0]
    c.move("still", (1, 1, 1))
    c.remove("m")
    assert s.pose("still")[0].tolist() == [0.0, 0.0, 5.0] and "m" in s
    s.move("still", (2, 2, 2))
    assert c.pose("still")[0].tolist() == [1.0, 1.0, 1.0] and (c.version, s.version) == (4, 6)  # each counts its own changes


# -- Scene.from_dict / from_toml: the scene tables ---------------------------------------------


@pytest.mark.parametrize("data, message", [
    ({"obstacles": {"name": "x"}}, "scene 's': 'obstacles' must be an array of tables ([[obstacles]])"),
    ({"fish": {"position": [0, 0, 0]}}, "scene 's': 'fish' must be an array of tables ([[fish]])"),
    ({"fish": [3]}, "a [[fish]] entry must be a table, got 3"),
    ({"drop": [0, 0, 0]}, "scene 's': [drop] must be a table with one field, position = [x, y, z] (metres)"),
    ({"drop": {}}, "scene 's': [drop] must be a table with one field, position = [x, y, z] (metres)"),
    ({"drop": {"position": [0, 0, 0], "yaw": 1}}, "scene 's': [drop] must be a table with one field, position = [x, y, z] (metres)"),
    ({"drop": {"position": [0, 0]}}, "scene 's': [drop] position must be 3 finite numbers [x, y, z] in metres"),
    ({"drop": {"position": [0, 0, math.inf]}}, "scene 's': [drop] position must be 3 finite numbers [x, y, z] in metres"),
    ({"drop": {"position": "here"}}, "scene 's': [drop] position must be 3 finite numbers [x, y, z] in metres"),
    ({"drop": {"position": {"x": 1}}}, "scene 's': [drop] position must be 3 finite numbers [x, y, z] in metres"),
    ({"drop": {"position": [[0, 0], [0]]}}, "scene 's': [drop] position must be 3 finite numbers [x, y, z] in metres"),
    ({"drop": {"position": ["a", "b", "c"]}}, "scene 's': [drop] position must be 3 finite numbers [x, y, z] in metres"),
    ({"fush": []}, "scene 's': unknown top-level key 'fush'; allowed: 'name', 'obstacles', 'fish', 'drop'"),
])
def test_bad_scene_tables_are_refused_with_what_is_allowed(data, message):
    assert _refused(Scene.from_dict, data, None, "s") == message


def test_scene_defaults_names_fish_and_drop(tmp_path, cube):
    s = Scene.from_dict({})
    assert (s.name, len(s), s.fish, s.drop) == ("scene", 0, (), None)
    assert Scene.from_dict({}, name="given").name == "given" and Scene.from_dict({"name": 7}, name="given").name == "7"
    s = Scene.from_dict({"fish": [{"position": [0.3, 0, 0]}, {"name": "cod", "position": [0.4, 0, 0]}, {"position": [0.5, 0, 0]}],
                         "drop": {"position": [0, 1, 2]}})
    assert [f.name for f in scene_fish(s)] == ["fish0", "cod", "fish2"] and scene_fish(s)[1].position.tolist() == [0.4, 0.0, 0.0]
    assert s.drop.dtype == np.float64 and s.drop.tolist() == [0.0, 1.0, 2.0]
    s = Scene.from_dict({"obstacles": [{"name": "m", "type": "mesh", "position": [0, 0, 0], "file": cube.name}]}, base_dir=tmp_path)
    assert s.obstacle("m").spec["file"] == str(cube)


def test_bad_scene_files_are_refused_naming_the_file(tmp_path):
    assert _refused(Scene.from_toml, tmp_path) == f"scene file '{tmp_path}' is a folder; give a .toml file (e.g. examples/tank.toml)"
    assert _refused(Scene.from_toml, tmp_path / "no.toml") == f"scene file '{tmp_path / 'no.toml'}' does not exist"
    (tmp_path / "latin.toml").write_bytes(b'name = "caf\xe9"\n')
    assert _refused(Scene.from_toml, tmp_path / "latin.toml") == (
        f"scene file '{tmp_path / 'latin.toml'}' is not UTF-8 text (byte 11); a scene is a TOML file")
    text = "[[obstacles]]\nname = \n"
    (tmp_path / "bad.toml").write_text(text)
    with pytest.raises(tomllib.TOMLDecodeError) as why:
        tomllib.loads(text)
    with pytest.raises(SceneError) as e:
        Scene.from_toml(str(tmp_path / "bad.toml"))  # a str path too
    assert str(e.value) == f"scene file '{tmp_path / 'bad.toml'}' is not valid TOML: {why.value}"
    assert isinstance(e.value.__cause__, tomllib.TOMLDecodeError)
    # a regular file that cannot be read (EIO): the reason, not the errno's repr
    assert _refused(Scene.from_toml, "/proc/self/mem") == "cannot read scene file '/proc/self/mem': Input/output error"


def test_a_scene_file_names_its_scene_and_finds_its_meshes(tmp_path, cube, monkeypatch):
    (tmp_path / "sub").mkdir()
    monkeypatch.chdir(tmp_path / "sub")  # the mesh is beside the file, not the working folder
    (tmp_path / "pool.toml").write_text('[[obstacles]]\nname = "m"\ntype = "mesh"\nposition = [0, 0, 0]\nfile = "rock.stl"\n')
    s = Scene.from_toml(tmp_path / "pool.toml")
    assert s.name == "pool" and s.obstacle("m").spec["file"] == str(cube)
    (tmp_path / "named.toml").write_text('name = "the tank"\n')
    assert Scene.from_toml(tmp_path / "named.toml").name == "the tank"


# -- writing: the dict and the exact TOML text -------------------------------------------------


def test_to_dict_writes_fish_with_a_grasp_only_when_given_and_the_drop():
    s = Scene([Obstacle.point("p", (0, 0, 0))], name="t",
              fish=[Fish((0.3, 0.0, 0.1), yaw=0.5, name="a"), Fish((0.4, 0.0, 0.1), grasp=(0.41, 0.0, 0.1), name="b")], drop=(0, 1, 2))
    assert s.to_dict() == {
        "name": "t",
        "obstacles": [{"name": "p", "type": "point", "position": [0.0, 0.0, 0.0]}],
        "fish": [{"name": "a", "position": [0.3, 0.0, 0.1], "yaw": 0.5, "length": 0.12, "radius": 0.01},
                 {"name": "b", "position": [0.4, 0.0, 0.1], "yaw": 0.0, "length": 0.12, "radius": 0.01, "grasp": [0.41, 0.0, 0.1]}],
        "drop": {"position": [0.0, 1.0, 2.0]},
    }
    assert Scene(name="e").to_dict() == {"name": "e", "obstacles": []}


def test_to_toml_writes_each_obstacle_type_and_option_exactly(tmp_path, cube, cloud):
    s = Scene([
        Obstacle.point("pellet", (0, -0.02, 0.293)),
        Obstacle.sphere("fish", (0.25, 0, 0.1), 1),  # an integer stays an integer
        Obstacle.box("crate", (0.3, 0.2, 0.0), (0.1, 0.1, 0.05), rpy=(0.0, 0.0, 0.3)),
        Obstacle.cylinder("pipe", (-0.2, 0.25, 0.1), 0.02, 0.3),
        Obstacle.capsule("tether", (0.1, -0.3, 0.2), 0.01, 0.2, velocity=[0.0, 0.05, 0.0], until=3.0),
        Obstacle.floor(-0.25),
        Obstacle.from_dict({"name": "rock", "type": "mesh", "file": "rock.stl", "scale": 0.05, "position": [0.3, -0.3, -0.1]}, tmp_path),
        Obstacle.from_dict({"name": "cloud", "type": "pointcloud", "file": "cloud.npy", "resolution": 0.01}, tmp_path),
        Obstacle.sphere('say "hi" \\o', (0, 0, 0), 0.5),
    ], name="tank", fish=[Fish((0.3, 0.0, 0.1), name="cod"), Fish((0.4, 0.0, 0.1), grasp=(0.41, 0.0, 0.1), name="b")], drop=(0, 1, 2))
    s.to_toml(tmp_path / "out.toml")
    assert (tmp_path / "out.toml").read_text() == "\n".join([
        'name = "tank"', "",
        "[[obstacles]]", 'name = "pellet"', 'type = "point"', "position = [0.0, -0.02, 0.293]", "",
        "[[obstacles]]", 'name = "fish"', 'type = "sphere"', "position = [0.25, 0.0, 0.1]", "radius = 1", "",
        "[[obstacles]]", 'name = "crate"', 'type = "box"', "position = [0.3, 0.2, 0.0]", "size = [0.1, 0.1, 0.05]", "rpy = [0.0, 0.0, 0.3]", "",
        "[[obstacles]]", 'name = "pipe"', 'type = "cylinder"', "position = [-0.2, 0.25, 0.1]", "radius = 0.02", "length = 0.3", "",
        "[[obstacles]]", 'name = "tether"', 'type = "capsule"', "position = [0.1, -0.3, 0.2]", "radius = 0.01", "length = 0.2",
        "velocity = [0.0, 0.05, 0.0]", "until = 3.0", "",
        "[[obstacles]]", 'name = "floor"', 'type = "halfspace"', "normal = [0.0, 0.0, 1.0]", "offset = -0.25", "",
        "[[obstacles]]", 'name = "rock"', 'type = "mesh"', f'file = "{cube}"', "scale = 0.05", "position = [0.3, -0.3, -0.1]", "",
        "[[obstacles]]", 'name = "cloud"', 'type = "pointcloud"', f'file = "{cloud}"', "resolution = 0.01", "position = [0.0, 0.0, 0.0]", "",
        "[[obstacles]]", 'name = "say \\"hi\\" \\\\o"', 'type = "sphere"', "position = [0.0, 0.0, 0.0]", "radius = 0.5", "",
        "[[fish]]", 'name = "cod"', "position = [0.3, 0.0, 0.1]", "yaw = 0.0", "length = 0.12", "radius = 0.01", "",
        "[[fish]]", 'name = "b"', "position = [0.4, 0.0, 0.1]", "yaw = 0.0", "length = 0.12", "radius = 0.01", "grasp = [0.41, 0.0, 0.1]", "",
        "[drop]", "position = [0.0, 1.0, 2.0]", "",
    ])
    back = Scene.from_toml(tmp_path / "out.toml")
    assert back.names == s.names and back.obstacle('say "hi" \\o').kind == "sphere"
    assert [f.name for f in scene_fish(back)] == ["cod", "b"] and scene_fish(back)[1].grasp.tolist() == [0.41, 0.0, 0.1] and scene_fish(back)[0].grasp is None
    assert back.drop.tolist() == [0.0, 1.0, 2.0]


def test_to_toml_writes_numpy_values_and_an_empty_scene(tmp_path):
    o = Obstacle("n", "sphere", coal.Sphere(0.5), np.array([0.1, 0.2, 0.3]),
                 spec={"name": "n", "type": "sphere", "radius": np.float64(0.5), "rpy": np.array([0.0, 0.1, 0.5]),
                       "until": np.float32(0.1), "velocity": (np.int64(1), 0, 0)})
    Scene([o], name="np").to_toml(tmp_path / "np.toml")
    # every float exactly (repr of the double: a float32 0.1 is not written as "0.1"), integers as integers
    assert (tmp_path / "np.toml").read_text() == (
        'name = "np"\n\n[[obstacles]]\nname = "n"\ntype = "sphere"\nradius = 0.5\nrpy = [0.0, 0.1, 0.5]\n'
        'until = 0.10000000149011612\nvelocity = [1, 0, 0]\nposition = [0.1, 0.2, 0.3]\n')
    Scene(name="e").to_toml(tmp_path / "e.toml")
    assert (tmp_path / "e.toml").read_text() == 'name = "e"\n'
    assert Scene.from_toml(tmp_path / "e.toml").name == "e"


def test_every_type_is_covered_here():
    assert set(OBSTACLE_TYPES) == {"point", "sphere", "box", "cylinder", "capsule", "halfspace", "mesh", "pointcloud"}


def test_a_point_cloud_table_goes_to_the_cloud_reader_with_its_name_folder_and_pose(tmp_path, cloud):
    """The octree itself is pointcloud.py's (test_pointcloud.py); here: what the table hands it."""
    from alpha5_planner.scene.pointcloud import remove_arm_points
    from alpha5_planner.robot import load_robot

    table = {"name": "c", "type": "pointcloud", "file": "cloud.npy"}
    assert _obstacle_refused({**table, "resolution": 1.0}, tmp_path) == (
        "obstacle 'c': field 'resolution' must be between 0.001 and 0.5 m, got 1.0")
    # the arm's own points are removed where the table places the cloud: at the base, turned
    q = [0.1, 1.6, 2.2, 0.0]
    pts = np.array([[0.0, 0.0, 0.02], [0.0, 0.0, 0.04], [0.5, 0.5, 0.5], [0.6, 0.5, 0.5]])
    np.save(tmp_path / "mixed.npy", pts)
    o = Obstacle.from_dict({**table, "file": "mixed.npy", "resolution": 0.01, "q": q, "position": [0.0, 0.0, 0.01],
                            "rpy": [0.0, 0.0, math.pi / 2]}, tmp_path)
    R = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    kept, removed = remove_arm_points(load_robot(), q, pts @ R.T + [0.0, 0.0, 0.01])
    assert removed == 2 and (o.spec["_points_removed"], o.spec["_points"]) == (2, 2)
    far = Obstacle.from_dict({**table, "file": "mixed.npy", "resolution": 0.01, "q": q, "position": [3.0, 3.0, 3.0]}, tmp_path)
    assert (far.spec["_points_removed"], far.spec["_points"]) == (0, 4)


def test_repr_and_the_thesis_scene():
    from alpha5_planner.scene import thesis_scene

    assert repr(Scene([Obstacle.point("a", (0, 0, 0)), Obstacle.floor(0.0)], name="t")) == "Scene('t', obstacles=[a:point, floor:halfspace])"
    assert repr(Scene()) == "Scene('scene', obstacles=[])"
    s = thesis_scene()
    assert (s.name, s.names, s.obstacle("obstacle").kind) == ("thesis-4.4", ("obstacle",), "point")
    assert s.obstacle("obstacle").position.tolist() == [0.0, -0.02, 0.293]
    s = thesis_scene((0.1, 0.2, 0.3), name="pellet")
    assert s.names == ("pellet",) and s.pose("pellet")[0].tolist() == [0.1, 0.2, 0.3]
