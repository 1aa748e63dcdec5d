"""The generated URDF: regenerates identically, loads in Pinocchio and yourdfpy, matches the table."""

from __future__ import annotations

import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from alpha5_planner import params as P
from alpha5_planner.robot import urdf_path
from alpha5_planner.urdf import link_shapes, urdf_text

ROOT = Path(__file__).resolve().parents[1]


def test_committed_urdf_matches_the_table():
    assert (ROOT / "urdf" / "alpha5.urdf").read_text() == urdf_text(), "run scripts/generate_urdf.py"


def test_generate_script_check_mode(tmp_path):
    out = tmp_path / "a.urdf"
    gen = [sys.executable, str(ROOT / "scripts" / "generate_urdf.py"), "--out", str(out)]
    assert subprocess.run(gen + ["--check"], capture_output=True).returncode == 1  # missing
    subprocess.run(gen, check=True, capture_output=True)
    assert subprocess.run(gen + ["--check"], capture_output=True).returncode == 0
    out.write_text(out.read_text().replace("0.0462", "0.0463"))
    assert subprocess.run(gen + ["--check"], capture_output=True).returncode == 1


def test_pinocchio_model_joints_limits_speeds(robot):
    m = robot.model
    assert m.nq == 4 and tuple(m.names[1:]) == P.JOINT_NAMES
    np.testing.assert_allclose(m.lowerPositionLimit, P.Q_MIN)
    np.testing.assert_allclose(m.upperPositionLimit, P.Q_MAX)
    np.testing.assert_allclose(m.velocityLimit, P.V_MAX)
    np.testing.assert_allclose(np.degrees(P.Q_MAX), [350, 200, 200, 330])
    full = robot.full_model
    assert full.nq == 5 and full.names[5] == "jaws"
    assert full.upperPositionLimit[4] == pytest.approx(0.022)
    for frame in ("ee", "jaw_tip", "dh1", "dh2", "dh3", "dh4"):
        assert m.existFrame(frame)


def test_inertias_are_the_datasheet(robot):
    full = robot.full_model
    for body, inertia in zip(("turret_link", "upper_arm_link", "elbow_link", "wrist_link"), P.LINK_INERTIA[1:]):
        joint = full.frames[full.getFrameId(body)].parentJoint
        assert full.inertias[joint].mass == pytest.approx(inertia.mass)
        np.testing.assert_allclose(full.inertias[joint].lever, inertia.com)
    assert P.LINK_INERTIA[2].com == pytest.approx((0.073, 0.0, 0.0))
    assert P.LINK_INERTIA[4].inertia[0] == pytest.approx(3709e-6)


def test_yourdfpy_loads_the_same_geometry():
    import yourdfpy  # a dependency: missing, the test fails
    u = yourdfpy.URDF.load(str(urdf_path()), build_scene_graph=True, load_meshes=False)
    assert u.actuated_joint_names == [*P.JOINT_NAMES, "jaws"]
    q = np.radians([40.0, 120.0, 70.0, 30.0])
    u.update_cfg(np.r_[q, 0.0])
    T = u.get_transform("ee", "base_link")
    np.testing.assert_allclose(T, P.dh_frames(q)[5], atol=1e-9)
    names = {c.name for link in u.robot.links for c in link.collisions}
    assert names == {s.name for s in link_shapes()}


def test_geometry_follows_the_real_arm_not_dh_chords():
    shapes = {s.name: s for s in link_shapes()}
    assert shapes["mount_tube"].size == pytest.approx((0.02, 0.15))
    np.testing.assert_allclose(shapes["mount_tube"].placement[:3, 3], [-0.075, 0, 0], atol=1e-12)
    # the L: long leg ends at the corner 145.3 mm from the shoulder, short leg 40 mm to the elbow
    long_leg, short_leg = shapes["upper_arm_long"], shapes["upper_arm_short"]
    corner = long_leg.placement[:3, 3] + long_leg.placement[:3, 2] * long_leg.size[1] / 2
    assert np.linalg.norm(corner) == pytest.approx(0.1453, abs=1e-5)  # the datasheet rounds a1
    assert short_leg.size[1] == pytest.approx(0.040)
    elbow = short_leg.placement[:3, 3] + short_leg.placement[:3, 2] * short_leg.size[1] / 2
    np.testing.assert_allclose(elbow, [P.DH_TABLE[1].a, 0, 0], atol=1e-12)
    assert all(s.size[0] == pytest.approx(P.LINK_RADIUS) for s in shapes.values() if s.kind == "cylinder")


def test_urdf_ships_inside_the_wheel(tmp_path):
    """A built wheel carries alpha5_planner/urdf/alpha5.urdf and the benchmark's scenes, identical to the committed files."""
    import hatchling  # noqa: F401  (the dev extra installs it: missing, the test fails)
    r = subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-w", str(tmp_path), str(ROOT)],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr[-2000:]
    (wheel,) = tmp_path.glob("alpha5_planner-*.whl")
    with zipfile.ZipFile(wheel) as z:
        assert z.read("alpha5_planner/urdf/alpha5.urdf").decode() == urdf_text()
        assert z.read("alpha5_planner/urdf/alpha5.srdf") == (ROOT / "urdf" / "alpha5.srdf").read_bytes()
        # the benchmark's package data: its scenes and fixed queries, byte for byte
        data = ROOT / "alpha5_planner" / "benchmark" / "scenes"
        for name in ("free.toml", "tank_corner.toml", "clutter.toml", "queries.json"):
            assert z.read(f"alpha5_planner/benchmark/scenes/{name}") == (data / name).read_bytes()
