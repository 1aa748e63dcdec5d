"""Scene serialisation: every field of every obstacle type survives ``to_toml`` -> ``from_toml``.

Property-based (hypothesis): random scenes of every type with every optional field, written and
read back, compared field by field: the table the obstacle was built from, and what it *means*
(shape dimensions, pose, motion, ``until``), so that neither a field dropped on writing nor one
misread on reading can pass.
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import coal
import pytest
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from alpha5_planner.scene import KIND_OPTIONAL_FIELDS, OBSTACLE_TYPES, OPTIONAL_FIELDS, REQUIRED_FIELDS, Obstacle, Scene

CUBE_STL = "solid c\n" + "".join(
    f"facet normal 0 0 0\n outer loop\n  vertex {a}\n  vertex {b}\n  vertex {c}\n endloop\nendfacet\n"
    for a, b, c in [("0 0 0", "1 0 0", "1 1 0"), ("0 0 0", "1 1 0", "0 1 0"), ("0 0 1", "1 1 1", "1 0 1"),
                    ("0 0 0", "1 0 1", "1 0 0"), ("0 1 0", "1 1 0", "1 1 1"), ("1 0 0", "1 1 1", "1 1 0")]
) + "endsolid c\n"

#: A small sensed cloud (a 3 x 3 x 2 grid of points 2 cm apart) for ``type = "pointcloud"``.
CLOUD = np.array([[x, y, z] for x in (0.0, 0.02, 0.04) for y in (0.0, 0.02, 0.04) for z in (0.0, 0.02)])

finite = st.floats(-2.0, 2.0, allow_nan=False, allow_infinity=False, width=64)
positive = st.floats(1e-3, 1.0, allow_nan=False)
vec3 = st.lists(finite, min_size=3, max_size=3)
names = st.text(alphabet=st.characters(codec="ascii", exclude_characters="\x00\r\n\t\x7f", exclude_categories=("Cc",)),
                min_size=1, max_size=12)


@st.composite
def obstacle_table(draw, kind: str, name: str, mesh_file: str, cloud_file: str) -> dict:
    d: dict = {"name": name, "type": kind}
    if kind == "pointcloud":  # a sensed cloud: where it is (no velocity), pose optional
        d["file"] = cloud_file
        d["resolution"] = draw(st.floats(0.005, 0.05, allow_nan=False))
        if draw(st.booleans()):
            d["position"] = draw(vec3)
        if draw(st.booleans()):
            d["rpy"] = draw(vec3)
        return d
    if kind != "halfspace":
        d["position"] = draw(vec3)
    if kind in ("sphere", "cylinder", "capsule"):
        d["radius"] = draw(positive)
    if kind in ("cylinder", "capsule"):
        d["length"] = draw(positive)
    if kind == "box":
        d["size"] = draw(st.lists(positive, min_size=3, max_size=3))
    if kind == "halfspace":
        d["normal"] = draw(vec3.filter(lambda v: np.linalg.norm(v) > 1e-3))
        d["offset"] = draw(finite)
    if kind == "mesh":
        d["file"] = mesh_file
        if draw(st.booleans()):
            d["scale"] = draw(positive)
    if kind != "halfspace":  # optional fields: each present or absent
        if draw(st.booleans()):
            d["rpy"] = draw(vec3)
        if draw(st.booleans()):
            d["velocity"] = draw(vec3)
            if draw(st.booleans()):
                d["until"] = draw(st.floats(0.0, 100.0, allow_nan=False))
    return d


@st.composite
def scenes(draw, mesh_file: str, cloud_file: str):
    kinds = draw(st.lists(st.sampled_from(OBSTACLE_TYPES), min_size=1, max_size=7))
    kinds = list(dict.fromkeys(list(OBSTACLE_TYPES) + kinds)) if draw(st.booleans()) else kinds
    used = draw(st.lists(names, min_size=len(kinds), max_size=len(kinds), unique=True))
    return draw(st.text(alphabet="abcdefgh-_ ", min_size=1, max_size=10)), [
        draw(obstacle_table(k, n, mesh_file, cloud_file)) for k, n in zip(kinds, used)]


def _shape_params(g) -> tuple:
    if isinstance(g, coal.Sphere):
        return ("sphere", g.radius)
    if isinstance(g, coal.Box):
        return ("box", *np.asarray(g.halfSide).tolist())
    if isinstance(g, coal.Cylinder):
        return ("cylinder", g.radius, g.halfLength)
    if isinstance(g, coal.Capsule):
        return ("capsule", g.radius, g.halfLength)
    if isinstance(g, coal.Halfspace):
        return ("halfspace", *np.asarray(g.n).tolist(), g.d)
    if isinstance(g, coal.OcTree):
        return ("octree", g.getResolution(), len(g.toBoxes()))
    g.computeLocalAABB()
    return ("mesh", g.num_vertices, *np.asarray(g.aabb_local.min_).tolist(), *np.asarray(g.aabb_local.max_).tolist())


def _table(o: Obstacle) -> dict:
    """The obstacle's table: its fields ("_..." keys are load-time notes, never written), with the
    position it stands at (a point cloud's table may leave it out: then it stands at the origin)."""
    d = {k: v for k, v in o.spec.items() if not k.startswith("_")}
    if o.kind == "pointcloud":
        d["position"] = [float(v) for v in d.get("position", o.position)]
    return d


def _assert_same(a: Obstacle, b: Obstacle) -> None:
    assert (a.name, a.kind) == (b.name, b.kind)
    if a.kind == "halfspace":  # the normal is normalised on every read: 1 ulp may move (noted in docs/testing.md)
        np.testing.assert_allclose(b.spec["normal"], a.spec["normal"], rtol=0, atol=4e-16)
        assert {**a.spec, "normal": None} == {**b.spec, "normal": None}
    else:  # every field of the table, values included ("_..." keys are load-time notes, never written)
        assert _table(a) == _table(b)
    assert set(_table(b)) <= {"name", "type", "position", *REQUIRED_FIELDS[b.kind], *OPTIONAL_FIELDS,
                              *KIND_OPTIONAL_FIELDS.get(b.kind, ())}
    np.testing.assert_array_equal(a.position, b.position)
    np.testing.assert_array_equal(a.rotation, b.rotation)
    np.testing.assert_array_equal(a.velocity, b.velocity)
    assert a.until == b.until
    pa, pb = _shape_params(a.geometry), _shape_params(b.geometry)
    assert pa[0] == pb[0] and len(pa) == len(pb)
    np.testing.assert_allclose(pa[1:], pb[1:], rtol=1e-14, atol=1e-15)  # Coal renormalises a half-space: ulps
    for t in (0.0, 0.7, 3.0, 150.0):  # the motion it describes, until included
        np.testing.assert_array_equal(a.position_at(t), b.position_at(t))
        np.testing.assert_array_equal(a.velocity_at(t), b.velocity_at(t))


@settings(max_examples=80, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_every_field_of_every_obstacle_type_survives_the_toml_round_trip(data):
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "rock.stl").write_text(CUBE_STL)
        np.save(tmp / "cloud.npy", CLOUD)
        scene_name, tables = data.draw(scenes(str(tmp / "rock.stl"), str(tmp / "cloud.npy")))
        original = Scene.from_dict({"name": scene_name, "obstacles": tables}, base_dir=tmp)
        # what was asked for is what was built
        for o, d in zip(original, tables):
            assert o.until == d.get("until")
            np.testing.assert_array_equal(o.velocity, d.get("velocity", [0.0, 0.0, 0.0]))
            if "position" in d:
                np.testing.assert_array_equal(o.position, d["position"])
        path = tmp / "out.toml"
        original.to_toml(path)
        back = Scene.from_toml(path)
        assert back.name == original.name
        assert back.names == original.names
        for a, b in zip(original, back):
            _assert_same(a, b)
        again = tmp / "again.toml"  # a second trip changes nothing either (but that ulp of a normal)
        back.to_toml(again)
        if "halfspace" not in [o.kind for o in back]:
            assert again.read_text() == path.read_text()


def test_until_stops_a_moving_obstacle_after_the_round_trip(tmp_path):
    """The one the issue found lost: a capsule moving at 5 cm/s for 3 s, then at rest."""
    s = Scene([Obstacle.capsule("tether", (0.1, -0.3, 0.2), 0.01, 0.2, velocity=[0.0, 0.05, 0.0], until=3.0)])
    s.to_toml(tmp_path / "s.toml")
    o = Scene.from_toml(tmp_path / "s.toml").obstacle("tether")
    assert o.until == 3.0
    np.testing.assert_allclose(o.position_at(10.0), [0.1, -0.3 + 0.15, 0.2])
    assert np.all(o.velocity_at(3.5) == 0) and o.velocity_at(2.0)[1] == 0.05
    assert math.isclose(o.position_at(1.0)[1], -0.25)


# -- what a table means, against closed forms (the round trip alone compares the code with itself) --


def _rot(axis: int, a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    R = np.eye(3)
    R[i, i], R[i, j], R[j, i], R[j, j] = c, -s, s, c
    return R


@settings(max_examples=60, deadline=None, derandomize=True)
@given(rpy=vec3)
def test_rpy_is_rz_ry_rx_like_urdf(rpy):
    import pinocchio as pin

    from alpha5_planner.scene import rpy_matrix

    R = rpy_matrix(rpy)
    np.testing.assert_allclose(R, _rot(2, rpy[2]) @ _rot(1, rpy[1]) @ _rot(0, rpy[0]), atol=1e-12)
    np.testing.assert_allclose(R, pin.rpy.rpyToMatrix(*rpy), atol=1e-12)  # and Pinocchio agrees


@settings(max_examples=60, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_each_table_builds_the_shape_pose_and_motion_it_describes(data):
    with tempfile.TemporaryDirectory() as tmp:
        (Path(tmp) / "rock.stl").write_text(CUBE_STL)
        np.save(Path(tmp) / "cloud.npy", CLOUD)
        kind = data.draw(st.sampled_from(OBSTACLE_TYPES))
        d = data.draw(obstacle_table(kind, "o", str(Path(tmp) / "rock.stl"), str(Path(tmp) / "cloud.npy")))
        o = Obstacle.from_dict(d)
        rpy = d.get("rpy", [0.0, 0.0, 0.0])
        np.testing.assert_allclose(o.rotation, _rot(2, rpy[2]) @ _rot(1, rpy[1]) @ _rot(0, rpy[0]), atol=1e-12)
        np.testing.assert_array_equal(o.position, d.get("position", [0.0, 0.0, 0.0]))
        g = o.geometry
        if kind == "point":
            assert isinstance(g, coal.Sphere) and g.radius == 0.0
        elif kind == "sphere":
            assert isinstance(g, coal.Sphere) and g.radius == d["radius"]
        elif kind == "box":
            assert isinstance(g, coal.Box)
            np.testing.assert_allclose(np.asarray(g.halfSide), np.asarray(d["size"]) / 2, rtol=1e-15)
        elif kind in ("cylinder", "capsule"):
            assert isinstance(g, coal.Cylinder if kind == "cylinder" else coal.Capsule)
            assert g.radius == d["radius"] and g.halfLength == pytest.approx(d["length"] / 2, rel=1e-15)
        elif kind == "pointcloud":  # an octree of the file's points at the table's resolution
            assert isinstance(g, coal.OcTree) and g.getResolution() == pytest.approx(d["resolution"], rel=1e-12)
            assert len(g.toBoxes()) > 0
        elif kind == "halfspace":
            n = np.asarray(d["normal"]) / np.linalg.norm(d["normal"])
            np.testing.assert_allclose(np.asarray(g.n), n, atol=1e-12)
            assert g.d == pytest.approx(d["offset"], abs=1e-12) and np.all(o.position == 0)
        else:  # the STL is the unit cube: its box scales with the file's unit
            g.computeLocalAABB()
            s = d.get("scale", 1.0)
            np.testing.assert_allclose(np.asarray(g.aabb_local.min_), [0, 0, 0], atol=1e-12)
            np.testing.assert_allclose(np.asarray(g.aabb_local.max_), [s, s, s], rtol=1e-6)
        v = np.asarray(d.get("velocity", [0.0, 0.0, 0.0]))
        until = d.get("until")
        for t in (0.0, 0.3, 0.9, 2.5, 40.0, 150.0):
            moved = min(t, until) if until is not None else t
            np.testing.assert_allclose(o.position_at(t), np.asarray(o.position) + moved * v, rtol=1e-12, atol=1e-12)
            vt = o.velocity_at(t)
            assert vt.shape == (3,)
            np.testing.assert_array_equal(vt, np.zeros(3) if until is not None and t >= until else v)  # at rest from until on


def test_integer_values_and_defaults_survive_the_round_trip(tmp_path):
    s = Scene.from_dict({"obstacles": [{"name": "b", "type": "sphere", "position": [0, 0, 1], "radius": 1}]}, name="ints")
    assert s.name == "ints" and s.to_dict() == {"name": "ints", "obstacles": [
        {"name": "b", "type": "sphere", "position": [0.0, 0.0, 1.0], "radius": 1}]}
    s.to_toml(tmp_path / "ints.toml")
    back = Scene.from_toml(tmp_path / "ints.toml")
    assert back.name == "ints" and back.obstacle("b").geometry.radius == 1.0
    (tmp_path / "noname.toml").write_text('[[obstacles]]\nname = "p"\ntype = "point"\nposition = [0.0, 0.0, 0.0]\n')
    assert Scene.from_toml(tmp_path / "noname.toml").name == "noname"  # the file's stem
    assert len(Scene.from_dict({"name": "empty"})) == 0  # no [[obstacles]]: an empty scene
    (tmp_path / "rock.stl").write_text(CUBE_STL)  # the unit cube: 1 file unit = 1 m unless scaled
    for extra, side in (({}, 1.0), ({"scale": 0.001}, 0.001)):
        g = Obstacle.from_dict({"name": "m", "type": "mesh", "file": str(tmp_path / "rock.stl"),
                                "position": [0, 0, 0], **extra}).geometry
        g.computeLocalAABB()
        np.testing.assert_allclose(np.asarray(g.aabb_local.max_), [side] * 3, rtol=1e-6)


@pytest.mark.parametrize("table, field_named", [
    ({"type": "sphere", "position": [0, 0, 0], "radius": 0.0}, "radius"),
    ({"type": "cylinder", "position": [0, 0, 0], "radius": 0.1, "length": 0.0}, "length"),
    ({"type": "capsule", "position": [0, 0, 0], "radius": -0.1, "length": 0.2}, "radius"),
    ({"type": "box", "position": [0, 0, 0], "size": [0.1, 0.0, 0.1]}, "size"),
    ({"type": "sphere", "position": [0, 0, 0], "radius": 0.1, "velocity": [0, 0, 1], "until": -1.0}, "until"),
    ({"type": "sphere", "position": [0, 0, 0], "radius": 0.1, "velocity": [0, 0, 1], "until": math.inf}, "until"),
    ({"type": "sphere", "position": [0, 0, 0], "radius": 0.1, "rpy": [0, 0]}, "rpy"),
    ({"type": "sphere", "position": [0, 0, 0], "radius": 0.1, "velocity": "fast"}, "velocity"),
    ({"type": "halfspace", "normal": [0, 0, 1], "offset": "low"}, "offset"),
    ({"type": "halfspace", "normal": [0, 0, 1]}, "offset"),
    ({"type": "cylinder", "position": [0, 0, 0], "radius": 0.1}, "length"),
    ({"type": "sphere", "radius": 0.1}, "position"),
    ({"type": "sphere", "position": [0, 0, 0], "radius": 0.1, "colour": "red"}, "colour"),
])
def test_a_bad_table_is_refused_naming_the_field(table, field_named):
    from alpha5_planner.exceptions import SceneError

    with pytest.raises(SceneError, match=f"obstacle 'o'.*{field_named}"):
        Obstacle.from_dict({"name": "o", **table})


def test_scene_tables_that_are_not_scenes_are_refused_with_what_is_allowed(tmp_path):
    from alpha5_planner.exceptions import SceneError

    with pytest.raises(SceneError) as e:
        Scene.from_dict([{"name": "x"}])
    assert str(e.value) == "a scene must be a table with an [[obstacles]] array"
    with pytest.raises(SceneError) as e:
        Scene.from_dict({"name": "s", "obstacle": [], "zeta": 1}, name="s")
    assert str(e.value) == "scene 's': unknown top-level key 'obstacle'; allowed: 'name', 'obstacles', 'fish', 'drop', 'vehicle'"
    with pytest.raises(SceneError) as e:
        Scene.from_dict({"obstacles": {"name": "x"}}, name="s")
    assert "scene 's': 'obstacles' must be an array of tables" in str(e.value)
    with pytest.raises(SceneError, match=f"scene file '{tmp_path / 'none.toml'}' does not exist"):
        Scene.from_toml(tmp_path / "none.toml")
    (tmp_path / "bad.toml").write_text("[[obstacles]\n")
    with pytest.raises(SceneError, match=f"scene file '{tmp_path / 'bad.toml'}' is not valid TOML"):
        Scene.from_toml(tmp_path / "bad.toml")


def test_an_obstacle_is_at_rest_from_its_until_on():
    o = Obstacle.sphere("s", (0.0, 0.0, 0.0), 0.01, velocity=[0.1, 0.0, 0.0], until=2.0)
    assert o.velocity_at(1.999)[0] == 0.1
    assert np.all(o.velocity_at(2.0) == 0.0) and np.all(o.velocity_at(5.0) == 0.0)
    np.testing.assert_allclose(o.position_at(2.0), [0.2, 0.0, 0.0])
    np.testing.assert_allclose(o.position_at(7.0), [0.2, 0.0, 0.0])
    np.testing.assert_allclose(o.position_at(-1.0), [0.0, 0.0, 0.0])  # before t = 0: where it starts
