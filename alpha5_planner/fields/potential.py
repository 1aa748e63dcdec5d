"""A potential field: a list of terms over one :class:`FieldState`, and the two presets.

``thesis_field`` is the thesis's model (chapter 3): control points at the origins of DH frames 1-4,
links as segments between those origins, the floating repelled point, gains 1, d0 = 0.08 m.
``pf_field`` is the project's field on the real link geometry (see :mod:`alpha5_planner.planners.pf`
for its options and their units).
"""

from __future__ import annotations

from dataclasses import dataclass

import coal
import numpy as np
import pinocchio as pin

from ..collision.model import CollisionModel
from ..kinematics import Kinematics
from ..robot import Robot
from ..scene import Scene
from .attractive import JointAttraction, PointAttraction
from .base import FieldState, FieldTerm
from .repulsive import Repulsion


@dataclass(frozen=True)
class TermValue:
    """One term's value and gradient at a configuration (for notebooks and tests)."""

    value: float
    gradient: np.ndarray


class PotentialField:
    """``U(q) = sum of terms``, with its gradient assembled through Jacobians.

    Args:
        collision: the collision model the repulsive terms use (owned: one per field).
        terms: the field's terms.
        exact: recompute every pair at every evaluation (no pruning; for tests and checks).
    """

    def __init__(self, collision: CollisionModel, terms: list[FieldTerm], *, exact: bool = False):
        self.collision = collision
        self.terms = list(terms)
        cutoffs = np.full(len(collision.pairs), -np.inf)
        for t in self.terms:
            c = t.cutoff_for_pairs(collision)
            if c is not None:
                cutoffs = np.maximum(cutoffs, c)
        self.state = FieldState(collision, cutoffs, exact=exact)
        self.state.needs_frames = any(isinstance(t, PointAttraction) for t in self.terms)
        self.evaluations = 0

    def evaluate(self, q, gradient: bool = True) -> tuple[float, np.ndarray | None]:
        """``(U, dU/dq)`` at ``q`` (gradient None when not asked)."""
        state = self.state.update(q)
        state.reset_gradient()
        value = 0.0
        for t in self.terms:
            value += t.evaluate(state, gradient)
        self.evaluations += 1
        return value, (state.joint_gradient() if gradient else None)

    def value(self, q) -> float:
        return self.evaluate(q, gradient=False)[0]

    def gradient(self, q) -> np.ndarray:
        return self.evaluate(q)[1]

    def term_values(self, q) -> dict[str, TermValue]:
        """Each term's value and gradient separately."""
        state = self.state.update(q)
        out = {}
        for t in self.terms:
            state.reset_gradient()
            v = t.evaluate(state, True)
            out[t.name] = TermValue(v, state.joint_gradient().copy())
        return out

    def clearance(self) -> float:
        """A lower bound on the smallest pair distance at the last evaluated q [m]."""
        return self.state.min_distance()

    def pair_bounds(self) -> np.ndarray:
        """(P,) lower bounds on every pair's distance at the last evaluated q [m]."""
        return self.state.bounds()


# -- the thesis's model --------------------------------------------------------------------------

THESIS_FRAMES = ("dh1", "dh2", "dh3", "dh4")


def thesis_arm_geometry(robot: Robot) -> pin.GeometryModel:
    """The thesis's links: segments (zero-radius capsules) between the origins of DH frames 0-4.

    Frame 0 is the datasheet's base frame (the world origin, ``base_link``); its segment to frame 1
    (46.2 mm up, 20 mm off the base axis) is the thesis's first link of eq. 3.7 (o_0 to o_1).
    """
    kin = Kinematics(robot).update((robot.q_min + robot.q_max) / 2)
    gm = pin.GeometryModel()
    # each segment is rigid on the body of the joint that moves its far end
    chain = ("base_link", *THESIS_FRAMES)
    for a, b in zip(chain[:-1], chain[1:]):
        fb = robot.frame_id(b)
        joint = robot.model.frames[fb].parentJoint
        M = kin.joint_placement(joint)
        pa, pb = M.actInv(kin.frame_position(a)), M.actInv(kin.frame_position(b))
        axis = pb - pa
        length = float(np.linalg.norm(axis))
        z = axis / length
        x = np.cross([0.0, 0.0, 1.0] if abs(z[2]) < 0.9 else [1.0, 0.0, 0.0], z)
        x /= np.linalg.norm(x)
        R = np.column_stack([x, np.cross(z, x), z])
        go = pin.GeometryObject(f"segment_{a}_{b}", joint, fb, pin.SE3(R, (pa + pb) / 2), coal.Capsule(0.0, length))
        gm.addGeometryObject(go)
    return gm


