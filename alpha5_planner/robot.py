"""The robot: the generated URDF loaded into Pinocchio, with Coal collision geometry.

:func:`load_robot` returns a :class:`Robot` whose ``model`` is the planning model (4 joints: base,
shoulder, elbow, wrist; the jaws locked at a fixed opening) and whose ``full_model`` keeps the
jaws. The models are never modified after loading: every user creates its own ``data`` (Pinocchio
rule: algorithms are ``f(model, data, ...)``).

Collision geometry: the URDF's link cylinders are read as **capsules** of the same radius and
length (URDF has no capsule). A capsule contains its cylinder, is smooth (so distance gradients are
continuous) and its round ends cover the rounded actuator housings at the joints.
"""

from __future__ import annotations

import importlib.resources
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin

from . import params as P
from .exceptions import ConfigurationError, FrameNotFoundError

#: The shape pairs never checked (defined with the shapes, in :mod:`alpha5_planner.urdf`, which also
#: writes them into the SRDF); public here too.
from .urdf import ADJACENT_BODIES, ALWAYS_TOUCHING_PAIRS, NEVER_CLOSE_PAIRS  # noqa: E402, F401


def urdf_path() -> Path:
    """Path of the URDF: inside the installed package, else the repository's ``urdf/``."""
    try:
        packaged = importlib.resources.files("alpha5_planner") / "urdf" / "alpha5.urdf"
        if packaged.is_file():
            return Path(str(packaged))
    except (ModuleNotFoundError, TypeError):  # pragma: no cover - odd loaders
        pass
    repo = Path(__file__).resolve().parents[1] / "urdf" / "alpha5.urdf"
    if repo.is_file():
        return repo
    raise FileNotFoundError(  # pragma: no cover - a broken install
        "alpha5.urdf is neither inside the installed package nor at the repository's urdf/; "
        "reinstall alpha5_planner or run scripts/generate_urdf.py"
    )


def _capsulise(geom_model: pin.GeometryModel) -> None:
    for g in geom_model.geometryObjects:
        if isinstance(g.geometry, coal.Cylinder):
            g.geometry = coal.Capsule(g.geometry.radius, 2.0 * g.geometry.halfLength)


def _restore_names(model: pin.Model, geom_model: pin.GeometryModel) -> None:
    """Pinocchio names URDF shapes ``<link>_<k>``; give them back the URDF's shape names."""
    from .urdf import link_shapes

    per_link: dict[str, list[str]] = {}
    for s in link_shapes():
        per_link.setdefault(s.link, []).append(s.name)
    for g in geom_model.geometryObjects:
        link, _, k = g.name.rpartition("_")
        names = per_link.get(link)
        if names is not None and k.isdigit() and int(k) < len(names):
            g.name = names[int(k)]


