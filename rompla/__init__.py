"""RoMPLA: learn a motor skill from scratch by planning with a learned model, then track it.

The public API: plants (:class:`MujocoPlant`, :class:`MountainCarPlant`) behind the
:class:`Plant` interface, :class:`Task` and the registry :func:`make`; the learner
:class:`LWPR` and forward models; the planner :class:`BlindRRT`, phase 1 :class:`KiPLA`,
:func:`smooth`, :class:`GALMPC`; and the whole architecture, :func:`learn` -> a
:class:`Controller` that starts from any state (:class:`ReplanConfig`; :func:`load_controller`
reads one back).
"""

from rompla.control.controller import Controller, load_controller
from rompla.control.galmpc import GALMPC, GALMPCConfig
from rompla.control.genetic import GeneticOptimizer
from rompla.control.replanning import ReplanConfig
from rompla.control.smoothing import smooth
from rompla.learning.lwpr import LWPR
from rompla.learning.model import ForwardModel, LWPRModel, ModelStructure, TrueModel
from rompla.phases.closed_loop import ClosedLoopLearner, Phase2Config
from rompla.phases.episodes import evaluate, hold_spread, run_episode
from rompla.phases.evidence import model_errors, success_interval
from rompla.phases.kipla import KiPLA, KiPLAConfig
from rompla.phases.pipeline import learn, learn_phase1, load_model, new_model
from rompla.phases.settings import Settings, derive_settings, load_settings
from rompla.planning.blind_rrt import BlindRRT, BlindRRTConfig
from rompla.plants.base import Plant, ProcessNoise
from rompla.plants.cartpole import CartPoleEquations, CartPoleParams, cartpole_plant, cartpole_rate
from rompla.plants.dmc import DmControlPlant, SuiteGoal, make_suite, suite_score
from rompla.plants.gymnasium_env import GymnasiumPlant
from rompla.plants.model_plant import ModelErrors, ModelPlant
from rompla.plants.mountain_car import MountainCarParams, MountainCarPlant
from rompla.plants.mujoco_plant import MujocoPlant, StateVariable, model_path
from rompla.tasks.registry import TASKS, make
from rompla.tasks.task import Hold, Task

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
    "Hold",
    "KiPLA",
    "KiPLAConfig",
    "LWPRModel",
    "ModelErrors",
    "ModelPlant",
    "ModelStructure",
    "MountainCarParams",
    "MountainCarPlant",
    "MujocoPlant",
    "Phase2Config",
    "Plant",
    "ProcessNoise",
    "ReplanConfig",
    "Settings",
    "StateVariable",
    "SuiteGoal",
    "Task",
    "TrueModel",
    "cartpole_plant",
    "cartpole_rate",
    "derive_settings",
    "evaluate",
    "hold_spread",
    "learn",
    "learn_phase1",
    "load_controller",
    "load_model",
    "load_settings",
    "make",
    "make_suite",
    "model_errors",
    "model_path",
    "new_model",
    "run_episode",
    "smooth",
    "success_interval",
    "suite_score",
]
