"""Kinematics against the datasheet: FK, joint axes, analytic and numerical IK, Jacobians."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from alpha5_planner.exceptions import ConfigurationError, FrameNotFoundError, IKError
from alpha5_planner.kinematics import Kinematics, datasheet_ik, solve_ik


def numpy_dh(q):
    """An independent implementation of the datasheet table (written out, not params.dh_frames)."""
    ta = np.arctan(145.3 / 40.0)
    rows = [(46.2, q[0] + np.pi, 20, np.pi / 2), (0, q[1] - ta, 150.71, np.pi), (0, q[2] - ta, 20, -np.pi / 2),
            (-180, q[3] + np.pi / 2, 0, np.pi / 2), (0, -np.pi / 2, 0, 0)]
    T = np.eye(4)
    out = [T]
    for d, th, a, al in rows:
        A = np.array([[np.cos(th), -np.sin(th) * np.cos(al), np.sin(th) * np.sin(al), a / 1e3 * np.cos(th)],
                      [np.sin(th), np.cos(th) * np.cos(al), -np.cos(th) * np.sin(al), a / 1e3 * np.sin(th)],
                      [0, np.sin(al), np.cos(al), d / 1e3], [0, 0, 0, 1]])
        T = T @ A
        out.append(T)
    return out


def test_fk_matches_datasheet_dh(robot, rng):
    kin = Kinematics(robot)
    for q in robot.random_q(rng, 200):
        kin.update(q)
        F = numpy_dh(q)
        np.testing.assert_allclose(kin.frame_pose("ee").homogeneous, F[5], atol=1e-9)
        for i in range(1, 5):
            np.testing.assert_allclose(kin.frame_pose(f"dh{i}").homogeneous, F[i], atol=1e-9)


def test_joint_axes_lie_on_dh_z_axes(robot, rng):
    kin = Kinematics(robot)
    for q in robot.random_q(rng, 50):
        kin.update(q)
        F = numpy_dh(q)
        for j in range(4):
            M = kin.joint_placement(j + 1)
            z_dh, o_dh = F[j][:3, 2], F[j][:3, 3]
            np.testing.assert_allclose(M.rotation[:, 2], z_dh, atol=1e-9)  # same direction
            r = M.translation - o_dh
            np.testing.assert_allclose(r - (r @ z_dh) * z_dh, 0.0, atol=1e-9)  # origin on the DH z line


@pytest.mark.parametrize("branch", ["under-arm", "over-arm"])
def test_datasheet_ik_round_trips(robot, rng, branch):
    kin = Kinematics(robot)
    hits = 0
    for q in robot.random_q(rng, 300):
        p = kin.update(q).frame_position("ee")
        sols = {s.branch: s for s in datasheet_ik(p, wrist=q[3], all_solutions=True)}
        if branch not in sols:
            continue
        hits += 1
        # 1.3 um: the datasheet rounds a1 = hypot(145.3, 40) = 150.7053 to 150.71
        np.testing.assert_allclose(kin.update(sols[branch].q).frame_position("ee"), p, atol=5e-6)
    assert hits > 100


def test_datasheet_ik_inside_limits_and_unreachable(robot):
    p = Kinematics(robot).update(np.radians([200, 120, 80, 10])).frame_position("ee")
    sols = datasheet_ik(p, wrist=0.1)
    assert sols and all(robot.within_limits(s.q) for s in sols)
    with pytest.raises(IKError, match="no datasheet IK solution"):
        datasheet_ik([1.0, 0.0, 0.0])


def test_numerical_ik_position_and_pose(robot, rng):
    kin = Kinematics(robot)
    for q in robot.random_q(rng, 5):
        target = kin.update(q).frame_pose("jaw_tip")
        res = solve_ik(robot, target.translation, frame="jaw_tip", rng=rng)
        assert res.success and robot.within_limits(res.q)
        np.testing.assert_allclose(kin.update(res.q).frame_position("jaw_tip"), target.translation, atol=1e-6)
        res = solve_ik(robot, target, frame="jaw_tip", rng=rng)
        assert res.success and robot.within_limits(res.q)
        np.testing.assert_allclose(kin.update(res.q).frame_pose("jaw_tip").homogeneous, target.homogeneous, atol=1e-5)
    assert not solve_ik(robot, np.array([0.9, 0.0, 0.0]), restarts=2).success


def _fd_frame_jacobian(kin, q, frame, eps=1e-6):
    J = np.zeros((6, 4))
    M0 = kin.update(q).frame_pose(frame)
    for i in range(4):
        dq = np.zeros(4)
        dq[i] = eps
        Mp = kin.update(q + dq).frame_pose(frame)
        Mm = kin.update(q - dq).frame_pose(frame)
        J[:3, i] = (Mp.translation - Mm.translation) / (2 * eps)
        J[3:, i] = pin.log3(Mp.rotation @ Mm.rotation.T) / (2 * eps)
    kin.update(q)
    return J, M0


@pytest.mark.parametrize("frame", ["dh1", "dh2", "dh3", "dh4", "ee", "jaw_tip"])
def test_frame_jacobians_match_finite_differences(robot, rng, frame):
    kin = Kinematics(robot)
    for q in robot.random_q(rng, 10):
        J_fd, _ = _fd_frame_jacobian(kin, q, frame)
        np.testing.assert_allclose(kin.frame_jacobian(frame), J_fd, atol=1e-7)


def test_point_jacobian_matches_finite_differences(robot, rng):
    kin = Kinematics(robot)
    eps = 1e-6
    for q in robot.random_q(rng, 20):
        joint = int(rng.integers(1, 5))
        kin.update(q)
        M = kin.joint_placement(joint)
        local = rng.uniform(-0.2, 0.2, 3)  # a point fixed on that body
        p = M.act(local)
        J = kin.point_jacobian(joint, p)
        J_fd = np.zeros((3, 4))
        for i in range(4):
            dq = np.zeros(4)
            dq[i] = eps
            pp = kin.update(q + dq).joint_placement(joint).act(local)
            pm = kin.update(q - dq).joint_placement(joint).act(local)
            J_fd[:, i] = (pp - pm) / (2 * eps)
        np.testing.assert_allclose(J, J_fd, atol=1e-7)
        assert np.all(J[:, joint:] == 0)  # joints after the body do not move it


def test_bad_configurations_raise_clearly(robot):
    kin = Kinematics(robot)
    with pytest.raises(ConfigurationError, match="must have 4 values"):
        kin.update([0.1, 0.2, 0.3])
    with pytest.raises(ConfigurationError, match="non-finite"):
        kin.update([0.1, np.nan, 0.3, 0.0])
    with pytest.raises(ConfigurationError, match=r"shoulder = .* not in \[0.0000, 3.4907\] rad"):
        robot.check_q([0.1, 3.6, 0.3, 0.0])
    with pytest.raises(ConfigurationError, match="4 numbers"):
        robot.check_q("abcd")
    with pytest.raises(FrameNotFoundError, match="frame 'hand' not found; frames are: .*jaw_tip"):
        kin.update([0.1, 0.2, 0.3, 0.0]).frame_pose("hand")
    with pytest.raises(ConfigurationError, match="update"):
        Kinematics(robot).frame_pose("ee")
