"""RoMPLA: learn a motor skill from scratch by planning with a learned model, then track it.

The public API: plants (:class:`MujocoPlant`, :class:`MountainCarPlant`) behind the
:class:`Plant` interface, :class:`Task`, the task registry :func:`make`, and the cart-pole's
reference equations (:class:`CartPoleEquations`).
"""

from rompla.cartpole import CartPoleEquations, CartPoleParams, cartpole_rate
from rompla.mountain_car import MountainCarParams, MountainCarPlant
from rompla.plant import MujocoPlant, Plant, ProcessNoise, StateVariable
from rompla.registry import TASKS, cartpole_plant, make, model_path
from rompla.task import Task

__version__ = "0.1.0"

__all__ = [
    "TASKS",
    "CartPoleEquations",
    "CartPoleParams",
    "MountainCarParams",
    "MountainCarPlant",
    "MujocoPlant",
    "Plant",
    "ProcessNoise",
    "StateVariable",
    "Task",
    "cartpole_plant",
    "cartpole_rate",
    "make",
    "model_path",
]
