"""NaN from the geometry library never reaches a controller: Coal gives a finite distance but NaN
witness points when a sphere's centre lies exactly on a box face (the jaws are boxes); the
collision model replaces them by defined ones, and the reactive filter answers finitely."""

from __future__ import annotations

import numpy as np
import pytest

from alpha5_planner.collision import CollisionModel
from alpha5_planner.scene import Obstacle, Scene

Q = np.radians([5.0, 90.0, 125.0, 0.0])


def _on_jaw_face(robot, axis=0, sign=1.0, radius=0.02):
    """A sphere centred exactly on a face of jaw_fixed at Q: Coal's witness points are NaN there."""
    cm = CollisionModel(robot, Scene())
    cm.update(Q)
    k = [g.name for g in cm.geom_model.geometryObjects].index("jaw_fixed")
    M, box = cm.geom_data.oMg[k], cm.geom_model.geometryObjects[k].geometry
    local = np.zeros(3)
    local[axis] = sign * float(np.asarray(box.halfSide)[axis])
    normal = M.rotation[:, axis] * sign
    return Scene([Obstacle.sphere("ball", M.act(local), radius)]), np.asarray(M.act(local)), normal


@pytest.mark.parametrize("axis,sign", [(0, 1.0), (0, -1.0), (2, 1.0)])
def test_witness_points_are_defined_where_coal_gives_nan(robot, axis, sign):
    scene, centre, normal = _on_jaw_face(robot, axis, sign)
    D = CollisionModel(robot, scene, self_collision=False).distances(Q)
    assert np.all(np.isfinite(D.distance)) and np.all(np.isfinite(D.point_arm)) and np.all(np.isfinite(D.point_other))
    k = [i for i, p in enumerate(D.pairs) if p.arm_name == "jaw_fixed"][0]
    assert D.distance[k] == pytest.approx(-0.02, abs=1e-6)  # the sphere's radius deep
    # the witness on the jaw at the sphere's centre, the sphere's deepest point one radius inside the face
    assert np.linalg.norm(D.point_arm[k] - centre) < 1e-5
    assert np.linalg.norm(D.point_other[k] - (centre - 0.02 * normal)) < 1e-5


def test_the_reactive_filter_answers_finitely_with_a_sphere_centred_on_a_jaw_face(robot):
    # was: ValueError from scipy.optimize.nnls ("array must not contain infs or NaNs")
    from alpha5_planner.reactive import ReactiveController

    scene, _, _ = _on_jaw_face(robot)
    ctl = ReactiveController(robot, scene, np.radians([35.0, 110.0, 100.0, 40.0]))
    try:
        c, clearance = ctl.constraints(Q)
        assert np.all(np.isfinite(c.G)) and np.all(np.isfinite(c.h))
        qd_des, _ = ctl.desired(Q)  # the potential field reads Coal's witness points and normal too
        assert np.all(np.isfinite(qd_des))
        cmd = ctl.step(0.0, Q)
    finally:
        ctl.close()
    assert np.all(np.isfinite(cmd.qd)) and np.isfinite(clearance)
