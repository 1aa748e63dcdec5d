"""The benchmark's scenes and queries: :mod:`alpha5_planner.queries`, re-exported here.

They are a room of their own (``batch`` names its scenes with them too); this module keeps
``alpha5_planner.benchmark.queries`` working for the benchmark's code, the scripts and notebooks.
"""

from __future__ import annotations

from ..queries import *  # noqa: F401,F403
from ..queries import __all__  # noqa: F401
