"""Planners: one module per family, each registered by name in :data:`alpha5_planner.planning.PLANNERS`."""
