"""Tasks: what to learn on a plant (start, goal, metric, sampling box), and the built-in ones."""

from rompla.tasks.registry import TASKS, make, register
from rompla.tasks.task import Task

__all__ = ["TASKS", "Task", "make", "register"]
