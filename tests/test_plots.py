"""The plan figures draw what happened: FK traces of the densified path, obstacles at their real
shape and size, half-spaces as panels inside the view, equal axes around the arm."""

from __future__ import annotations

import numpy as np
import pytest

from alpha5_planner import plots
from alpha5_planner.kinematics import Kinematics
from alpha5_planner.planning import plan
from alpha5_planner.scene import Obstacle, Scene


def test_traces_follow_the_arc_not_the_chord(robot):
    q0, q1 = np.radians([5, 90, 125, 0]), np.radians([5, 195, 66, 0])
    ee = plots.dense_traces(robot, [q0, q1], ("ee",))["ee"]
    kin = Kinematics(robot)
    a, b = kin.update(q0).frame_position("ee"), kin.update(q1).frame_position("ee")
    np.testing.assert_allclose(ee[0], a, atol=1e-12)
    np.testing.assert_allclose(ee[-1], b, atol=1e-12)
    assert np.linalg.norm(np.diff(ee, axis=0), axis=1).max() <= plots.TRACE_RESOLUTION + 1e-9  # dense
    # the true arc strays from the straight line between the waypoints by far more than a pixel
    u = (b - a) / np.linalg.norm(b - a)
    off = np.linalg.norm((ee - a) - np.outer((ee - a) @ u, u), axis=1)
    assert off.max() > 0.1
    mid = kin.update((q0 + q1) / 2).frame_position("ee")
    assert np.min(np.linalg.norm(ee - mid, axis=1)) < 1e-3  # FK of the path's own midpoint is on the trace


def test_obstacle_shapes_have_their_real_size():
    X, Y, Z = plots._transform(*plots._sphere_mesh(0.03), np.array([0.1, 0.2, 0.3]), np.eye(3))
    r = np.sqrt((X - 0.1) ** 2 + (Y - 0.2) ** 2 + (Z - 0.3) ** 2)
    np.testing.assert_allclose(r, 0.03, atol=1e-12)
    faces = plots._box_faces((0.1, 0.2, 0.4), np.zeros(3), np.eye(3))
    pts = np.vstack(faces)
    np.testing.assert_allclose(pts.max(axis=0) - pts.min(axis=0), (0.1, 0.2, 0.4))
    X, Y, Z = plots._capsule_or_cylinder(0.02, 0.1, capsule=True)
    assert Z.max() == pytest.approx(0.12) and np.hypot(X, Y).max() == pytest.approx(0.02)
    lim = [(-0.5, 0.5)] * 3
    X, Y, Z = plots._halfspace_panel((-1.0, 0.0, 0.0), -0.35, lim)  # the wall x = 0.35
    np.testing.assert_allclose(X[np.isfinite(X)], 0.35)
    assert np.nanmin(Y) == -0.5 and np.nanmax(Z) == 0.5  # bounded by the view


def test_plot_plan_names_every_obstacle_and_keeps_walls_in_view(robot, tmp_path):
    scene = Scene([Obstacle.sphere("fish", (-0.2, -0.12, 0.2), 0.03), Obstacle.floor(-0.12),
                   Obstacle.halfspace("wall_x", (-1, 0, 0), -0.35)], name="tank")
    lim = plots._limits(np.array([[0.0, 0.0, 0.3]]), scene)
    assert lim[0][1] >= 0.35 and lim[2][0] <= -0.12  # the floor and the wall are inside the view
    assert all(hi - lo == pytest.approx(lim[0][1] - lim[0][0]) for lo, hi in lim)  # equal axes
    plt = plots.pyplot()
    fig = plt.figure()
    ax = fig.add_subplot(projection="3d")
    labels = [h.get_label() for h in plots.draw_scene(ax, scene, lim)]
    plt.close(fig)
    assert labels == ["sphere 'fish'", "halfspace 'floor' (solid beyond)", "halfspace 'wall_x' (solid beyond)"]
    r = plan(robot, scene, np.radians([5, 90, 125, 0]), np.radians([35, 110, 100, 40]), seed=0)
    out = plots.plot_plan(robot, r, scene, tmp_path / "p.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    s, d_obs, d_self = plots.clearance_profile(robot, scene, r.path)
    assert np.nanmin(d_obs) == pytest.approx(r.obstacle_clearance, abs=2e-3)
    assert np.nanmin(d_self) == pytest.approx(r.self_clearance, abs=2e-3)
