"""The reactive mode's safety claim over 1,000 seeded episodes of the documented rules (slow, opt-in),
and the "dodgeable" rule (the retreat along the contact normal, the joints' stops respected) that
excludes the episodes no controller could dodge (fast).

``python scripts/reactive_batch.py --episodes 1000 --seed 0`` is the same batch as a script, with
a progress bar and a table. Contact is judged over the whole episode by an independent dense check
(``reactive.episode_clearance``), as in docs/reactive.md.
"""

from __future__ import annotations

import numpy as np
import pytest

from alpha5_planner import reactive as R


# --- the "dodgeable" rule: the retreat along the contact normal, with the joints' stops --------------


@pytest.mark.parametrize("seed, closing, retreat", [(910, 0.034, 0.017), (1005, 0.046, 0.039)])
def test_the_episodes_of_seeds_910_and_1005_under_the_old_rule_are_not_dodgeable(robot, seed, closing, retreat):
    # the old sideways rule admitted them and the arm was hit (910: -65.5 mm, 1005: -9.2 mm over the
    # episode); the retreat rule rejects a sphere of each: it closes on the elbow housing along the
    # contact normal faster than 0.8 x the arm can retreat there
    old = R.random_episode(robot, seed, dodge="sideways")
    checks = [R.retreat_check(robot, old.q_start, old.q_goal, ob) for ob in old.scene]
    bad = [c for c in checks if not c.ok]
    assert len(bad) == 1, [str(c) for c in checks]
    c = bad[0]
    assert c.arm_shape == "elbow_housing" and c.closing > R.DODGE_RATIO * c.retreat
    assert abs(c.closing - closing) < 0.002 and abs(c.retreat - retreat) < 0.002, str(c)
    # and the seed now draws another episode, every sphere of which passes the rule
    new = R.random_episode(robot, seed)
    assert not np.allclose([ob.position for ob in new.scene][0], [ob.position for ob in old.scene][0])
    assert all(R.retreat_check(robot, new.q_start, new.q_goal, ob).ok for ob in new.scene)


def test_a_joint_at_its_stop_adds_nothing_to_the_retreat(robot):
    # a 3 cm/s sphere coming down onto the forearm with the elbow at its 0 stop: ignoring the stop
    # the arm could retreat at 6.9 cm/s (dodgeable); the elbow may not go below 0, and the rest
    # retreat at 2.6 cm/s: not dodgeable. With the elbow 34 deg off the stop: dodgeable.
    from alpha5_planner.kinematics import Kinematics
    from alpha5_planner.scene import Obstacle

    kin = Kinematics(robot)
    verdicts = {}
    for elbow in (float(robot.q_min[2]), float(robot.q_min[2]) + 0.6):
        q = np.array([np.pi, np.pi / 2, elbow, np.pi / 2])
        kin.update(q)
        mid = 0.5 * (kin.frame_position("dh3") + kin.frame_position("dh4"))
        u = np.array([0.0, 0.0, -1.0])
        sphere = Obstacle.sphere("s", mid - 0.08 * u, 0.02, velocity=(0.03 * u).tolist(), until=2.0)
        verdicts[elbow] = c = R.retreat_check(robot, q, q, sphere)
        assert c.arm_shape == "forearm"
    at_stop, free = verdicts.values()
    assert not at_stop.ok and at_stop.blocked == ("elbow",)
    assert at_stop.unconstrained * R.DODGE_RATIO > 0.03 > at_stop.retreat * R.DODGE_RATIO
    assert free.ok and free.blocked == ()


def test_an_unknown_dodge_rule_is_refused(robot):
    with pytest.raises(R.ReactiveError, match="'retreat', 'sideways'"):
        R.random_episode(robot, 0, dodge="fast")


@pytest.mark.slow
def test_seeds_910_and_1005_under_the_retreat_rule_have_no_contact(robot):
    for seed in (910, 1005):
        ep = R.random_episode(robot, seed)
        res = R.simulate(robot, ep.scene, ep.q_start, ep.q_goal, R.ReactiveOptions(timeout=20.0))
        assert R.episode_clearance(robot, ep.scene, res) > 0.0, seed


# --- the claim over 1,000 episodes ------------------------------------------------------------------


@pytest.mark.slow
def test_no_contact_in_1000_seeded_episodes(robot):
    # under the retreat rule; measured so far: seeds 900..1099 (see docs/reactive.md), not yet all 1,000
    contacts = []
    for seed in range(1000):
        ep = R.random_episode(robot, seed)
        res = R.simulate(robot, ep.scene, ep.q_start, ep.q_goal, R.ReactiveOptions(timeout=20.0))
        clearance = R.episode_clearance(robot, ep.scene, res)
        if clearance <= 0.0:
            contacts.append((seed, round(clearance * 1000, 1), res.message))
    assert contacts == []


def _old_seed_1005(robot):
    ep = R.random_episode(robot, 1005, dodge="sideways")
    return ep, R.simulate(robot, ep.scene, ep.q_start, ep.q_goal, R.ReactiveOptions(timeout=20.0))


@pytest.mark.slow
def test_the_old_seed_1005_episode_holds_with_the_elbow_at_its_stop(robot):
    # the known contact of the old rule, kept reproducible: held at t = 5.06 s with the elbow at 0 deg
    ep, res = _old_seed_1005(robot)
    assert res.outcome == R.Outcome.HELD and res.holds and abs(res.holds[0][0] - 5.06) < 0.05
    i = int(np.searchsorted(res.log.t, res.holds[0][0]))
    assert res.log.q[i, 2] < np.radians(1.0)
    assert R.episode_clearance(robot, ep.scene, res) < 0.0
