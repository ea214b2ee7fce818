"""Feedback around a plan: a time-varying LQR on a forward model's linearisation along it.

The plan's states ``x*`` and actions ``u*`` are linearised through the model, ``x_{t+1} - x*_{t+1}
≈ A_t (x_t - x*_t) + B_t (u_t - u*_t)``, and a finite-horizon Riccati recursion in the task's
metric gives gains ``K_t``.  Executing ``u_t = clip(u*_t - K_t (x_t - x*_t))`` keeps the plant near
the plan where the open-loop actions alone would let a chaotic system drift off it, and it costs
nothing where the plant follows the plan anyway (the feedback is then zero).

:class:`GoalRegulator` is the same feedback around a point: the goal held by the steady action
the model says holds it (gravity's torque on an arm), for regulation that needs one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rompla.learning.model import ForwardModel
from rompla.utils import check_finite, wrap_angles

__all__ = ["GoalRegulator", "PlanTracker", "TrackingConfig", "linearise", "lqr_gains"]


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


class GoalRegulator:
    """LQR feedback to a goal state from a model's linearisation there.

    The steady action ``u*`` is the one the model says keeps the goal where it is (the least
    weighted one-period drift, by Gauss-Newton steps inside the action bounds); the gain is
    the finite-horizon LQR's first over ``periods`` periods of the model's linearisation at
    ``(goal, u*)``, in the metric of :class:`TrackingConfig`.  Where the model has the goal
    unstable and ``u*`` nonzero (an arm held against gravity), this is the regulation a
    search of random action blocks finds only roughly.

    Args:
        model: the forward model.
        goal: (nx,) the state to hold.
        weights: (nx,) the task's metric; angles wrap by ``model.periodic``.
        action_low, action_high: (nu,) the action bounds.
        periods: the horizon of the Riccati recursion, control periods (>= 1).
        config: the metric's action weight and the difference step.

    Raises:
        ValueError: a goal of the wrong shape, ``periods < 1``, or a model whose prediction
            at the goal is not finite.

    Attributes:
        action_star_: (nu,) the steady action.
        steady_fraction_: its :meth:`fraction` (0 for a pole balanced upright; near 1 for a
            hold at a motor's limit).
        gain_: (nu, nx) the feedback gain.
        A_, B_: the linearisation at ``(goal, action_star_)``, (nx, nx) and (nx, nu).
    """

    def __init__(
        self,
        model: ForwardModel,
        goal: np.ndarray,
        *,
        weights: np.ndarray,
        action_low: np.ndarray,
        action_high: np.ndarray,
        periods: int,
        config: TrackingConfig | None = None,
    ) -> None:
        self.config = cfg = config or TrackingConfig()
        self.goal = np.asarray(goal, float)
        if self.goal.shape != (model.state_dim,):
            raise ValueError(f"goal must have shape ({model.state_dim},), got {self.goal.shape}")
        if int(periods) != periods or periods < 1:
            raise ValueError(f"periods must be an integer >= 1, got {periods!r}")
        self.periodic = np.asarray(model.periodic, bool)
        self.low, self.high = np.asarray(action_low, float), np.asarray(action_high, float)
        weights = np.asarray(weights, float)
        half = 0.5 * (self.high - self.low)
        # a dimension the metric ignores is still differenced, at one unit's step
        state_step = cfg.step / np.where(weights > 0, weights, 1.0)
        action_step = cfg.step * half

        def linear(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            A, B = linearise(
                model, self.goal[None], u[None], state_step=state_step, action_step=action_step
            )
            if not (np.all(np.isfinite(A)) and np.all(np.isfinite(B))):
                raise ValueError(f"the model's linearisation at the goal {self.goal} is not finite")
            return A[0], B[0]

        u = 0.5 * (self.low + self.high)
        for _ in range(_STEADY_ITERATIONS):
            nxt = model.predict_next(self.goal[None], u[None])[0]
            drift = wrap_angles(nxt - self.goal, self.periodic)
            check_finite(drift, "the model's prediction at the goal")
            _, B = linear(u)
            du = np.linalg.lstsq(weights[:, None] * B, -weights * drift, rcond=None)[0]
            u = np.clip(u + du, self.low, self.high)
        self.action_star_ = u
        self.steady_fraction_ = self.fraction(u)
        self.A_, self.B_ = linear(u)
        R = np.diag(cfg.action_weight / half**2)
        A = np.broadcast_to(self.A_, (int(periods), *self.A_.shape))
        B = np.broadcast_to(self.B_, (int(periods), *self.B_.shape))
        self.gain_ = lqr_gains(A, B, np.diag(weights**2), R)[0]

    def fraction(self, action: np.ndarray) -> float:
        """The largest of an action's (nu,) distances from the middle of the action range, each
        in its dimension's half-range."""
        half = 0.5 * (self.high - self.low)
        return float(
            np.max(np.abs(np.asarray(action, float) - 0.5 * (self.low + self.high)) / half)
        )

    def action(self, state: np.ndarray) -> np.ndarray:
        """The action (nu,) at ``state`` (nx,), clipped to the bounds."""
        return self._feedback(wrap_angles(np.asarray(state, float) - self.goal, self.periodic))

    def _feedback(self, error: np.ndarray) -> np.ndarray:
        return np.clip(self.action_star_ - self.gain_ @ error, self.low, self.high)

    def plan(self, state: np.ndarray, periods: int) -> np.ndarray:
        """The actions (periods, nu) of the feedback from ``state`` (nx,) along the
        linearisation's own prediction (clipped actions, so a saturated start is planned as
        applied)."""
        error = wrap_angles(np.asarray(state, float) - self.goal, self.periodic)
        actions = np.empty((int(periods), len(self.action_star_)))
        for t in range(int(periods)):
            actions[t] = self._feedback(error)
            error = self.A_ @ error + self.B_ @ (actions[t] - self.action_star_)
        return actions


# Gauss-Newton steps to the steady action: the model is smooth in the action near the goal,
# so a few reach its least drift.
_STEADY_ITERATIONS = 5
