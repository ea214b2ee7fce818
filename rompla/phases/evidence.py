"""What phase 2's stop rule weighs before it calls a task solved, and how a rate is reported.

A success rate measured over a few episodes is reported with its Wilson score interval
(:func:`success_interval`).  The stop rule's imagined episodes run in the learned model, which
is optimistic where it is wrong; :func:`model_errors` measures how wrong it is on the real
transitions, and :class:`~rompla.plants.model_plant.ModelErrors` turns those errors into the
model's local bias, which the imagined episodes add to its predictions.
"""

from __future__ import annotations

import numpy as np
from scipy.stats import binomtest

from rompla.learning.model import ForwardModel
from rompla.utils import wrap_angles

__all__ = ["CONFIDENCE", "model_errors", "success_interval"]

CONFIDENCE = 0.95


def success_interval(
    successes: int, trials: int, *, confidence: float = CONFIDENCE
) -> tuple[float, float]:
    """The Wilson score interval of a success rate (no continuity correction).

    Args:
        successes: episodes that succeeded, ``0 <= successes <= trials``.
        trials: episodes run, ``>= 1``.
        confidence: the interval's coverage, in (0, 1).

    Returns:
        ``(low, high)``, both in [0, 1].

    Raises:
        ValueError: counts out of range, or a confidence outside (0, 1).
    """
    if int(trials) != trials or int(successes) != successes:
        raise ValueError(f"successes and trials must be whole numbers, got {successes}, {trials}")
    if trials < 1 or not 0 <= successes <= trials:
        raise ValueError(f"need 0 <= successes <= trials and trials >= 1, got {successes}/{trials}")
    if not 0 < confidence < 1:
        raise ValueError(f"confidence must be in (0, 1), got {confidence}")
    ci = binomtest(int(successes), int(trials)).proportion_ci(
        confidence_level=confidence, method="wilson"
    )
    return float(ci.low), float(ci.high)


def model_errors(
    model: ForwardModel, states: np.ndarray, actions: np.ndarray, next_states: np.ndarray
) -> np.ndarray:
    """The model's one-step errors on real transitions: ``next - predict_next(state, action)``.

    Args:
        model: the forward model (its ``periodic`` dimensions are wrapped, if it has them).
        states: (T, nx).
        actions: (T, nu).
        next_states: (T, nx), what the real system did.

    Returns:
        (T, nx), in state units; angle differences wrapped to [-pi, pi).

    Raises:
        ValueError: shapes that do not agree.
    """
    states, next_states = np.asarray(states, float), np.asarray(next_states, float)
    if next_states.shape != states.shape:
        raise ValueError(f"next_states must have shape {states.shape}, got {next_states.shape}")
    if states.shape[0] == 0:
        return np.empty_like(states)
    predicted = model.predict_next(states, np.asarray(actions, float))
    periodic = getattr(model, "periodic", np.zeros(states.shape[1], bool))
    return wrap_angles(next_states - predicted, periodic)
