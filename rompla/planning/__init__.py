"""Kinodynamic planning over forward models."""

from rompla.planning.blind_rrt import BlindRRT, BlindRRTConfig, PlannerProgress, PlanResult, Tree
from rompla.planning.nearest import NearestIndex

__all__ = ["BlindRRT", "BlindRRTConfig", "NearestIndex", "PlanResult", "PlannerProgress", "Tree"]
