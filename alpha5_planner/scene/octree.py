"""Obstacles from sensors: a point cloud held as a Coal octree (the files, the octree, the arm's own
points removed; :func:`~alpha5_planner.scene.pointcloud.pointcloud_obstacle` builds an obstacle of one).

A scene obstacle ``type = "pointcloud"`` reads its points from a file (``.npy`` N x 3, or ASCII
``.ply`` / ``.pcd``), in the obstacle's frame (``position`` / ``rpy``: the sensor's pose in the
arm's base frame, default the base frame itself), and holds them as a ``coal.OcTree`` of
``resolution`` [m] (an occupied voxel wherever a point falls). The octree is an ordinary Coal
geometry: the collision model, the planners, the potential fields and the reactive mode use it
like any other obstacle.

A sonar or camera on the vehicle also sees the arm. :func:`remove_arm_points` drops the points
within the arm's collision shapes plus a margin at the configuration the cloud was taken at; in
a scene file, ``q = [base, shoulder, elbow, wrist]`` (radians) and ``self_margin`` (metres,
default 0.01) ask for it when the cloud is loaded::

    [[obstacles]]
    name = "sonar"
    type = "pointcloud"
    file = "tank_scan.npy"       # relative to the scene file
    resolution = 0.01
    q = [0.09, 1.57, 2.18, 0.0]  # the arm when the scan was taken: its own points are removed
"""

from __future__ import annotations

from pathlib import Path

import coal
import numpy as np

from ..exceptions import SceneError

DEFAULT_SELF_MARGIN = 0.01  # [m]
#: Most points a cloud file may hold (its header's count, or a .npy's shape, is checked before
#: anything is allocated): 2 million points are 48 MB as floats and an octree of seconds to build.
MAX_POINTS = 2_000_000
#: Largest point cloud file read [bytes] (an ASCII point is 20-40 bytes: 2 million fit).
MAX_FILE_BYTES = 200_000_000


def _check_count(path, n) -> int:
    if not (isinstance(n, int) and 0 <= n <= MAX_POINTS):
        raise SceneError(f"point cloud file {str(path)!r} declares {n} points; at most {MAX_POINTS:,} are read "
                         f"(scene.octree.MAX_POINTS): downsample it (e.g. a voxel grid at the octree's resolution)")
    return n


def _npy_count(path: Path) -> int:
    with open(path, "rb") as f:
        version = np.lib.format.read_magic(f)
        read = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
        shape, _, _ = read(f, max_header_size=100_000)
    return _check_count(path, int(shape[0]) if len(shape) else 1)


