"""Kinematics of the Alpha 5 on Pinocchio: frames, Jacobians, inverse kinematics.

A :class:`Kinematics` owns its Pinocchio ``data``: build one per user (thread, planner, notebook).
:meth:`Kinematics.update` runs forward kinematics, the joint Jacobians and the frame placements
once; every query reads from that (the "configuration owns freshness" habit of pink).

Jacobians are 6 x 4 (linear rows first) in ``LOCAL_WORLD_ALIGNED`` unless asked otherwise: the
velocity of the frame's origin and the angular velocity, both in world axes.

The inverse kinematics, all here: :func:`datasheet_ik` (closed form, the datasheet's branches),
:func:`axis_ik` (a point on the forearm's axis), :func:`solve_ik` (a frame's origin or pose, damped
least squares with restarts) and :class:`PointIK` (a point fixed on a frame, the wrist optionally
held, the jaws' axes: what the task's goals, Cartesian lines and pick use).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from . import params as P
from .exceptions import ConfigurationError, IKError
from .robot import Robot

LOCAL_WORLD_ALIGNED = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
WORLD = pin.ReferenceFrame.WORLD
LOCAL = pin.ReferenceFrame.LOCAL


def skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


class Kinematics:
    """Forward kinematics and Jacobians of one configuration at a time, with its own ``data``."""

    def __init__(self, robot: Robot):
        self.robot = robot
        self.model = robot.model
        self.data = robot.model.createData()
        self.q = None

    def update(self, q, *, check: bool = True) -> "Kinematics":
        """Compute every frame placement and joint Jacobian at ``q``. Returns ``self``."""
        q = self.robot.check_q(q, within_limits=False) if check else q
        pin.computeJointJacobians(self.model, self.data, q)  # includes forward kinematics
        pin.updateFramePlacements(self.model, self.data)
        self.q = np.array(q, dtype=float)
        return self

    def _require(self) -> None:
        if self.q is None:
            raise ConfigurationError("call update(q) before querying the kinematics")

    def _fid(self, frame) -> int:
        return frame if isinstance(frame, (int, np.integer)) else self.robot.frame_id(frame)

    def frame_pose(self, frame) -> pin.SE3:
        """World pose of a frame (a copy)."""
        self._require()
        return pin.SE3(self.data.oMf[self._fid(frame)])

    def frame_position(self, frame) -> np.ndarray:
        self._require()
        return self.data.oMf[self._fid(frame)].translation.copy()

    def frame_jacobian(self, frame, reference=LOCAL_WORLD_ALIGNED) -> np.ndarray:
        """6 x 4 Jacobian of a frame (linear rows first)."""
        self._require()
        return pin.getFrameJacobian(self.model, self.data, self._fid(frame), reference)

    def joint_placement(self, joint_id: int) -> pin.SE3:
        self._require()
        return pin.SE3(self.data.oMi[joint_id])

    def point_jacobian(self, joint_id: int, point) -> np.ndarray:
        """3 x 4 Jacobian of the velocity of a point fixed on joint ``joint_id``'s body.

        ``point`` is in world coordinates at the current configuration (e.g. Coal's nearest point
        on a link). ``v_p = v_o + w x (p - o) = J_v(o) - [p - o]_x J_w``.
        """
        self._require()
        J = pin.getJointJacobian(self.model, self.data, joint_id, LOCAL_WORLD_ALIGNED)
        r = np.asarray(point, dtype=float) - self.data.oMi[joint_id].translation
        return J[:3] - skew(r) @ J[3:]


#: The frame whose axes define the jaws' directions: x the approach, y the opening axis.
JAW_FRAME = "jaw_tip"


class PointIK:
    """The IK of a point fixed on a frame (the task's: goals, Cartesian lines, the pick's lines).

    Damped least squares for ``point`` (in ``frame``'s coordinates [m]) to a world target, never
    leaving the joint limits (a joint at a limit that a step pushes further is frozen and the step
    recomputed), the wrist optionally held (``hold_wrist``: the jaws' roll is chosen apart, with
    :meth:`wrist_for`). :func:`solve_ik` is the same damped least squares for a frame's origin or
    pose with random restarts; this one is seeded by the caller (the datasheet's branches) and
    gives the jaws' axes the task needs.
    """

    def __init__(self, robot: Robot, frame: str, point):
        self.robot = robot
        self.kin = Kinematics(robot)
        self.fid = robot.frame_id(frame)
        self.joint = robot.model.frames[self.fid].parentJoint
        self.point = np.asarray(point, dtype=float)
        self.jaw_fid = robot.frame_id(JAW_FRAME)

    def position(self, q) -> np.ndarray:
        self.kin.update(q, check=False)
        return self.kin.data.oMf[self.fid].act(self.point)

    def solve(self, target, q0, *, hold_wrist: bool, iterations: int = 60, tol: float = 1e-6, damping: float = 1e-6):
        robot, kin = self.robot, self.kin
        q = robot.clip(q0)
        best = (q.copy(), float("inf"))
        for _ in range(iterations):
            kin.update(q, check=False)
            p = kin.data.oMf[self.fid].act(self.point)
            e = target - p
            err = float(np.linalg.norm(e))
            if err < best[1]:
                best = (q.copy(), err)
            if err < tol:
                break
            J = kin.point_jacobian(self.joint, p) if self.joint > 0 else np.zeros((3, 4))
            if hold_wrist:
                J[:, 3] = 0.0
            free = np.ones(4, dtype=bool)
            for _pass in range(2):
                Jf = J * free
                dq = Jf.T @ np.linalg.solve(Jf @ Jf.T + damping * np.eye(3), e)
                blocked = ((q <= robot.q_min + 1e-12) & (dq < 0)) | ((q >= robot.q_max - 1e-12) & (dq > 0))
                if not blocked.any():
                    break
                free &= ~blocked
            n = np.linalg.norm(dq)
            if n > 0.3:
                dq *= 0.3 / n
            q = robot.clip(q + dq)
        return best

    def jaw_axes(self, q) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """World (approach x, opening y, wrist joint axis) of the jaws at ``q``."""
        self.kin.update(q, check=False)
        R = self.kin.data.oMf[self.jaw_fid].rotation
        w = self.kin.frame_jacobian(self.jaw_fid)[3:, 3]
        return R[:, 0].copy(), R[:, 1].copy(), w / np.linalg.norm(w)

    def wrist_for(self, q, direction_of) -> list[float]:
        """Wrist angles turning the jaws' opening axis y onto ``direction_of(x_approach)`` (both signs)."""
        x, y, w = self.jaw_axes(q)
        t = direction_of(x)
        if t is None:
            return []
        phi = math.atan2(float(np.dot(np.cross(y, t), w)), float(np.dot(y, t)))
        return [float((q[3] + phi) % (2 * math.pi)), float((q[3] + phi + math.pi) % (2 * math.pi))]


def forward_kinematics(robot: Robot, q, frame: str = "ee") -> pin.SE3:
    """World pose of ``frame`` at ``q`` (a convenience: builds a fresh :class:`Kinematics`)."""
    return Kinematics(robot).update(q).frame_pose(frame)


# ---------------------------------------------------------------------------------------------
# Datasheet inverse kinematics (analytic, end-point position)


@dataclass(frozen=True)
class IKSolution:
    """One analytic inverse-kinematics solution. ``q`` in radians, wrist as given."""

    q: np.ndarray
    branch: str  # "under-arm" | "over-arm"
    within_limits: bool


def datasheet_ik(position, wrist: float = 0.0, robot: Robot | None = None, *, all_solutions: bool = False) -> list[IKSolution]:
    """The datasheet's analytic IK of the end point (frame ``ee``) at ``position`` [m].

    Returns the under-arm and over-arm solutions; by default only those inside the joint limits
    (``all_solutions=True`` keeps the others, flagged). Raises :class:`IKError` if the point is out
    of reach (outside the datasheet's torus) or no solution lies inside the limits.
    """
    try:
        target = np.asarray(position, dtype=float)
    except (TypeError, ValueError):
        target = np.full(1, np.nan)
    if target.shape != (3,) or not np.all(np.isfinite(target)):
        raise IKError(f"position must be 3 finite numbers (x, y, z) [m] in the base frame, got {position!r}")
    wrist = float(wrist)
    q_min = robot.q_min if robot is not None else P.Q_MIN
    q_max = robot.q_max if robot is not None else P.Q_MAX
    wrist_inside = q_min[3] - 1e-9 <= wrist <= q_max[3] + 1e-9
    out: list[IKSolution] = []
    for branch, q, inside in axis_ik(target, abs(P.DH_TABLE[3].d), robot):  # the end point: 180 mm along the forearm
        q[3] = wrist
        inside = inside and wrist_inside
        if inside or all_solutions:
            out.append(IKSolution(q=q, branch=branch, within_limits=inside))
    if not out:
        reach = P.DH_TABLE[0].a + P.DH_TABLE[1].a + math.hypot(P.DH_TABLE[2].a, P.DH_TABLE[3].d)
        raise IKError(
            f"no datasheet IK solution inside the joint limits for the end point {np.round(position, 4).tolist()} m "
            f"(reach is about {reach:.3f} m from the shoulder)"
        )
    return out


def axis_ik(position, length: float, robot: Robot | None = None) -> list[tuple[str, np.ndarray, bool]]:
    """The datasheet's two-branch IK for a point on the forearm axis ``length`` [m] from DH frame 3.

    ``length = 0.180`` is the datasheet end point (``ee``), ``0.225`` the ``jaw_tip``. Returns
    ``(branch, q, within_limits)`` for each branch whose triangle closes (the wrist at 0).
    """
    x, y, z = (float(v) for v in np.asarray(position, dtype=float))  # metres: the triangles only use ratios
    a0, d0 = P.DH_TABLE[0].a, P.DH_TABLE[0].d
    a1, a2 = P.DH_TABLE[1].a, P.DH_TABLE[2].a
    l1, l2 = a1, math.hypot(a2, length)
    R = math.hypot(x, y)
    q_min = robot.q_min if robot is not None else P.Q_MIN
    q_max = robot.q_max if robot is not None else P.Q_MAX
    out = []
    for branch in ("under-arm", "over-arm"):
        if branch == "under-arm":
            t0, l3 = math.atan2(y, x) + math.pi, math.hypot(R - a0, z - d0)
        else:
            t0, l3 = math.atan2(y, x), math.hypot(R + a0, z - d0)
        c2 = (l1**2 + l2**2 - l3**2) / (2 * l1 * l2)
        c1 = (l1**2 + l3**2 - l2**2) / (2 * l1 * l3) if l3 > 0 else 2.0
        if abs(c2) > 1.0 or abs(c1) > 1.0:
            continue
        t2 = math.acos(c2) - math.asin(2 * a2 / l1) - math.asin(a2 / l2)
        if branch == "under-arm":
            t1 = math.pi / 2 + math.atan2(z - d0, R - a0) - math.acos(c1) - math.asin(2 * a2 / l1)
        else:
            t1 = 3 * math.pi / 2 - math.atan2(z - d0, R + a0) - math.acos(c1) - math.asin(2 * a2 / l1)
        q = np.array([t0, t1, t2, 0.0]) % (2 * math.pi)
        q[:3] = np.where(q[:3] > 2 * math.pi - 1e-9, 0.0, q[:3])
        inside = bool(np.all(q[:3] >= q_min[:3] - 1e-9) and np.all(q[:3] <= q_max[:3] + 1e-9))
        out.append((branch, q, inside))
    return out


# ---------------------------------------------------------------------------------------------
# Numerical inverse kinematics (any frame, position or pose, inside the limits)


@dataclass(frozen=True)
class IKResult:
    """Outcome of :func:`solve_ik`: ``success`` when ``error`` is below the tolerance."""

    success: bool
    q: np.ndarray
    error: float  # [m] position error, or the norm of the SE(3) log error for a pose target
    iterations: int
    restarts: int


def solve_ik(
    robot: Robot,
    target,
    frame: str = "ee",
    *,
    q0=None,
    tol: float = 1e-6,  # [m] (position) or [-] (pose log norm)
    max_iterations: int = 200,
    restarts: int = 20,
    damping: float = 1e-6,
    rng: np.random.Generator | None = None,
) -> IKResult:
    """Damped least-squares IK of ``frame`` to ``target``, never leaving the joint limits.

    ``target`` is a position (3,) [m] or a ``pin.SE3`` pose. From ``q0`` (or the middle of the
    limits), then from random restarts drawn from ``rng``. Returns the best result found; its
    ``success`` says whether it met ``tol``.
    """
    kin = Kinematics(robot)
    fid = robot.frame_id(frame)
    pose = isinstance(target, pin.SE3)
    if not pose:
        target = np.asarray(target, dtype=float)
        if target.shape != (3,) or not np.all(np.isfinite(target)):
            raise ConfigurationError(f"IK target must be a finite position (3,) in metres or a pin.SE3, got {target!r}")
    rng = rng if rng is not None else np.random.default_rng(0)
    starts = [robot.check_q(q0, name="q0") if q0 is not None else (robot.q_min + robot.q_max) / 2]
    best = None
    total = 0
    for k in range(restarts + 1):
        q = starts[0] if k == 0 else robot.random_q(rng)
        for it in range(max_iterations):
            kin.update(q, check=False)
            if pose:  # the error twist of the target seen from the frame, as in Pinocchio's IK example
                fMd = kin.data.oMf[fid].actInv(target)
                e = pin.log6(fMd).vector
                J = pin.Jlog6(fMd.inverse()) @ pin.getFrameJacobian(kin.model, kin.data, fid, LOCAL)
            else:
                e = target - kin.data.oMf[fid].translation
                J = kin.frame_jacobian(fid)[:3]
            err = float(np.linalg.norm(e))
            if best is None or err < best[1]:
                best = (q.copy(), err, it + total, k)
            if err < tol:
                break
            dq = J.T @ np.linalg.solve(J @ J.T + damping * np.eye(J.shape[0]), e)
            # active set: a joint at a limit that the step pushes further is frozen, and the
            # step recomputed with the others
            blocked = ((q <= robot.q_min + 1e-12) & (dq < 0)) | ((q >= robot.q_max - 1e-12) & (dq > 0))
            if blocked.any() and not blocked.all():
                Jf = J * ~blocked
                dq = Jf.T @ np.linalg.solve(Jf @ Jf.T + damping * np.eye(J.shape[0]), e)
            step = np.linalg.norm(dq)
            if step > 0.5:
                dq *= 0.5 / step
            q = robot.clip(q + dq)
        total += it + 1
        if best[1] < tol:
            break
    q, err, its, k = best
    return IKResult(success=err < tol, q=q, error=err, iterations=total, restarts=k)
