"""Visualisation: a logger protocol the learners call, and its Rerun implementation."""

from rompla.viz.logger import Logger, NullLogger

__all__ = ["Logger", "NullLogger"]
