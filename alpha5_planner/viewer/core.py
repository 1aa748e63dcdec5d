"""The :class:`Viewer`: the scene tree, the arm, overlays, animations and the static page in one object.

Each part lives in its own module as a mixin (:mod:`.tree`, :mod:`.arm`, :mod:`.overlays`,
:mod:`.animation`, :mod:`.page`); this module builds the state they share and draws the first
picture. Meshcat is imported here, when a viewer is built, never at import time.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..collision.model import CollisionModel
from ..kinematics import Kinematics
from ..robot import Robot, load_robot
from ..scene import Scene
from .animation import AnimationRecord, Animations
from .arm import ArmView
from .overlays import Overlays
from .page import StaticPage
from .tree import ARM, DrawnObject, SceneTree, ViewerError, _rgb_int


class Viewer(SceneTree, ArmView, Overlays, Animations, StaticPage):
    """The Alpha 5 and its scene in meshcat.

    Args:
        robot: the loaded robot (default :func:`load_robot`).
        scene: the obstacles to draw (default: none). The viewer reads it, never changes it.
        server: ``True`` starts a meshcat server (a subprocess; its URL is printed and
            :meth:`url` returns it); ``False`` records the scene without a server (for
            :meth:`static_html` / :meth:`save_html`); a ``"tcp://..."`` string connects to a
            running server (``meshcat-server``).
        arm_color: one colour for the whole arm (0xRRGGBB or (r, g, b) in [0, 1]); default the
            URDF's materials.
        point_radius: radius of the marker drawn for a point obstacle [m].
        halfspace_extent: side of the square slab drawn for a half-space [m].
        q: the configuration to show first [rad] (default: the thesis's start, 5 90 125 0 deg).
        grid: show meshcat's ground grid and axes.
    """

    def __init__(
        self,
        robot: Robot | None = None,
        scene: Scene | None = None,
        *,
        server: bool | str = True,
        arm_color=None,
        point_radius: float = 0.008,  # [m]
        halfspace_extent: float = 1.0,  # [m]
        q=None,
        grid: bool = True,
    ):
        import meshcat  # imported here: the rest of the package never needs it
        import meshcat.animation
        import meshcat.commands
        import meshcat.geometry
        import meshcat.path
        import umsgpack

        self._mc = meshcat
        self._pack = umsgpack.packb
        if not (point_radius > 0 and halfspace_extent > 0):
            raise ViewerError(f"point_radius and halfspace_extent must be positive metres, got {point_radius}, {halfspace_extent}")
        self.robot = robot if robot is not None else load_robot()
        self.scene = scene if scene is not None else Scene()
        self.point_radius = float(point_radius)
        self.halfspace_extent = float(halfspace_extent)
        self.arm_color = None if arm_color is None else _rgb_int(arm_color)
        #: scene-tree path -> what was drawn there (the Python-side record).
        self.objects: dict[str, DrawnObject] = {}
        #: the last animation (None before :meth:`animate`).
        self.animation: AnimationRecord | None = None
        self.q: np.ndarray | None = None
        # the recorded meshcat scene: path -> packed set_object / properties / set_transform
        self._rec_objects: dict[str, bytes] = {}
        self._rec_props: dict[str, dict[str, bytes]] = {}
        self._rec_transforms: dict[str, bytes] = {}
        self._rec_animation: bytes | None = None
        self._kin = Kinematics(self.robot)
        self._full_data = self.robot.full_model.createData()
        self._visual = self.robot.full_visual_model
        self._visual_data = pin.GeometryData(self._visual)
        self._collision: CollisionModel | None = None
        self._window = None
        if server is True:
            self._window = meshcat.Visualizer().window  # prints the URL
        elif isinstance(server, str):
            self._window = meshcat.Visualizer(zmq_url=server).window
        elif server is not False:
            raise ViewerError(f"server must be True, False or a 'tcp://host:port' string, got {server!r}")
        self._set_camera()
        if not grid:
            self.set_property("/Grid", "visible", False)
            self.set_property("/Axes", "visible", False)
        self._draw_arm(ARM)
        self.draw_scene()
        self.set_configuration(np.radians([5.0, 90.0, 125.0, 0.0]) if q is None else q)