@dataclass(frozen=True, eq=False)
class Robot:
    """The Alpha 5 models. Build with :func:`load_robot`; never mutate.

    Attributes:
        model: planning model, ``nq == 4``, joints ``(base, shoulder, elbow, wrist)``.
        collision_model: the arm's collision shapes on ``model`` (capsules and boxes).
        visual_model: the arm's visual shapes on ``model``.
        full_model: the model with the jaws (``nq == 5``), for display.
        full_visual_model: visual shapes on ``full_model``.
        jaw_opening: the jaw opening the planning model is locked at [m].
        urdf: the URDF file loaded.
    """

    model: pin.Model
    collision_model: pin.GeometryModel
    visual_model: pin.GeometryModel
    full_model: pin.Model
    full_visual_model: pin.GeometryModel
    jaw_opening: float
    urdf: Path
    q_min: np.ndarray = field(default_factory=lambda: P.Q_MIN.copy())
    q_max: np.ndarray = field(default_factory=lambda: P.Q_MAX.copy())
    v_max: np.ndarray = field(default_factory=lambda: P.V_MAX.copy())
    a_max: np.ndarray = field(default_factory=lambda: P.A_MAX.copy())

    joint_names = P.JOINT_NAMES
    nq = P.NQ

    # -- frames ---------------------------------------------------------------------------
    @cached_property
    def frame_names(self) -> tuple[str, ...]:
        return tuple(f.name for f in self.model.frames)

    def frame_id(self, name: str) -> int:
        """Pinocchio id of a frame, or :class:`FrameNotFoundError` naming the frames there are."""
        if not self.model.existFrame(name):
            raise FrameNotFoundError(f"frame {name!r} not found; frames are: {', '.join(self.frame_names)}")
        return self.model.getFrameId(name)

    def joint_id(self, name: str) -> int:
        if name not in P.JOINT_NAMES:
            raise FrameNotFoundError(f"joint {name!r} not found; joints are: {', '.join(P.JOINT_NAMES)}")
        return self.model.getJointId(name)

    # -- configurations ---------------------------------------------------------------------
    def check_q(self, q, *, name: str = "q", within_limits: bool = True, tol: float = 1e-9) -> np.ndarray:
        """``q`` as a float array of shape (4,), or :class:`ConfigurationError` saying why not."""
        try:
            arr = np.asarray(q, dtype=float)
        except (TypeError, ValueError) as e:
            raise ConfigurationError(f"{name} must be 4 numbers (base, shoulder, elbow, wrist) in radians, got {q!r}") from e
        if arr.shape != (P.NQ,):
            raise ConfigurationError(
                f"{name} must have 4 values (base, shoulder, elbow, wrist) in radians, got shape {arr.shape}"
            )
        if not np.all(np.isfinite(arr)):
            raise ConfigurationError(f"{name} has non-finite values: {arr.tolist()}")
        if within_limits:
            bad = (arr < self.q_min - tol) | (arr > self.q_max + tol)
            if bad.any():
                parts = [
                    f"{P.JOINT_NAMES[i]} = {arr[i]:.4f} rad ({np.degrees(arr[i]):.1f} deg) not in "
                    f"[{self.q_min[i]:.4f}, {self.q_max[i]:.4f}] rad "
                    f"([{np.degrees(self.q_min[i]):.0f}, {np.degrees(self.q_max[i]):.0f}] deg)"
                    for i in np.flatnonzero(bad)
                ]
                raise ConfigurationError(f"{name} outside the joint limits: " + "; ".join(parts))
        return arr

    def within_limits(self, q, tol: float = 1e-9) -> bool:
        q = np.asarray(q, dtype=float)
        return bool(np.all(q >= self.q_min - tol) and np.all(q <= self.q_max + tol))

    def clip(self, q) -> np.ndarray:
        return np.clip(np.asarray(q, dtype=float), self.q_min, self.q_max)

    def random_q(self, rng: np.random.Generator, n: int | None = None) -> np.ndarray:
        """Uniform configurations inside the limits, from the caller's generator."""
        size = (P.NQ,) if n is None else (n, P.NQ)
        return rng.uniform(self.q_min, self.q_max, size=size)

    def full_q(self, q) -> np.ndarray:
        """A planning ``q`` extended with the locked jaw opening (for ``full_model``)."""
        return np.r_[np.asarray(q, dtype=float), self.jaw_opening]

    # -- geometry ----------------------------------------------------------------------------
    def self_collision_pairs(self) -> list[tuple[int, int]]:
        """Index pairs into ``collision_model`` of shapes on non-adjacent bodies that can meet."""
        adjacent = {frozenset(p) for p in ADJACENT_BODIES}
        never = {frozenset(p) for p in NEVER_CLOSE_PAIRS + ALWAYS_TOUCHING_PAIRS}
        # the parent frame of a geometry is the URDF link (body) that carries it
        body = {g.name: self.model.frames[g.parentFrame].name for g in self.collision_model.geometryObjects}
        objs = self.collision_model.geometryObjects
        pairs = []
        for i in range(len(objs)):
            for j in range(i + 1, len(objs)):
                a, b = objs[i], objs[j]
                if a.parentJoint == b.parentJoint:
                    continue
                if frozenset((body[a.name], body[b.name])) in adjacent:
                    continue
                if frozenset((a.name, b.name)) in never:
                    continue
                pairs.append((i, j))
        return pairs


def load_robot(jaw_opening: float = 0.0) -> Robot:
    """Load the Alpha 5 from the packaged URDF.

    Args:
        jaw_opening: the jaw opening the planning model is locked at [m], 0 (closed) to 0.022.
    """
    if not (P.JAW_MIN <= jaw_opening <= P.JAW_MAX):
        raise ConfigurationError(f"jaw_opening must be in [{P.JAW_MIN}, {P.JAW_MAX}] m, got {jaw_opening}")
    path = urdf_path()
    full, collision, visual = pin.buildModelsFromUrdf(str(path))
    _capsulise(collision)
    _restore_names(full, collision)
    _restore_names(full, visual)
    jaw_id = full.getJointId("jaws")
    q_ref = pin.neutral(full)
    q_ref[full.joints[jaw_id].idx_q] = jaw_opening
    model, (collision_r, visual_r) = pin.buildReducedModel(full, [collision, visual], [jaw_id], q_ref)
    names = tuple(model.names[i] for i in range(1, model.njoints))
    if names != P.JOINT_NAMES:  # pragma: no cover - guards the generator
        raise RuntimeError(f"URDF joints {names} are not {P.JOINT_NAMES}")
    return Robot(
        model=model,
        collision_model=collision_r,
        visual_model=visual_r,
        full_model=full,
        full_visual_model=visual,
        jaw_opening=jaw_opening,
        urdf=path,
    )