def point_attraction(robot: Robot, frames, gains, q_goal, d: float, name: str = "attractive") -> PointAttraction:
    kin = Kinematics(robot).update(q_goal)
    ids = tuple(robot.frame_id(f) for f in frames)
    return PointAttraction(
        frame_ids=ids,
        joints=np.array([robot.model.frames[i].parentJoint for i in ids]),
        targets=np.array([kin.frame_position(i) for i in ids]),
        gains=np.asarray(gains, dtype=float),
        d=float(d),
        name=name,
    )


def thesis_field(
    robot: Robot,
    scene: Scene | None,
    q_goal,
    gains=(1.0, 1.0, 1.0, 1.0),  # gamma_i [U]/[m^2], control points at DH origins 1..4
    d: float = 1.0,  # [m] quadratic-to-conic switch of the attractive field (see ThesisOptions)
    delta: float = 1.0,  # [U m^2] repulsive gain
    d0: float = 0.08,  # [m] repulsive cutoff
    *,
    exact: bool = False,
) -> PotentialField:
    """The thesis's field: origin attraction, segment links, floating repelled points."""
    collision = CollisionModel(robot, scene, self_collision=False, arm_geometry=thesis_arm_geometry(robot))
    terms: list[FieldTerm] = [point_attraction(robot, THESIS_FRAMES, gains, q_goal, d)]
    if len(collision.pairs):
        terms.append(Repulsion(delta_obstacle=delta, d0_obstacle=d0, d0_self=0.0))
    return PotentialField(collision, terms, exact=exact)


def pf_field(robot: Robot, scene: Scene | None, q_goal, options, *, exact: bool = False, cull: bool = False,
             collision: CollisionModel | None = None) -> PotentialField:
    """The project's field on the real link geometry (options: :class:`~alpha5_planner.planners.pf.PFOptions`).

    ``cull``: leave out the obstacle pairs that never come within the repulsive cutoff over the
    whole joint range (they add exactly nothing to the field); only for a scene whose obstacles do
    not move while the field is used (a planning query), since a culled obstacle moved into reach
    makes the next query raise.

    ``collision``: a model of the same arm and scene to reuse (a planning query's own, which
    ``plan()`` has just built); used only if it is exactly the model this field would build
    (plain arm, same culling distance, self pairs as the options ask), otherwise a new one is built."""
    cull_beyond = max(float(options.d0), 0.0) if cull else None
    if not (type(collision) is CollisionModel and collision.scene is scene and collision.robot is robot
            and collision.cull_beyond == cull_beyond and collision.self_collision == (options.d0_self > 0)
            and collision.self_margin_cap is None and collision.geom_model_arm is robot.collision_model):
        collision = CollisionModel(robot, scene, self_collision=options.d0_self > 0, cull_beyond=cull_beyond)
    terms: list[FieldTerm] = [
        JointAttraction(
            q_goal=np.asarray(q_goal, dtype=float),
            weights=np.asarray(options.joint_weights, dtype=float),
            gain=options.joint_gain,
            d=options.joint_d,
        )
    ]
    if any(g > 0 for g in options.point_gains):
        terms.append(point_attraction(robot, options.point_frames, options.point_gains, q_goal, options.point_d))
    terms.append(
        Repulsion(
            delta_obstacle=options.delta,
            d0_obstacle=options.d0,
            delta_self=options.delta_self,
            d0_self=options.d0_self,
        )
    )
    return PotentialField(collision, terms, exact=exact)
