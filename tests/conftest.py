"""Shared fixtures: the robot is loaded once per session (it is never mutated)."""

from __future__ import annotations

import numpy as np
import pytest

from alpha5_planner.robot import load_robot


@pytest.fixture(scope="session")
def robot():
    return load_robot()


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
