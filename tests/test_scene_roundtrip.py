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
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from alpha5_planner.scene import OBSTACLE_TYPES, OPTIONAL_FIELDS, REQUIRED_FIELDS, Obstacle, Scene

CUBE_STL = "solid c\n" + "".join(
    f"facet normal 0 0 0\n outer loop\n  vertex {a}\n  vertex {b}\n  vertex {c}\n endloop\nendfacet\n"
    for a, b, c in [("0 0 0", "1 0 0", "1 1 0"), ("0 0 0", "1 1 0", "0 1 0"), ("0 0 1", "1 1 1", "1 0 1"),
                    ("0 0 0", "1 0 1", "1 0 0"), ("0 1 0", "1 1 0", "1 1 1"), ("1 0 0", "1 1 1", "1 1 0")]
) + "endsolid c\n"

finite = st.floats(-2.0, 2.0, allow_nan=False, allow_infinity=False, width=64)
positive = st.floats(1e-3, 1.0, allow_nan=False)
vec3 = st.lists(finite, min_size=3, max_size=3)
names = st.text(alphabet=st.characters(codec="ascii", exclude_characters="\x00\r\n\t\x7f", exclude_categories=("Cc",)),
                min_size=1, max_size=12)


@st.composite
def obstacle_table(draw, kind: str, name: str, mesh_file: str) -> dict:
    d: dict = {"name": name, "type": kind}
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
def scenes(draw, mesh_file: str):
    kinds = draw(st.lists(st.sampled_from(OBSTACLE_TYPES), min_size=1, max_size=7))
    kinds = list(dict.fromkeys(list(OBSTACLE_TYPES) + kinds)) if draw(st.booleans()) else kinds
    used = draw(st.lists(names, min_size=len(kinds), max_size=len(kinds), unique=True))
    return draw(st.text(alphabet="abcdefgh-_ ", min_size=1, max_size=10)), [
        draw(obstacle_table(k, n, mesh_file)) for k, n in zip(kinds, used)]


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
        return ("halfspace", *np.round([*np.asarray(g.n), g.d], 14).tolist())  # Coal renormalises: ulps
    g.computeLocalAABB()
    return ("mesh", g.num_vertices, *np.asarray(g.aabb_local.min_).tolist(), *np.asarray(g.aabb_local.max_).tolist())


def _assert_same(a: Obstacle, b: Obstacle) -> None:
    assert (a.name, a.kind) == (b.name, b.kind)
    if a.kind == "halfspace":  # the normal is normalised on every read: 1 ulp may move (noted in docs/testing.md)
        np.testing.assert_allclose(b.spec["normal"], a.spec["normal"], rtol=0, atol=4e-16)
        assert {**a.spec, "normal": None} == {**b.spec, "normal": None}
    else:
        assert a.spec == b.spec  # every field of the table, values included
    assert set(b.spec) <= {"name", "type", "position", *REQUIRED_FIELDS[b.kind], *OPTIONAL_FIELDS}
    np.testing.assert_array_equal(a.position, b.position)
    np.testing.assert_array_equal(a.rotation, b.rotation)
    np.testing.assert_array_equal(a.velocity, b.velocity)
    assert a.until == b.until
    assert _shape_params(a.geometry) == _shape_params(b.geometry)
    for t in (0.0, 0.7, 3.0, 150.0):  # the motion it describes, until included
        np.testing.assert_array_equal(a.position_at(t), b.position_at(t))
        np.testing.assert_array_equal(a.velocity_at(t), b.velocity_at(t))


@settings(max_examples=80, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_every_field_of_every_obstacle_type_survives_the_toml_round_trip(data):
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        (tmp / "rock.stl").write_text(CUBE_STL)
        scene_name, tables = data.draw(scenes(str(tmp / "rock.stl")))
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
