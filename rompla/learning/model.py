"""Forward models ``(state, action) -> next state`` that planners and controllers plan with.

A :class:`ForwardModel` predicts, for a batch of states and actions, the state one control period
later and a per-dimension confidence ``std`` (zero for a true model).  :class:`TrueModel` wraps
known equations, so planner and controller behaviour can be separated from model error.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Protocol, runtime_checkable

import numpy as np

from rompla.utils import check_finite, wrap_angles

__all__ = ["ForwardModel", "TrueModel", "check_model_inputs"]


@runtime_checkable
class ForwardModel(Protocol):
    """What planners and controllers know of the system.

    Attributes:
        state_dim, action_dim: sizes of state and action.
        dt: the control period a prediction spans, s.
        periodic: bool array (nx,), the angle dimensions (wrapped into [-pi, pi)).
    """

    state_dim: int
    action_dim: int
    dt: float
    periodic: np.ndarray

    def predict_next(
        self, states: np.ndarray, actions: np.ndarray, *, return_std: bool = False
    ) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """Next states (N, nx) for states (N, nx) and actions (N, nu); with ``return_std`` also
        the confidence (N, nx) in state units."""
        ...

    def update(
        self, states: np.ndarray, actions: np.ndarray, next_states: np.ndarray
    ) -> ForwardModel:
        """Learn from real transitions: states (T, nx), actions (T, nu), next_states (T, nx)."""
        ...


def check_model_inputs(
    model: ForwardModel, states: np.ndarray, actions: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``states`` (N, nx) and ``actions`` (N, nu) as float arrays; ValueError on bad shape/NaN."""
    states = np.asarray(states, dtype=float)
    actions = np.asarray(actions, dtype=float)
    if states.ndim != 2 or states.shape[1] != model.state_dim:
        raise ValueError(f"states must have shape (N, {model.state_dim}), got {states.shape}")
    if actions.ndim != 2 or actions.shape != (states.shape[0], model.action_dim):
        raise ValueError(
            f"actions must have shape ({states.shape[0]}, {model.action_dim}), got {actions.shape}"
        )
    check_finite(states, "states")
    check_finite(actions, "actions")
    return states, actions


class TrueModel:
    """Known equations as a :class:`ForwardModel` (zero confidence width, learns nothing).

    Args:
        transition: batched ``(states (N, nx), actions (N, nu)) -> next states (N, nx)``.
        state_dim, action_dim: sizes.
        dt: control period, s.
        periodic: angle dimensions, shape (nx,).
    """

    def __init__(
        self,
        transition: Callable[[np.ndarray, np.ndarray], np.ndarray],
        *,
        state_dim: int,
        action_dim: int,
        dt: float,
        periodic: np.ndarray,
    ) -> None:
        self.transition = transition
        self.state_dim = int(state_dim)
        self.action_dim = int(action_dim)
        self.dt = float(dt)
        self.periodic = np.asarray(periodic, bool)

    @classmethod
    def cartpole(cls, plant: object) -> TrueModel:
        """Eqs. 5-6 (RK4) with the constants of a MuJoCo cart-pole plant."""
        from rompla.cartpole import CartPoleEquations, CartPoleParams

        equations = CartPoleEquations(
            CartPoleParams.from_model(plant.model), dt=plant.dt, substeps=plant.frame_skip
        )
        return cls(
            equations.next_state,
            state_dim=4,
            action_dim=1,
            dt=plant.dt,
            periodic=plant.periodic,
        )

    @classmethod
    def of_plant(cls, plant: object) -> TrueModel:
        """A plant's own noise-free dynamics, one ``rollout`` step per prediction."""

        def transition(states: np.ndarray, actions: np.ndarray) -> np.ndarray:
            trajectories, _ = plant.rollout(states, actions[:, None, :])
            return trajectories[:, 1]

        return cls(
            transition,
            state_dim=plant.state_dim,
            action_dim=plant.action_dim,
            dt=plant.dt,
            periodic=plant.periodic,
        )

    def predict_next(
        self, states: np.ndarray, actions: np.ndarray, *, return_std: bool = False
    ) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        states, actions = check_model_inputs(self, states, actions)
        nxt = wrap_angles(self.transition(states, actions), self.periodic)
        return (nxt, np.zeros_like(nxt)) if return_std else nxt

    def update(self, states: np.ndarray, actions: np.ndarray, next_states: np.ndarray) -> TrueModel:
        return self
