"""A plant whose dynamics are a learned forward model: episodes in what the model believes.

Phase 2 runs its controller in it, under the learning noise and the model's own measured errors
(:class:`ModelErrors`), to judge whether the controller is robust before it calls the task solved
(:class:`~rompla.phases.closed_loop.Phase2Config`, ``imagined_episodes``).  Nothing here touches
the real system.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rompla.learning.model import ForwardModel
from rompla.plants.base import Plant, PlantBase, ProcessNoise
from rompla.utils import wrap_angles

__all__ = ["ModelErrors", "ModelPlant"]


NEIGHBOURS_PER_COEFFICIENT = 10
RIDGE = 1e-6  # relative, on the fit's slopes: only so that neighbours in a line fit at all


@dataclass(frozen=True)
class ModelErrors:
    """A model's one-step errors on real transitions, for a :class:`ModelPlant` to add.

    At every step the error is estimated where the plant is: a linear fit of the measured
    errors on state and action over the ``10 * (1 + nx + nu)`` nearest measured transitions
    (``weights`` and ``action_weights`` the metric, angles wrapped), evaluated at the plant's
    state and action.  That is the model's local bias, with the noise of the measurements
    averaged out: a model that underrates an instability errs in proportion to the angle, and
    the fit sees it where single errors are mostly noise.  Each episode of a
    :class:`ModelPlant` adds ``z`` times the noise of a mean of the neighbours' errors (their
    residual spread over ``sqrt(k)``; ``z`` one standard normal draw per state dimension and
    episode), so that each is one model the measurements allow.  (The intercept's own standard
    error grows without bound where the fit extrapolates, and drawn from it the dreams failed
    controllers that held.)  The estimate is clipped to the range of the measured errors.

    Attributes:
        states: (R, nx) the real states the errors were measured at.
        actions: (R, nu) the actions applied there.
        errors: (R, nx) real next state minus the model's prediction, in state units
            (:func:`~rompla.phases.evidence.model_errors`).
        weights: (nx,) the metric of the states (e.g. the task's weights).
        action_weights: (nu,) the metric of the actions (e.g. 1 / their half-ranges).
    """

    states: np.ndarray
    actions: np.ndarray
    errors: np.ndarray
    weights: np.ndarray
    action_weights: np.ndarray

    def __post_init__(self) -> None:
        values = {name: np.asarray(getattr(self, name), float) for name in _ERROR_FIELDS}
        states, actions, errors = values["states"], values["actions"], values["errors"]
        if errors.ndim != 2 or len(errors) == 0 or states.shape != errors.shape:
            raise ValueError(
                f"states and errors must share a shape (R >= 1, nx), got {states.shape} and "
                f"{errors.shape}"
            )
        if actions.ndim != 2 or len(actions) != len(errors):
            raise ValueError(f"actions must have shape ({len(errors)}, nu), got {actions.shape}")
        for name, size in (("weights", states.shape[1]), ("action_weights", actions.shape[1])):
            if values[name].shape != (size,):
                raise ValueError(f"{name} must have shape ({size},), got {values[name].shape}")
        for name, value in values.items():
            if not np.all(np.isfinite(value)):
                raise ValueError(f"ModelErrors.{name} must be finite")
            object.__setattr__(self, name, value)

    @property
    def neighbours(self) -> int:
        """Measured transitions each estimate is fitted on."""
        coefficients = 1 + self.states.shape[1] + self.actions.shape[1]
        return min(len(self.errors), NEIGHBOURS_PER_COEFFICIENT * coefficients)

    def estimate(
        self, state: np.ndarray, action: np.ndarray, periodic: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """The error's local estimate at ``state`` (nx,) and ``action`` (nu,), and its spread
        (see the class docstring), each (nx,)."""
        gaps = np.hstack(
            [
                wrap_angles(self.states - state, periodic) * self.weights,
                (self.actions - action) * self.action_weights,
            ]
        )
        k = self.neighbours
        near = np.argpartition(np.sum(gaps**2, axis=1), k - 1)[:k]
        x = np.hstack([np.ones((k, 1)), gaps[near]])
        xtx = x.T @ x
        ridge = RIDGE * np.diag(xtx) + RIDGE**2
        ridge[0] = 0.0  # the intercept, the estimate itself, is not shrunk
        beta = np.linalg.solve(xtx + np.diag(ridge), x.T @ self.errors[near])
        dof = max(k - x.shape[1], 1)
        residual = np.sqrt(np.sum((self.errors[near] - x @ beta) ** 2, axis=0) / dof)
        return beta[0], residual / np.sqrt(k)

    def bounded(self, error: np.ndarray) -> np.ndarray:
        """``error`` (nx,) clipped to the range of the measured errors."""
        return np.clip(error, self.errors.min(axis=0), self.errors.max(axis=0))


_ERROR_FIELDS = ("states", "actions", "errors", "weights", "action_weights")


class ModelPlant(PlantBase):
    """The :class:`~rompla.plants.base.Plant` interface over ``model.predict_next``.

    Names, bounds, the control period and what counts as valid are the real plant's.  The force
    noise is added to the clipped action, which is what a force disturbance on an actuated
    degree of freedom is to a model that takes the actuator's force as its input.

    Args:
        model: the forward model; its ``dt`` must be the plant's.
        like: the real plant it stands in for.
        noise: process noise (``force_std`` in the actuators' units); off by default.
        rng: seeds the noise.
        errors: the model's measured errors, whose local estimate is added to its predictions
            (None: none); ``rng`` draws how far from the estimate this plant's model is.
    """

    def __init__(
        self,
        model: ForwardModel,
        like: Plant,
        *,
        noise: ProcessNoise | None = None,
        rng: np.random.Generator | int | None = None,
        errors: ModelErrors | None = None,
    ) -> None:
        if (model.state_dim, model.action_dim) != (like.state_dim, like.action_dim):
            raise ValueError(
                f"the model maps {model.state_dim} states and {model.action_dim} actions, the "
                f"plant has {like.state_dim} and {like.action_dim}"
            )
        if not np.isclose(model.dt, like.dt):
            raise ValueError(f"the model's dt {model.dt} is not the plant's {like.dt}")
        self.model = model
        for name in ("state_names", "action_names", "dt"):
            setattr(self, name, getattr(like, name))
        for name in ("periodic", "state_low", "state_high", "action_low", "action_high"):
            setattr(self, name, np.array(getattr(like, name)))
        self._init_noise(noise, rng)
        self._x = np.clip(np.zeros(self.state_dim), self.state_low, self.state_high)
        if errors is not None and errors.errors.shape[1] != self.state_dim:
            raise ValueError(
                f"errors of {errors.errors.shape[1]} state dimensions for {self.state_dim}"
            )
        if errors is not None and errors.actions.shape[1] != self.action_dim:
            raise ValueError(f"errors of {errors.actions.shape[1]} actions for {self.action_dim}")
        self.errors = errors
        # how many standard errors of the estimate this episode's model is off (ModelErrors)
        self.error_draw = None if errors is None else self._rng.standard_normal(self.state_dim)

    def _default_state(self) -> np.ndarray:
        return self._x.copy()

    def _get_state(self) -> np.ndarray:
        return self._x.copy()

    def _set_state(self, state: np.ndarray) -> None:
        self._x = np.array(state, dtype=float)

    def _advance(self, action: np.ndarray, disturbance: np.ndarray | None) -> None:
        push = action if disturbance is None else action + disturbance
        error = None if self.errors is None else self._error(action)
        self._x = self.model.predict_next(self._x[None], push[None])[0]
        if error is not None:
            self._x = self.wrap(self._x + error)

    def _error(self, action: np.ndarray) -> np.ndarray:
        """This episode's model's error at the current state and ``action`` (ModelErrors)."""
        estimate, std = self.errors.estimate(self._x, action, self.periodic)
        return self.errors.bounded(estimate + self.error_draw * std)
