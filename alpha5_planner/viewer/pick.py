"""The pick task in meshcat: the arm through every phase, the fish carried in its jaws.

::

    from alpha5_planner.viewer import Viewer
    from alpha5_planner.viewer.pick import animate_pick

    viewer = Viewer(robot, scene)
    animate_pick(viewer, result)     # a successful alpha5_planner.pick.PickResult

The fish is drawn as its capsule (``alpha5/obstacles/<fish>``): lying where it is until the jaws
close on it, carried with the jaws (its pose rigid with the jaw body, as the collision check
holds it) until the release, then left where it was let go.
"""

from __future__ import annotations

import numpy as np

from .tree import OBSTACLES, _safe


def fish_poses(result, times) -> np.ndarray:
    """(F, 4, 4) world poses of the fish at task times ``times`` [s] (see the module docstring)."""
    from ..pick import robot_with_jaws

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
    viewer.draw_scene(scene)
    traj = result.trajectory
    arm = Trajectory(t=traj.t, q=traj.q[:, :4], qd=traj.qd[:, :4])
    path = f"{OBSTACLES}/{_safe(fish.name)}"
    return viewer.animate(arm, fps=fps, play=play, trace=trace,
                          pose_tracks={path: lambda ft: fish_poses(result, ft + traj.t[0])})


__all__ = ["animate_pick", "fish_poses"]
