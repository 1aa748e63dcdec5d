"""The reactive mode's safety claim over 1,000 seeded episodes of the documented rules (slow, opt-in).

``python scripts/reactive_batch.py --episodes 1000 --seed 0`` is the same batch as a script, with
a progress bar and a table. Contact is judged over the whole episode by an independent dense check
(``reactive.episode_clearance``), as in docs/reactive.md.
"""

from __future__ import annotations

import numpy as np
import pytest

from alpha5_planner import reactive as R


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="seed 910 (held at 1.30 s, -65.5 mm): the sphere closes on the upper arm near "
                   "the shoulder axis at 3.3 cm/s where the arm retreats at most 1.4 cm/s (docs/reactive.md); "
                   "measured: 1 contact in seeds 0..999")
def test_no_contact_in_1000_seeded_episodes(robot):
    contacts = []
    for seed in range(1000):
        ep = R.random_episode(robot, seed)
        res = R.simulate(robot, ep.scene, ep.q_start, ep.q_goal, R.ReactiveOptions(timeout=20.0))
        clearance = R.episode_clearance(robot, ep.scene, res)
        if clearance <= 0.0:
            contacts.append((seed, round(clearance * 1000, 1), res.message))
    assert contacts == []


def _seed_1005(robot):
    ep = R.random_episode(robot, 1005)
    return ep, R.simulate(robot, ep.scene, ep.q_start, ep.q_goal, R.ReactiveOptions(timeout=20.0))


@pytest.mark.slow
@pytest.mark.xfail(strict=True, reason="seed 1005: the sphere pins the arm with its elbow at the 0-degree stop, where "
                   "the retreat along the contact normal is about 1 cm/s against the sphere's 3.6 cm/s; the rules' "
                   "dodge test ignores the joint stops (docs/reactive.md)")
def test_seed_1005_has_no_contact(robot):
    ep, res = _seed_1005(robot)
    assert R.episode_clearance(robot, ep.scene, res) > 0.0


@pytest.mark.slow
def test_seed_1005_holds_with_the_elbow_at_its_stop(robot):
    # the physical reason of the known contact: held at t = 5.06 s with the elbow at 0 deg
    _, res = _seed_1005(robot)
    assert res.outcome == R.Outcome.HELD and res.holds and abs(res.holds[0][0] - 5.06) < 0.05
    i = int(np.searchsorted(res.log.t, res.holds[0][0]))
    assert res.log.q[i, 2] < np.radians(1.0)
