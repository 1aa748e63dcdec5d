"""Search pieces for descent planners: Wolfe line search, local-minimum detection, random walk."""

from .linesearch import LineSearchResult, wolfe_line_search
from .minima import ProgressMonitor, RiseCounter
from .walk import random_walk

__all__ = ["LineSearchResult", "wolfe_line_search", "ProgressMonitor", "RiseCounter", "random_walk"]
