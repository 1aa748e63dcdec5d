"""urdf/alpha5.srdf: generated, and in agreement with the collision model's own pair list."""

from __future__ import annotations

import itertools
import xml.etree.ElementTree as ET
from pathlib import Path

from alpha5_planner.urdf import srdf_text

ROOT = Path(__file__).resolve().parents[1]


def test_committed_srdf_is_the_generated_one():
    assert (ROOT / "urdf" / "alpha5.srdf").read_text() == srdf_text()


def test_disabled_link_pairs_are_exactly_those_without_a_checked_shape_pair(robot):
    """A link pair is disabled iff the collision model checks no shape pair between the two links
    (same joint in the planning model counts as not checked): nothing real is switched off, and
    nothing the project never checks is left on."""
    root = ET.fromstring(srdf_text())
    disabled = {frozenset((e.get("link1"), e.get("link2"))) for e in root.iter("disable_collisions")}
    reasons = {e.get("reason") for e in root.iter("disable_collisions")}
    assert reasons <= {"Adjacent", "Never", "Always"}
    objs = robot.collision_model.geometryObjects
    link = {g.name: robot.model.frames[g.parentFrame].name for g in objs}
    checked = {frozenset((link[objs[i].name], link[objs[j].name])) for i, j in robot.self_collision_pairs()}
    links = sorted(set(link.values()))
    all_pairs = {frozenset(p) for p in itertools.combinations(links, 2)}
    assert disabled == all_pairs - checked
    assert not disabled & checked
    # the arm group is the chain of the four planned joints
    (chain,) = root.find("group[@name='arm']").iter("chain")
    assert (chain.get("base_link"), chain.get("tip_link")) == ("base_link", "wrist_link")
