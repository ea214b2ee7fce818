"""Plants: the interface every learner uses, and the systems behind it (MJCF models in MuJoCo, the
cart-pole and its equations, the mountain car, dm_control and Gymnasium environments)."""

from rompla.plants.base import Bounds, Plant, PlantBase, ProcessNoise
from rompla.plants.cartpole import CartPoleEquations, CartPoleParams, cartpole_plant
from rompla.plants.mountain_car import MountainCarParams, MountainCarPlant
from rompla.plants.mujoco_plant import MujocoPlant, StateVariable, model_path

__all__ = [
    "Bounds",
    "CartPoleEquations",
    "CartPoleParams",
    "MountainCarParams",
    "MountainCarPlant",
    "MujocoPlant",
    "Plant",
    "PlantBase",
    "ProcessNoise",
    "StateVariable",
    "cartpole_plant",
    "model_path",
]
