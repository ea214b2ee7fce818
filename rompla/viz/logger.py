"""The logger protocol: what learners may report, with no dependency on a viewer."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import numpy as np

__all__ = ["Logger", "NullLogger", "split_at_wraps"]


class Logger(Protocol):
    """Receives what a run produces; :class:`NullLogger` drops it all at no cost."""

    def log_run(
        self,
        path: str,
        times: np.ndarray,
        states: np.ndarray,
        actions: np.ndarray,
        *,
        state_names: Sequence[str],
        action_names: Sequence[str],
    ) -> None:
        """A state/action time series: times (T+1,), states (T+1, nx), actions (T, nu)."""

    def log_scene(self, path: str, times: np.ndarray, scene: object) -> None:
        """An animation of the plant: its geoms posed at each of ``times`` (T,), a
        :class:`~rompla.plants.mujoco_plant.Scene` of T frames."""

    def log_kipla_iteration(
        self, record: object, plan: object, execution: object, *, task: object, dt: float
    ) -> None:
        """One KiPLA iteration: its record, plan (with tree) and open-loop execution."""

    def log_reference(
        self, times: np.ndarray, raw: np.ndarray, smoothed: np.ndarray, *, task: object
    ) -> None:
        """The phase-1 trajectory (T+1, nx) and the smoothed reference made of it (Fig. 6)."""

    def log_phase2_episode(self, episode: object, record: object, *, task: object) -> None:
        """One phase-2 episode: its summary (tracking MSE, Fig. 15) and its record."""

    def log_replan(self, episode: int, choice: object, reference: object, *, task: object) -> None:
        """How phase-2 episode ``episode`` began away from the references: its
        :class:`~rompla.control.replanning.StartChoice` (with the planner's tree) and the
        reference it tracks (``.states`` (K+1, nx))."""

    def log_replan_ahead(self, episode: int, plans: Sequence[object], *, task: object) -> None:
        """The re-plans ahead of phase-2 episode ``episode``, after tracking diverged: each
        planner's :class:`~rompla.planning.blind_rrt.PlanResult` (tree and path), in order."""

    def close(self) -> None:
        """Flush and close the recording."""


class NullLogger:
    """A logger that records nothing."""

    def log_run(self, *args: object, **kwargs: object) -> None:
        pass

    def log_scene(self, *args: object, **kwargs: object) -> None:
        pass

    def log_kipla_iteration(self, *args: object, **kwargs: object) -> None:
        pass

    def log_reference(self, *args: object, **kwargs: object) -> None:
        pass

    def log_phase2_episode(self, *args: object, **kwargs: object) -> None:
        pass

    def log_replan(self, *args: object, **kwargs: object) -> None:
        pass

    def log_replan_ahead(self, *args: object, **kwargs: object) -> None:
        pass

    def close(self) -> None:
        pass


def split_at_wraps(points: np.ndarray, periodic: np.ndarray, *, jump: float = np.pi) -> list:
    """Break a polyline (T, 2) where a periodic coordinate wraps (jumps by more than ``jump``),
    so that an angle passing through +-pi is not drawn as a line across the plot."""
    if len(points) < 2 or not np.any(periodic):
        return [points]
    wraps = np.any(np.abs(np.diff(points[:, periodic], axis=0)) > jump, axis=1)
    cuts = np.flatnonzero(wraps) + 1
    return [piece for piece in np.split(points, cuts) if len(piece) > 1]
