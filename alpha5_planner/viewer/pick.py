"""The pick task in meshcat: the arm through every phase, the fish carried in its jaws.

::

    from alpha5_planner.viewer import Viewer
    from alpha5_planner.viewer.pick import animate_pick

    viewer = Viewer(robot, scene)
    animate_pick(viewer, result)     # a successful alpha5_planner.pick.PickResult

The fish is drawn as its capsule (``alpha5/obstacles/<fish>``): lying where it is until the jaws
close on it, carried with the jaws (its pose rigid with the jaw body, as the collision check
holds it) until the release, then left where it was let go. The moving finger (``alpha5/arm/jaw_moving``) is placed at the
task's jaw column at every frame: open on the approach, closing on the fish, open at the drop
(:func:`finger_poses`); the rest of the arm follows the joints as in every animation.
"""

from __future__ import annotations

import numpy as np

from .. import params as P
from .tree import ARM, OBSTACLES, _safe


def fish_poses(result, times) -> np.ndarray:
    """(F, 4, 4) world poses of the fish at task times ``times`` [s] (see the module docstring)."""
    from ..task.pick import robot_with_jaws

    traj = result.trajectory
    names = traj.phase_names
    t_close = traj.t[traj.phase == names.index("close")][-1]
    t_release = traj.t[traj.phase == names.index("release")][0]
    payload = result.extras["payload"]
    robot = robot_with_jaws(result.fish.thickness)
    rest = result.fish.pose().homogeneous
    out = np.empty((len(times), 4, 4))
    held_end = None
    for k, t in enumerate(np.asarray(times, dtype=float)):
        if t < t_close:
            out[k] = rest
        elif t <= t_release:
            q = np.array([np.interp(t, traj.t, traj.q[:, j]) for j in range(4)])
            out[k] = payload.world_pose(robot, q).homogeneous
            held_end = out[k]
        else:
            if held_end is None:
                q = traj.q[traj.phase == names.index("release")][0, :4]
                held_end = payload.world_pose(robot, q).homogeneous
            out[k] = held_end
    return out


def task_at(result, times) -> np.ndarray:
    """(F, 5) the task's ``(base, shoulder, elbow, wrist, jaws)`` at task times ``times`` [s]
    (interpolated in the timed trajectory; jaws = opening [m])."""
    traj = result.trajectory
    t = np.asarray(times, dtype=float)
    return np.column_stack([np.interp(t, traj.t, traj.q[:, j]) for j in range(P.NQ + 1)])


def finger_paths(viewer) -> list[str]:
    """The scene-tree paths of the arm's shapes that ride on the jaw joint (the moving finger)."""
    model = viewer.robot.full_model
    jaw = next(j for j in range(1, model.njoints) if model.joints[j].idx_q == P.NQ)
    return [path for g, path in zip(viewer._visual.geometryObjects, viewer._arm_paths(ARM)) if g.parentJoint == jaw]


def finger_poses(viewer, result, times) -> dict:
    """Scene-tree path -> (F, 4, 4) world poses of the moving finger's shapes at task times
    ``times`` [s]: the arm at the task's joints and the jaws at the task's opening then."""
    return finger_poses_at(viewer, task_at(result, np.atleast_1d(times)))


def finger_poses_at(viewer, q5) -> dict:
    """Scene-tree path -> (F, 4, 4) world poses of the moving finger's shapes at ``q5`` (F, 5):
    ``(base, shoulder, elbow, wrist [rad], jaw opening [m])`` per frame."""
    paths = finger_paths(viewer)
    index = [viewer._arm_paths(ARM).index(p) for p in paths]
    q5 = np.atleast_2d(np.asarray(q5, dtype=float))
    out = {p: np.empty((len(q5), 4, 4)) for p in paths}
    for k, qf in enumerate(q5):
        Ts = viewer._full_placements(qf)
        for p, i in zip(paths, index):
            out[p][k] = Ts[i]
    return out


def animate_pick(viewer, result, *, fps: float = 20.0, play: bool = True, trace: str | None = "jaw_tip"):
    """Animate a successful pick in ``viewer`` (whose scene should be the task's); returns the
    :class:`~.animation.AnimationRecord`."""
    from ..scene import Scene
    from ..trajectory import Trajectory

    if not result.success:
        from ..exceptions import ViewerError

        raise ViewerError(f"only a successful pick can be animated ({result.status}: {result.reason})")
    fish = result.fish
    if fish.name in viewer.scene:
        scene = viewer.scene.copy()
        scene.remove(fish.name)
    else:
        scene = viewer.scene.copy() if isinstance(viewer.scene, Scene) else Scene()
    scene.add(fish.obstacle())
    scene.drop = np.asarray(result.drop, dtype=float)  # the task's drop point, drawn as its marker
    viewer.draw_scene(scene)
    traj = result.trajectory
    arm = Trajectory(t=traj.t, q=traj.q[:, :4], qd=traj.qd[:, :4])
    path = f"{OBSTACLES}/{_safe(fish.name)}"
    tracks = {path: lambda ft: fish_poses(result, ft + traj.t[0])}
    cache: dict = {}

    def finger(p):
        def poses(ft):
            key = tuple(np.round(ft, 9))
            if key not in cache:
                cache.clear()
                cache[key] = finger_poses(viewer, result, ft + traj.t[0])
            return cache[key][p]
        return poses

    for p in finger_paths(viewer):
        tracks[p] = finger(p)
    return viewer.animate(arm, fps=fps, play=play, trace=trace, pose_tracks=tracks)


__all__ = ["animate_pick", "fish_poses", "finger_poses", "finger_poses_at", "finger_paths", "task_at"]
