"""A plant whose dynamics are a learned forward model: episodes in what the model believes.

Phase 2 runs its controller in it, under the learning noise, to judge whether the controller is
robust before spending real episodes proving it (:class:`~rompla.phases.closed_loop.Phase2Config`,
``imagined_episodes``).  Nothing here touches the real system.
"""

from __future__ import annotations

import numpy as np

from rompla.learning.model import ForwardModel
from rompla.plants.base import Plant, PlantBase, ProcessNoise

__all__ = ["ModelPlant"]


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
    """

    def __init__(
        self,
        model: ForwardModel,
        like: Plant,
        *,
        noise: ProcessNoise | None = None,
        rng: np.random.Generator | int | None = None,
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

    def _default_state(self) -> np.ndarray:
        return self._x.copy()

    def _get_state(self) -> np.ndarray:
        return self._x.copy()

    def _set_state(self, state: np.ndarray) -> None:
        self._x = np.array(state, dtype=float)

    def _advance(self, action: np.ndarray, disturbance: np.ndarray | None) -> None:
        push = action if disturbance is None else action + disturbance
        self._x = self.model.predict_next(self._x[None], push[None])[0]
