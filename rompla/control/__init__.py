"""Closed-loop control: the genetic optimizer and GAL-MPC (paper section V-B-2)."""

from rompla.control.galmpc import GALMPC, MODES, EpisodeRecord, GALMPCConfig, run_episode
from rompla.control.genetic import GeneticOptimizer, OptimizeResult

__all__ = [
    "GALMPC",
    "MODES",
    "EpisodeRecord",
    "GALMPCConfig",
    "GeneticOptimizer",
    "OptimizeResult",
    "run_episode",
]
