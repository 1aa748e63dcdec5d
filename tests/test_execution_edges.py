"""Edges of the execution check and the setpoint schedule (alpha5_planner.execution,
alpha5_planner.bridge.schedule): exact boundaries, which limit wins, what each message says.

Pure and fast (no pty, no arm): the mutation-testing selection of both modules
(scripts/mutate.py keys ``execution`` and ``schedule``) together with tests/test_execution.py.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from alpha5_planner import params as P
from alpha5_planner.exceptions import ExecutionError
from alpha5_planner.execution import LEAD_RANGE, RATE_RANGE, build_schedule, check_rate_lead
from alpha5_planner.trajectory import Trajectory, time_parameterize

D = np.radians
Q_HOME = D([270.0, 90.0, 125.0, 90.0])


def toppra(path, fraction=0.9):
    return time_parameterize(np.asarray(path, float), v_max=P.V_MAX * fraction)


@pytest.mark.parametrize("rate", [RATE_RANGE[0], RATE_RANGE[1], 10, 60])
@pytest.mark.parametrize("lead", [LEAD_RANGE[0], LEAD_RANGE[1], 0])
def test_rate_and_lead_at_the_ends_of_their_ranges_are_accepted(rate, lead):
    assert RATE_RANGE == (10.0, 60.0) and LEAD_RANGE == (0.0, 0.3)
    check_rate_lead(rate, lead)
    s = build_schedule(toppra([Q_HOME, Q_HOME + D([10, 0, 0, 0])]), rate, lead)
    assert s.rate_hz == float(rate) and s.lead == float(lead) and s.period == pytest.approx(1.0 / rate)


@pytest.mark.parametrize("rate, lead, what", [(math.nextafter(10.0, 0), 0.1, "rate"), (math.nextafter(60.0, 99), 0.1, "rate"),
                                              (50.0, math.nextafter(0.3, 1), "lead"), (50.0, -1e-12, "lead"),
                                              ("50", 0.1, "rate"), (50.0, "0.1", "lead"), (None, 0.1, "rate")])
def test_rate_and_lead_just_outside_their_ranges_are_refused_naming_which(rate, lead, what):
    with pytest.raises(ExecutionError) as e:
        check_rate_lead(rate, lead)
    msg = str(e.value)
    assert msg.startswith(f"{what} {rate if what == 'rate' else lead!r}")
    assert ("[10, 60] Hz" if what == "rate" else "[0, 0.3] s") in msg
