"""Every link's sphere set contains its real collision shape (collision.spheres): by dense sampling
of the real shape's surface (points Coal confirms are on the shape), by the construction's geometry
(spacing and radii), and the union reaches no farther than the excess it reports."""

from __future__ import annotations

import coal
import numpy as np
import pytest

from alpha5_planner.collision.spheres import MAX_EXCESS, arm_spheres, box_spheres, capsule_spheres, shape_spheres


def _surface(shape, rng, n):
    """n points on the shape's surface in its own frame, and a few of the construction's tightest."""
    if isinstance(shape, coal.Capsule):
        h, r = float(shape.halfLength), float(shape.radius)
        m = n // 2
        phi = rng.uniform(0, 2 * np.pi, m)
        side = np.c_[r * np.cos(phi), r * np.sin(phi), rng.uniform(-h, h, m)]
        u = rng.normal(size=(n - m, 3))
        u /= np.linalg.norm(u, axis=1)[:, None]
        caps = r * u
        caps[:, 2] = np.abs(caps[:, 2]) * np.where(rng.uniform(size=n - m) < 0.5, 1, -1)
        caps[:, 2] += np.sign(caps[:, 2]) * h  # each hemisphere on its end
        c, _, _ = capsule_spheres(h, r)
        mid = (c[:-1, 2] + c[1:, 2]) / 2  # halfway between two centres: the farthest from both
        ring = np.linspace(0, 2 * np.pi, 16, endpoint=False)
        tight = np.array([[r * np.cos(t), r * np.sin(t), z] for z in mid for t in ring]).reshape(-1, 3)
        return np.vstack([side, caps, tight])
    if isinstance(shape, coal.Box):
        a = np.asarray(shape.halfSide, dtype=float)
        pts = rng.uniform(-a, a, (n, 3))
        axis = rng.integers(0, 3, n)
        pts[np.arange(n), axis] = a[axis] * np.where(rng.uniform(size=n) < 0.5, 1, -1)
        corners = np.array(np.meshgrid(*[[-x, x] for x in a], indexing="ij")).reshape(3, -1).T
        return np.vstack([pts, corners])
    raise AssertionError(f"unexpected shape {type(shape).__name__}")


def _coal_distance(shape, pts):
    point, req, res = coal.Sphere(1e-9), coal.DistanceRequest(), coal.DistanceResult()
    out = []
    for p in pts:
        res.clear()
        out.append(coal.distance(point, coal.Transform3s(np.eye(3), p), shape, coal.Transform3s(), req, res))
    return np.array(out)


def test_every_links_sphere_set_contains_its_real_shape(robot, rng):
    """For every collision shape of the arm: 20,000 points of the real shape's surface (Coal
    says they are on it) and its tightest points (between two capsule centres, the box corners),
    placed in the joint's frame, each lie inside some ball of the link's set; so does the inside
    (a point inside is inside a ball that contains the surface around it: checked on 2,000)."""
    objs = list(robot.collision_model.geometryObjects)
    sets = arm_spheres(robot.collision_model)
    assert [s.name for s in sets] == [g.name for g in objs]
    for g, s in zip(objs, sets):
        local = _surface(g.geometry, rng, 20000)
        on = _coal_distance(g.geometry, local[::50])
        assert np.all(np.abs(on) < 1e-6), g.name  # the sampled points are the real shape's surface
        inside = local[:2000] * rng.uniform(0, 1, (2000, 1))  # towards the shape's centre: inside it
        R, t = np.asarray(g.placement.rotation), np.asarray(g.placement.translation)
        for pts in (local, inside):
            world = pts @ R.T + t
            d = np.linalg.norm(world[:, None, :] - s.centres[None, :, :], axis=2) - s.radii[None, :]
            assert np.all(d.min(axis=1) <= 1e-12), g.name
        assert s.joint == g.parentJoint and s.excess <= MAX_EXCESS + 1e-12


@pytest.mark.parametrize("h, r", [(0.075, 0.02), (0.0231, 0.02), (0.0, 0.02), (0.3, 0.005), (0.01, 0.05)])
def test_capsule_construction_covers_the_tube_by_its_geometry(h, r):
    """The geometric argument: centres on the segment from -h to +h, spacing s, every radius at
    least sqrt(r^2 + (s/2)^2) (so the tube and both caps are covered), excess as reported."""
    for e in (0.001, 0.002, 0.005):
        c, R, excess = capsule_spheres(h, r, e)
        z = c[:, 2]
        assert np.all(c[:, :2] == 0) and z[0] == pytest.approx(-h) and z[-1] == pytest.approx(h)
        s = np.diff(z).max() if len(z) > 1 else 0.0
        assert np.all(R >= np.sqrt(r**2 + (s / 2) ** 2) - 1e-15) and np.all(R >= r)
        assert excess == pytest.approx(R.max() - r) and excess <= e + 1e-12


@pytest.mark.parametrize("a", [(0.006, 0.015, 0.045), (0.02, 0.02, 0.02), (0.1, 0.01, 0.03)])
def test_box_construction_covers_the_box_by_its_geometry(a, rng):
    """The cells tile the box (centres on a regular grid whose outer cells end on the faces) and
    each ball is the cell's circumscribed ball; random points of the box each lie in a ball; the
    union reaches no farther from the box than the excess (points on the balls' surfaces)."""
    a = np.asarray(a)
    for e in (0.002, 0.005):
        c, R, excess = box_spheres(a, e)
        n = np.array([len(np.unique(np.round(c[:, i], 12))) for i in range(3)])
        assert len(c) == n.prod()
        half = a / n
        for i in range(3):
            u = np.unique(np.round(c[:, i], 12))
            assert u.min() - half[i] == pytest.approx(-a[i]) and u.max() + half[i] == pytest.approx(a[i])
            np.testing.assert_allclose(np.diff(u), 2 * half[i], atol=1e-12)
        assert np.all(R >= np.linalg.norm(half) - 1e-15) and excess <= e + 1e-12
        pts = rng.uniform(-a, a, (2000, 3))
        d = np.linalg.norm(pts[:, None, :] - c[None], axis=2) - R[None]
        assert np.all(d.min(axis=1) <= 1e-12)
        u = rng.normal(size=(1500, 3))
        u /= np.linalg.norm(u, axis=1)[:, None]
        k = rng.integers(0, len(c), 1500)
        outer = c[k] + R[k, None] * u
        beyond = np.linalg.norm(np.maximum(np.abs(outer) - a, 0.0), axis=1)  # distance to the box
        assert beyond.max() <= excess + 1e-12


def test_shapes_without_a_sphere_set_are_refused():
    with pytest.raises(ValueError, match="no sphere set"):
        shape_spheres(coal.Cylinder(0.01, 0.1))
    with pytest.raises(ValueError):
        capsule_spheres(0.1, 0.0)
    with pytest.raises(ValueError):
        box_spheres([0.1, 0.0, 0.1])
