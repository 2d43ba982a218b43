"""Analyses of the tasks and of trained agents."""

from sb3_kwta.analysis.optimum import (
    OptimalRollout,
    PuddleOptimum,
    puddle_world_optimum,
    transition_tables,
)

__all__ = ["OptimalRollout", "PuddleOptimum", "puddle_world_optimum", "transition_tables"]
