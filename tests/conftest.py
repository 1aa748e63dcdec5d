"""Shared fixtures: the robot is loaded once per session (it is never mutated)."""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import settings

from alpha5_planner.robot import load_robot

# Every randomised test is reproducible: hypothesis draws its examples from a fixed seed per test
# (derandomize), with no example database, so the same examples run on every machine and run, in
# CI and by default. A failing example it found is kept as an ``@example`` on the test. The
# "explore" profile (HYPOTHESIS_PROFILE=explore) searches with fresh randomness, to hunt for new ones.
settings.register_profile("derandomized", derandomize=True, database=None, deadline=None, print_blob=True)
settings.register_profile("explore", derandomize=False, deadline=None, print_blob=True)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "derandomized"))


@pytest.fixture(scope="session")
def robot():
    return load_robot()


@pytest.fixture(params=["compiled", "numpy"])
def scan(request, monkeypatch):
    """The certified advancement's bookkeeping: numba's ``collision._scan``, or its numpy twin
    ``_scan_py`` put in its place (what runs without numba, and what mutation testing can mutate:
    the compiled one is built from the source once). A test taking this fixture runs twice."""
    import alpha5_planner.collision.model as collision

    if request.param == "numpy":
        monkeypatch.setattr(collision, "_scan", collision._scan_py)
    else:
        assert hasattr(collision._scan, "py_func")  # numba is installed (dev extra): the compiled one
    return request.param


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
