"""Feedback around a plan: a time-varying LQR on a forward model's linearisation along it.

The plan's states ``x*`` and actions ``u*`` are linearised through the model, ``x_{t+1} - x*_{t+1}
≈ A_t (x_t - x*_t) + B_t (u_t - u*_t)``, and a finite-horizon Riccati recursion in the task's
metric gives gains ``K_t``.  Executing ``u_t = clip(u*_t - K_t (x_t - x*_t))`` keeps the plant near
the plan where the open-loop actions alone would let a chaotic system drift off it, and it costs
nothing where the plant follows the plan anyway (the feedback is then zero).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rompla.learning.model import ForwardModel
from rompla.utils import wrap_angles

__all__ = ["PlanTracker", "TrackingConfig", "linearise", "lqr_gains"]


@dataclass(frozen=True)
class TrackingConfig:
    """Options of :class:`PlanTracker`.

    Attributes:
        action_weight: the cost of a full-range action relative to a unit of state error in
            the task's metric (``R = action_weight · diag(1 / half_range²)``, ``Q = diag(w²)``).
        step: the finite-difference step, as a fraction of each state's metric unit
            (``1 / w``) and of each action's half-range.
    """

    action_weight: float = 0.1
    step: float = 1e-3

    def __post_init__(self) -> None:
        if not self.action_weight > 0:
            raise ValueError(f"action_weight must be > 0, got {self.action_weight}")
        if not 0 < self.step < 1:
            raise ValueError(f"step must be in (0, 1), got {self.step}")


def linearise(
    model: ForwardModel,
    states: np.ndarray,
    actions: np.ndarray,
    *,
    state_step: np.ndarray,
    action_step: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """The model's one-period Jacobians at each (state, action), by central differences in
    one batched prediction.

    Args:
        model: the forward model.
        states: (T, nx).
        actions: (T, nu).
        state_step, action_step: (nx,) and (nu,), the difference steps.

    Returns:
        ``A`` (T, nx, nx) and ``B`` (T, nx, nu), differences of angles wrapped.
    """
    states, actions = np.asarray(states, float), np.asarray(actions, float)
    (t, nx), nu = states.shape, actions.shape[1]
    n = nx + nu
    steps = np.concatenate([state_step, action_step])
    delta = np.concatenate([np.diag(steps), -np.diag(steps)])  # (2n, n)
    inputs = np.concatenate([states, actions], axis=1)[:, None, :] + delta[None]  # (T, 2n, n)
    inputs = inputs.reshape(-1, n)
    nxt = model.predict_next(inputs[:, :nx], inputs[:, nx:]).reshape(t, 2, n, nx)
    jac = wrap_angles(nxt[:, 0] - nxt[:, 1], model.periodic) / (2 * steps)[None, :, None]
    jac = np.swapaxes(jac, 1, 2)  # (T, nx, n): d next / d input
    return jac[:, :, :nx], jac[:, :, nx:]


def lqr_gains(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Gains ``K_t`` (T, nu, nx) of the finite-horizon LQR of ``sum x'Qx + u'Ru`` (the last
    state weighted by ``Q`` too), by the backward Riccati recursion."""
    P = Q.copy()
    gains = np.empty((A.shape[0], B.shape[2], A.shape[1]))
    for t in range(A.shape[0] - 1, -1, -1):
        a, b = A[t], B[t]
        bp = b.T @ P
        gains[t] = np.linalg.solve(R + bp @ b, bp @ a)
        P = Q + a.T @ P @ (a - b @ gains[t])
        P = 0.5 * (P + P.T)
    return gains


class PlanTracker:
    """Time-varying LQR feedback around a plan, from the model that planned it.

    Args:
        model: the forward model the plan was made with.
        states: the plan's states, (T+1, nx).
        actions: the plan's actions, (T, nu).
        weights: (nx,) the task's metric (``Task.weights``); angles wrap by ``model.periodic``.
        action_low, action_high: (nu,) the action bounds, which every action is clipped to.
        config: options.

    Attributes:
        gains_: (T, nu, nx), the feedback gain of each period.
    """

    def __init__(
        self,
        model: ForwardModel,
        states: np.ndarray,
        actions: np.ndarray,
        *,
        weights: np.ndarray,
        action_low: np.ndarray,
        action_high: np.ndarray,
        config: TrackingConfig | None = None,
    ) -> None:
        self.config = config or TrackingConfig()
        self.states = np.asarray(states, float)
        self.actions = np.asarray(actions, float)
        if self.states.ndim != 2 or self.states.shape != (len(self.actions) + 1, model.state_dim):
            raise ValueError(
                f"states must have shape (T + 1, {model.state_dim}) for actions of shape "
                f"(T, {model.action_dim}); got {self.states.shape} and {self.actions.shape}"
            )
        self.periodic = np.asarray(model.periodic, bool)
        self.low, self.high = np.asarray(action_low, float), np.asarray(action_high, float)
        weights = np.asarray(weights, float)
        half = 0.5 * (self.high - self.low)
        self.gains_ = np.zeros((len(self.actions), model.action_dim, model.state_dim))
        if len(self.actions):
            A, B = linearise(
                model,
                self.states[:-1],
                self.actions,
                state_step=self.config.step / weights,
                action_step=self.config.step * half,
            )
            R = np.diag(self.config.action_weight / half**2)
            self.gains_ = lqr_gains(A, B, np.diag(weights**2), R)

    def __len__(self) -> int:
        return len(self.actions)

    def action(self, t: int, state: np.ndarray) -> np.ndarray:
        """The action (nu,) of period ``t`` at ``state`` (nx,)."""
        error = wrap_angles(np.asarray(state, float) - self.states[t], self.periodic)
        return np.clip(self.actions[t] - self.gains_[t] @ error, self.low, self.high)
