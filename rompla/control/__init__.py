"""Closed-loop control (paper section V-B): the reference smoothing, the genetic optimizer, GAL-MPC
and the controller RoMPLA learns."""

from rompla.control.controller import Controller, load_controller
from rompla.control.galmpc import GALMPC, MODES, GALMPCConfig
from rompla.control.genetic import GeneticOptimizer, OptimizeResult
from rompla.control.smoothing import make_reference, smooth

__all__ = [
    "GALMPC",
    "MODES",
    "Controller",
    "GALMPCConfig",
    "GeneticOptimizer",
    "OptimizeResult",
    "load_controller",
    "make_reference",
    "smooth",
]
