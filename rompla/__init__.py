"""RoMPLA: learn a motor skill from scratch by planning with a learned model, then track it.

The public API: plants (:class:`MujocoPlant`, :class:`MountainCarPlant`) behind the
:class:`Plant` interface, :class:`Task` and the registry :func:`make`; the learner
:class:`LWPR` and forward models; the planner :class:`BlindRRT`, phase 1 :class:`KiPLA`,
:func:`smooth`, :class:`GALMPC`; and the whole architecture, :func:`learn` -> a
:class:`Controller` (:func:`load_controller` reads one back).
"""

from rompla.cartpole import CartPoleEquations, CartPoleParams, cartpole_rate
from rompla.closed_loop import (
    ClosedLoopLearner,
    Controller,
    Phase2Config,
    evaluate,
    load_controller,
)
from rompla.control.galmpc import GALMPC, GALMPCConfig, run_episode
from rompla.control.genetic import GeneticOptimizer
from rompla.dmc import DmControlPlant, SuiteGoal, make_suite, suite_score
from rompla.gymnasium_env import GymnasiumPlant
from rompla.kipla import KiPLA, KiPLAConfig
from rompla.learning.lwpr import LWPR
from rompla.learning.model import ForwardModel, LWPRModel, ModelStructure, TrueModel
from rompla.mountain_car import MountainCarParams, MountainCarPlant
from rompla.pipeline import learn, learn_phase1, load_model, new_model
from rompla.planning.blind_rrt import BlindRRT, BlindRRTConfig
from rompla.planning.smoothing import smooth
from rompla.plant import MujocoPlant, Plant, ProcessNoise, StateVariable
from rompla.registry import TASKS, cartpole_plant, make, model_path
from rompla.task import Task

__version__ = "0.1.0"

__all__ = [
    "GALMPC",
    "LWPR",
    "TASKS",
    "BlindRRT",
    "BlindRRTConfig",
    "CartPoleEquations",
    "CartPoleParams",
    "ClosedLoopLearner",
    "Controller",
    "DmControlPlant",
    "ForwardModel",
    "GALMPCConfig",
    "GeneticOptimizer",
    "GymnasiumPlant",
    "KiPLA",
    "KiPLAConfig",
    "LWPRModel",
    "ModelStructure",
    "MountainCarParams",
    "MountainCarPlant",
    "MujocoPlant",
    "Phase2Config",
    "Plant",
    "ProcessNoise",
    "StateVariable",
    "SuiteGoal",
    "Task",
    "TrueModel",
    "cartpole_plant",
    "cartpole_rate",
    "evaluate",
    "learn",
    "learn_phase1",
    "load_controller",
    "load_model",
    "make",
    "make_suite",
    "model_path",
    "new_model",
    "run_episode",
    "smooth",
    "suite_score",
]
