"""The state reference GAL-MPC tracks, and the choice of the point on it to track (Fig. 7)."""

from __future__ import annotations

import numpy as np

from rompla.tasks.task import Task
from rompla.utils import check_finite

__all__ = ["ReferenceTracker"]


class ReferenceTracker:
    """A reference trajectory and, per control step, the reference point nearest the state.

    The nearest point (task metric with ``weights``, angles wrapped) is searched only in a window
    ahead of the current index, which never decreases.  After the reference's end the goal is the
    target.

    Args:
        task: metric, goal region and angle dimensions.
        times: shape (K+1,), strictly increasing, s.
        states: shape (K+1, nx).
        dt: the control period, s.
        horizon_steps: how many control periods :meth:`targets` looks ahead.
        weights: metric weights (nx,).
        search_window: how far ahead of the current index the nearest point is searched, s.
        advance_tolerance: when the state is within this (weighted metric) of the point one
            control period ahead, the index advances at least to it, so that selection cannot
            stall short of the end on a reference the state follows.
        finish_in_goal: once the state is in the goal region the index jumps to the end.

    Attributes:
        times, states: the reference, angles wrapped.
        index: the selected index.
        point: the selected reference state, (nx,).

    Raises:
        ValueError: shapes, non-finite values or times that do not increase.
    """

    def __init__(
        self,
        task: Task,
        times: np.ndarray,
        states: np.ndarray,
        *,
        dt: float,
        horizon_steps: int,
        weights: np.ndarray,
        search_window: float,
        advance_tolerance: float,
        finish_in_goal: bool,
    ) -> None:
        times = np.asarray(times, dtype=float)
        states = np.asarray(states, dtype=float)
        if times.ndim != 1 or times.size < 1:
            raise ValueError(f"reference_times must have shape (K+1,), got {times.shape}")
        if states.shape != (times.size, task.state_dim):
            raise ValueError(
                f"reference_states must have shape ({times.size}, {task.state_dim}), "
                f"got {states.shape}"
            )
        check_finite(times, "reference_times")
        check_finite(states, "reference_states")
        if np.any(np.diff(times) <= 0):
            raise ValueError("reference_times must be strictly increasing")
        self.task, self.dt, self.weights = task, float(dt), weights
        self.times, self.states = times, task.difference(states, 0.0)
        self.advance_tolerance, self.finish_in_goal = advance_tolerance, finish_in_goal
        self.last = times.size - 1
        self._precompute(horizon_steps, search_window)
        self.reset()

    def _precompute(self, horizon_steps: int, search_window: float) -> None:
        times, n = self.times, self.times.size
        eps = 1e-9 * self.dt
        nxt = np.searchsorted(times, times + self.dt - eps, side="left")
        self._next_index = np.clip(np.maximum(nxt, np.arange(n) + 1), 0, n - 1)
        end = np.searchsorted(times, times + search_window + eps, side="right")
        self._window_end = np.maximum(end, self._next_index + 1)  # exclusive
        ahead = times[:, None] + self.dt * np.arange(1, horizon_steps + 1)[None]  # (n, T)
        idx = np.clip(np.searchsorted(times, ahead - eps, side="left"), 0, n - 1)
        targets = self.states[idx]  # (n, T, nx)
        targets[ahead > times[-1] + eps] = np.asarray(self.task.goal, float)
        self._targets = targets

    def reset(self, *, index: int = 0) -> ReferenceTracker:
        """Start of an episode: back to the first point (or to point ``index``)."""
        if not 0 <= index <= self.last:
            raise ValueError(f"reference index must be in [0, {self.last}], got {index}")
        self.index = int(index)
        self.point = self.states[self.index].copy()
        self._selected = False  # no selection yet in this episode
        return self

    def distance(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """The weighted, angle-wrapped distance of states (..., nx); shape (...)."""
        return np.linalg.norm(self.task.difference(a, b) * self.weights, axis=-1)

    def select(self, state: np.ndarray) -> int:
        """Select the point to track from ``state`` (nx,); returns its index."""
        i = self.index
        if i < self.last:
            if self.finish_in_goal and self.task.is_goal(state):
                j = self.last
            else:
                window = self.states[i : self._window_end[i]]
                dist = self.distance(window, state)
                j = i + int(np.argmin(dist))
                # Time has passed since the last selection: on a reference the state follows
                # (within advance_tolerance of the next point) advance at least to it.
                ahead = self._next_index[i]
                if self._selected and dist[ahead - i] <= self.advance_tolerance:
                    j = max(j, ahead)
            self.index = i = j
            self.point = self.states[i].copy()
        self._selected = True
        return i

    def targets(self, index: int) -> np.ndarray:
        """The reference ahead of ``index``, one state per control period, then the goal;
        shape (horizon_steps, nx)."""
        return self._targets[index]