def read_points(path) -> np.ndarray:
    """(N, 3) float points from ``.npy``, ASCII ``.ply`` or ASCII ``.pcd`` [file units]."""
    path = Path(path)
    if not path.is_file():
        raise SceneError(f"point cloud file {str(path)!r} does not exist")
    suffix = path.suffix.lower()
    size = path.stat().st_size
    if size > MAX_FILE_BYTES:
        raise SceneError(f"point cloud file {str(path)!r} is {size:,} bytes; at most {MAX_FILE_BYTES:,} are read "
                         f"(scene.octree.MAX_FILE_BYTES): downsample it")
    try:
        if suffix == ".npy":
            _npy_count(path)
            pts = np.load(path, allow_pickle=False)
        elif suffix == ".ply":
            pts = _read_ply(path)
        elif suffix == ".pcd":
            pts = _read_pcd(path)
        else:
            raise SceneError(f"point cloud file {str(path)!r}: unknown format {suffix!r}; use .npy (N x 3), .ply or .pcd (ASCII)")
    except SceneError:
        raise
    except Exception as e:  # numpy's and our parsers' errors, as one clear message
        raise SceneError(f"cannot read point cloud file {str(path)!r}: {e}") from e
    pts = np.asarray(pts, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
        raise SceneError(f"point cloud file {str(path)!r} must hold N x 3 points, got shape {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise SceneError(f"point cloud file {str(path)!r} has non-finite points")
    return pts


def _read_ply(path: Path) -> np.ndarray:
    lines = path.read_text(errors="replace").splitlines()
    if not lines or lines[0].strip() != "ply":
        raise SceneError(f"{path}: not a PLY file (first line must be 'ply')")
    n, props, fmt, in_vertex, end = None, [], None, False, None
    for i, line in enumerate(lines[1:], start=1):
        w = line.split()
        if not w:
            continue
        if w[0] == "format":
            fmt = w[1]
        elif w[0] == "element":
            in_vertex = w[1] == "vertex"
            if in_vertex:
                n = _check_count(path, int(w[2]))
        elif w[0] == "property" and in_vertex:
            props.append(w[-1])
        elif w[0] == "end_header":
            end = i
            break
    if fmt != "ascii":
        raise SceneError(f"{path}: only ASCII PLY is read (format {fmt!r}); convert with e.g. open3d or meshlab")
    if n is None or end is None or not {"x", "y", "z"} <= set(props):
        raise SceneError(f"{path}: PLY header needs 'element vertex N' with properties x, y, z and 'end_header'")
    ix = [props.index(c) for c in "xyz"]
    rows = [lines[end + 1 + k].split() for k in range(n)]
    return np.array([[float(r[j]) for j in ix] for r in rows])


def _read_pcd(path: Path) -> np.ndarray:
    lines = path.read_text(errors="replace").splitlines()
    fields, n, start = None, None, None
    for i, line in enumerate(lines):
        w = line.split()
        if not w or w[0].startswith("#"):
            continue
        key = w[0].upper()
        if key == "FIELDS":
            fields = w[1:]
        elif key == "POINTS":
            n = _check_count(path, int(w[1]))
        elif key == "DATA":
            if w[1].lower() != "ascii":
                raise SceneError(f"{path}: only ASCII PCD is read (DATA {w[1]}); convert with e.g. pcl_convert_pcd_ascii_binary")
            start = i + 1
            break
    if fields is None or n is None or start is None or not {"x", "y", "z"} <= set(fields):
        raise SceneError(f"{path}: PCD header needs FIELDS with x y z, POINTS N and DATA ascii")
    ix = [fields.index(c) for c in "xyz"]
    rows = [r.split() for r in lines[start:start + n] if r.strip()]
    if len(rows) < n or any(len(r) != len(fields) for r in rows):
        short = next((k for k, r in enumerate(rows) if len(r) != len(fields)), len(rows))
        raise SceneError(
            f"{path}: truncated PCD: the header says POINTS {n} of {len(fields)} fields, but point {short} "
            f"{'is missing' if short == len(rows) else f'has {len(rows[short])} values'}"
        )
    pts = np.array([[float(r[j]) for j in ix] for r in rows])
    return pts[np.all(np.isfinite(pts), axis=1)]  # PCD marks missing points with nan


#: Farthest a point may be from its cloud's origin, in voxels: Coal's octree (octomap) addresses a
#: voxel by a 16-bit key per axis, 2^15 voxels either side of the origin; a point beyond that is
#: stored under a wrapped key and the first distance query dies with SIGSEGV. A margin below 2^15.
MAX_OCTREE_VOXELS = 32000


def make_octree(points, resolution: float) -> coal.OcTree:
    """A Coal octree with a voxel of ``resolution`` [m] occupied at every point.

    Refuses (SceneError) a point more than :data:`MAX_OCTREE_VOXELS` voxels from the origin along
    any axis (``resolution * 32000``: 320 m at 1 cm), which the octree cannot hold."""
    if not (np.isfinite(resolution) and resolution > 0):
        raise SceneError(f"a point cloud's resolution must be a positive number of metres, got {resolution!r}")
    pts = np.ascontiguousarray(np.asarray(points, dtype=float))
    far = float(np.max(np.abs(pts))) if pts.size else 0.0
    if not far <= MAX_OCTREE_VOXELS * resolution:
        raise SceneError(
            f"a point cloud's point is {far:.6g} m from its origin along an axis, {far / resolution:.0f} voxels of "
            f"{resolution:g} m; the octree holds points within {MAX_OCTREE_VOXELS} voxels "
            f"({MAX_OCTREE_VOXELS * resolution:g} m at this resolution): check the file's units ('scale') and the "
            "sensor pose ('position'), or use a coarser 'resolution'"
        )
    return coal.makeOctree(pts, float(resolution))


def arm_distance(robot, q, points, shapes=None) -> np.ndarray:
    """Distance of each world point (M, 3) from the arm's collision shapes at ``q`` [m] (negative inside).

    Exact for the arm's capsules and boxes, vectorised (no Coal call per point). ``shapes``: only
    the shapes of these names (default all).
    """
    import pinocchio as pin

    points = np.atleast_2d(np.asarray(points, dtype=float))
    gm = robot.collision_model
    data, gdata = robot.model.createData(), pin.GeometryData(gm)
    pin.updateGeometryPlacements(robot.model, data, gm, gdata, np.asarray(q, dtype=float))
    best = np.full(len(points), np.inf)
    for g, M in zip(gm.geometryObjects, gdata.oMg):
        if shapes is not None and g.name not in shapes:
            continue
        local = (points - M.translation) @ M.rotation  # into the shape's frame
        shape = g.geometry
        if isinstance(shape, coal.Capsule):
            z = np.clip(local[:, 2], -shape.halfLength, shape.halfLength)
            d = np.linalg.norm(local - np.c_[np.zeros((len(z), 2)), z], axis=1) - shape.radius
        elif isinstance(shape, coal.Box):
            e = np.abs(local) - np.asarray(shape.halfSide)
            d = np.linalg.norm(np.maximum(e, 0.0), axis=1) + np.minimum(e.max(axis=1), 0.0)
        elif isinstance(shape, coal.Sphere):
            d = np.linalg.norm(local, axis=1) - shape.radius
        else:  # pragma: no cover - the arm has capsules and boxes only
            raise TypeError(f"arm shape {g.name} of type {type(shape).__name__} is not handled")
        best = np.minimum(best, d)
    return best


def remove_arm_points(robot, q, points, margin: float = DEFAULT_SELF_MARGIN) -> tuple[np.ndarray, int]:
    """The world points farther than ``margin`` [m] from the arm at ``q``, and how many were removed."""
    keep = arm_distance(robot, q, points) > margin
    return points[keep], int((~keep).sum())


def pointcloud_geometry(spec: dict, name: str, base_dir, position, rotation, scale=1.0):
    """The octree of a ``pointcloud`` obstacle table (see the module docstring); updates ``spec``.
    ``scale``: metres per file unit, as the scene parsed it (> 0: one number, or [sx, sy, sz])."""
    path = Path(spec["file"])
    if not path.is_absolute() and base_dir is not None:
        path = Path(base_dir) / path
    try:
        resolution = float(spec["resolution"])
    except (TypeError, ValueError) as e:
        raise SceneError(f"obstacle {name!r}: field 'resolution' must be a number of metres, got {spec['resolution']!r}") from e
    if not (np.isfinite(resolution) and 0.001 <= resolution <= 0.5):
        raise SceneError(f"obstacle {name!r}: field 'resolution' must be between 0.001 and 0.5 m, got {resolution!r}")
    pts = read_points(path) * np.asarray(scale, dtype=float)
    removed = 0
    if "q" in spec:
        from ..robot import load_robot

        robot = load_robot()
        try:
            q = robot.check_q(spec["q"], name=f"obstacle {name!r}: field 'q'")
        except Exception as e:
            raise SceneError(str(e)) from e
        margin = float(spec.get("self_margin", DEFAULT_SELF_MARGIN))
        if not (np.isfinite(margin) and margin >= 0):
            raise SceneError(f"obstacle {name!r}: field 'self_margin' must be a distance >= 0 m, got {spec.get('self_margin')!r}")
        world = pts @ np.asarray(rotation).T + np.asarray(position)
        world, removed = remove_arm_points(robot, q, world, margin)
        pts = (world - np.asarray(position)) @ np.asarray(rotation)
    if len(pts) == 0:
        raise SceneError(f"obstacle {name!r}: no points left in {str(path)!r} after removing the arm's own")
    spec["file"] = str(path)
    spec["_points_removed"] = removed
    spec["_points"] = int(len(pts))
    try:
        return make_octree(pts, resolution)
    except SceneError as e:
        raise SceneError(f"obstacle {name!r} ({str(path)!r}): {e}") from None


__all__ = ["read_points", "make_octree", "arm_distance", "remove_arm_points", "pointcloud_geometry"]
