"""The real transitions both phases learn from, and how a run on the plant teaches the model."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rompla.learning.model import ForwardModel

__all__ = ["TransitionBuffer", "learn_from_run", "learn_transitions", "run_transitions"]


@dataclass
class TransitionBuffer:
    """Every real transition seen, in order: states, actions and next states."""

    states: np.ndarray
    actions: np.ndarray
    next_states: np.ndarray

    @classmethod
    def empty(cls, state_dim: int, action_dim: int) -> TransitionBuffer:
        return cls(np.empty((0, state_dim)), np.empty((0, action_dim)), np.empty((0, state_dim)))

    def __len__(self) -> int:
        return len(self.states)

    @property
    def dims(self) -> tuple[int, int]:
        """(state_dim, action_dim)."""
        return self.states.shape[1], self.actions.shape[1]

    def extend(self, states: np.ndarray, actions: np.ndarray, next_states: np.ndarray) -> None:
        self.states = np.concatenate([self.states, states])
        self.actions = np.concatenate([self.actions, actions])
        self.next_states = np.concatenate([self.next_states, next_states])

    def replay(self, model: ForwardModel, passes: int, rng: np.random.Generator) -> None:
        """``passes`` more passes of ``model`` over every transition, each in a random order."""
        for _ in range(passes):
            order = rng.permutation(len(self))
            model.update(self.states[order], self.actions[order], self.next_states[order])

    def arrays(self, *, prefix: str = "") -> dict[str, np.ndarray]:
        """The buffer as named arrays, their names after ``prefix`` (for checkpoints);
        :meth:`from_arrays` inverts it."""
        named = {"states": self.states, "actions": self.actions, "next_states": self.next_states}
        return {prefix + name: array for name, array in named.items()}

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], *, prefix: str = "") -> TransitionBuffer:
        return cls(*(arrays[prefix + k] for k in ("states", "actions", "next_states")))


def learn_from_run(
    model: ForwardModel,
    data: TransitionBuffer,
    states: np.ndarray,
    actions: np.ndarray,
    *,
    valid: bool,
    replay_passes: int,
    rng: np.random.Generator,
) -> None:
    """Teach ``model`` a run on the plant (states (T+1, nx), actions (T, nu)), keep its
    transitions in ``data`` and replay all of ``data`` ``replay_passes`` more times
    (:func:`run_transitions`, :func:`learn_transitions`)."""
    learn_transitions(
        model,
        data,
        run_transitions(states, actions, valid=valid),
        replay_passes=replay_passes,
        rng=rng,
    )


def run_transitions(states: np.ndarray, actions: np.ndarray, *, valid: bool) -> TransitionBuffer:
    """The transitions of a run on the plant (states (T+1, nx), actions (T, nu)).

    When the run ended by leaving the valid region (``valid`` False) its last transition is
    left out: it is shaped by the rail, not by the free dynamics.
    """
    n = max(len(actions) if valid else len(actions) - 1, 0)
    return TransitionBuffer(states[:n], actions[:n], states[1 : n + 1])


def learn_transitions(
    model: ForwardModel,
    data: TransitionBuffer,
    new: TransitionBuffer,
    *,
    replay_passes: int,
    rng: np.random.Generator,
) -> None:
    """Teach ``model`` the transitions ``new`` in order, add them to ``data`` and replay all of
    ``data`` ``replay_passes`` more times; nothing without new transitions."""
    if len(new) == 0:
        return
    model.update(new.states, new.actions, new.next_states)
    data.extend(new.states, new.actions, new.next_states)
    data.replay(model, replay_passes, rng)
