"""Kinodynamic planning over forward models (paper section III): Blind-RRT and its nearest-neighbour
index."""

from rompla.planning.blind_rrt import BlindRRT, BlindRRTConfig, PlannerProgress, PlanResult, Tree
from rompla.planning.nearest import NearestIndex

__all__ = ["BlindRRT", "BlindRRTConfig", "NearestIndex", "PlanResult", "PlannerProgress", "Tree"]
