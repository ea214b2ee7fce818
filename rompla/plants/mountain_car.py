"""The continuous mountain car (Moore 1990; the paper's Fig. 5) as an analytic plant.

Discrete-time equations of the classic benchmark: with a in [-1, 1],
``v' = clip(v + power * a - 0.0025 cos(3 p), -v_max, v_max)``, ``p' = clip(p + v', p_min, p_max)``,
and an inelastic wall at ``p_min``.  One control period is one time unit of the equations
(``dt = 1``), so ``v`` is in position units per period.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rompla.plants.base import PlantBase, ProcessNoise

__all__ = ["MountainCarParams", "MountainCarPlant"]


@dataclass(frozen=True)
class MountainCarParams:
    """Constants of the continuous mountain car."""

    power: float = 0.0015
    gravity: float = 0.0025
    position_low: float = -1.2
    position_high: float = 0.6
    max_speed: float = 0.07
    max_action: float = 1.0
    start_position: float = -0.5


class MountainCarPlant(PlantBase):
    """The mountain car behind the :class:`~rompla.plants.base.Plant` interface.

    State ``(position, velocity)``; action ``(force,)`` in ``[-1, 1]``.  Every state in the box is
    valid: the left wall stops the car, it does not end the run.

    Args:
        params: the constants.
        noise: process noise (``force_std`` in action units); off by default.
        rng: seed or generator for the noise.
    """

    def __init__(
        self,
        params: MountainCarParams | None = None,
        *,
        noise: ProcessNoise | None = None,
        rng: np.random.Generator | int | None = None,
    ) -> None:
        self.params = params or MountainCarParams()
        p = self.params
        self.state_names = ("position", "velocity")
        self.action_names = ("force",)
        self.periodic = np.zeros(2, bool)
        self.state_low = np.array([p.position_low, -p.max_speed])
        self.state_high = np.array([p.position_high, p.max_speed])
        self.action_low = np.array([-p.max_action])
        self.action_high = np.array([p.max_action])
        self.dt = 1.0
        self._init_noise(noise, rng)
        self._x = self._default_state()

    def _default_state(self) -> np.ndarray:
        return np.array([self.params.start_position, 0.0])

    def _get_state(self) -> np.ndarray:
        return self._x.copy()

    def _set_state(self, state: np.ndarray) -> None:
        self._x = np.array(state, dtype=float)

    def transition(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """The equations, batched: states (..., 2), actions (..., 1) -> next states (..., 2)."""
        p = self.params
        position, velocity = states[..., 0], states[..., 1]
        velocity = velocity + actions[..., 0] * p.power - p.gravity * np.cos(3 * position)
        velocity = np.clip(velocity, -p.max_speed, p.max_speed)
        position = np.clip(position + velocity, p.position_low, p.position_high)
        velocity = np.where((position <= p.position_low) & (velocity < 0), 0.0, velocity)
        return np.stack([position, velocity], axis=-1)

    def _advance(self, action: np.ndarray, disturbance: np.ndarray | None) -> None:
        push = action if disturbance is None else action + disturbance
        self._x = self.transition(self._x, push)

    def _rollout(self, starts: np.ndarray, controls: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        out = np.empty((starts.shape[0], controls.shape[1] + 1, 2))
        out[:, 0] = starts
        for t in range(controls.shape[1]):
            out[:, t + 1] = self.transition(out[:, t], controls[:, t])
        return out, np.ones(out.shape[:2], bool)
