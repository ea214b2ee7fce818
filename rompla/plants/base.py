"""The plant interface: the only way learners and planners touch the "real" system.

A plant has a state vector with named, possibly periodic dimensions, a bounded action, a control
period ``dt``, a valid region (e.g. the cart-pole's rail), seeded process noise, a single ``step``
and a batched, noise-free ``rollout``.  :class:`PlantBase` holds the input checks, noise and
validity every concrete plant shares.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np

from rompla.utils import as_rng, check_finite, wrap_angles

__all__ = ["BOUND_NAMES", "Bounds", "Plant", "PlantBase", "ProcessNoise"]


@dataclass(frozen=True)
class ProcessNoise:
    """Seeded process noise, off by default.

    Attributes:
        force_std: standard deviation of a Gaussian disturbance added, every control period, to
            the generalised force of each actuated degree of freedom, in the actuator's force
            units (N for the cart-pole): a scalar, or one value per actuator.  It is not
            limited by the actuator range: it is the environment pushing, not the controller.
        state_std: standard deviation of Gaussian noise added to the state after each control
            period (a scalar or one value per state dimension), in state units.
    """

    force_std: float | tuple[float, ...] = 0.0
    state_std: float | tuple[float, ...] = 0.0

    def __post_init__(self) -> None:
        for name in ("force_std", "state_std"):
            value = getattr(self, name)
            std = np.asarray(value, dtype=float)
            if std.ndim > 1 or not np.all(np.isfinite(std)) or np.any(std < 0):
                raise ValueError(
                    f"{name} must be finite and >= 0, a scalar or one value per dimension; "
                    f"got {value!r}"
                )
            if std.ndim == 1:  # hashable, as a frozen dataclass's fields should be
                object.__setattr__(self, name, tuple(float(v) for v in std))

    @property
    def forced(self) -> bool:
        """Whether any actuator is disturbed."""
        return bool(np.any(np.asarray(self.force_std) > 0))


@runtime_checkable
class Plant(Protocol):
    """What every learner, planner and controller may know about a system.

    Attributes:
        state_names: names of the state dimensions, in state-vector order.
        periodic: bool array of shape (nx,), True for angles kept in [-pi, pi).
        state_low, state_high: arrays of shape (nx,), the valid region (``±inf`` where unbounded).
        action_names: names of the action dimensions.
        action_low, action_high: arrays of shape (nu,), the action bounds.
        dt: control period in seconds (one ``step``).

    Two capabilities are optional, and used when a plant has them (:class:`PlantBase` has
    both): ``noise`` and ``set_noise(ProcessNoise | None)``, for phase 2's learning noise;
    ``ended``, True once the system ended the run by itself (an episode stops there).
    """

    state_names: tuple[str, ...]
    action_names: tuple[str, ...]
    periodic: np.ndarray
    state_low: np.ndarray
    state_high: np.ndarray
    action_low: np.ndarray
    action_high: np.ndarray
    dt: float

    @property
    def state_dim(self) -> int: ...

    @property
    def action_dim(self) -> int: ...

    @property
    def state(self) -> np.ndarray: ...

    def reset(self, state: np.ndarray | None = None, *, seed: int | None = None) -> np.ndarray: ...

    def step(self, action: np.ndarray) -> tuple[np.ndarray, bool]: ...

    def rollout(self, states: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]: ...

    def is_valid(self, states: np.ndarray) -> np.ndarray: ...


@dataclass(frozen=True, eq=False)
class Bounds:
    """What a plant allows, as planners and controllers take it: the action bounds and the valid
    state region (e.g. the cart-pole's rail).

    Attributes:
        action_low, action_high: shape (nu,), finite, ``action_low <= action_high``.
        state_low, state_high: shape (nx,), ``±inf`` where unbounded, ``state_low <= state_high``.

    Raises:
        ValueError: wrong shapes, non-finite action bounds, NaN or crossed bounds.
    """

    action_low: np.ndarray
    action_high: np.ndarray
    state_low: np.ndarray
    state_high: np.ndarray

    def __post_init__(self) -> None:
        for low, high in (("action_low", "action_high"), ("state_low", "state_high")):
            lo, hi = (np.array(getattr(self, name), dtype=float) for name in (low, high))
            if lo.ndim != 1 or lo.shape != hi.shape:
                raise ValueError(
                    f"{low} and {high} must be vectors of one shape, got {lo.shape}, {hi.shape}"
                )
            if np.any(np.isnan(lo)) or np.any(np.isnan(hi)):
                raise ValueError(f"{low} and {high} must not be NaN")
            if np.any(lo > hi):
                raise ValueError(f"{low} must not exceed {high}")
            object.__setattr__(self, low, lo)
            object.__setattr__(self, high, hi)
        check_finite(np.concatenate([self.action_low, self.action_high]), "action bounds")

    @classmethod
    def of(cls, plant: Plant) -> Bounds:
        """A plant's bounds."""
        return cls(plant.action_low, plant.action_high, plant.state_low, plant.state_high)

    @property
    def state_dim(self) -> int:
        return self.state_low.size

    @property
    def action_dim(self) -> int:
        return self.action_low.size

    def check(self, state_dim: int, action_dim: int) -> Bounds:
        """``self``; ValueError if its sizes are not ``state_dim`` and ``action_dim``."""
        if (self.state_dim, self.action_dim) != (state_dim, action_dim):
            raise ValueError(
                f"bounds are for {self.state_dim} states and {self.action_dim} actions, expected "
                f"{state_dim} and {action_dim}"
            )
        return self

    def contains(self, states: np.ndarray) -> np.ndarray:
        """Whether states (..., nx) are in the valid region; shape (...)."""
        return np.all((states >= self.state_low) & (states <= self.state_high), axis=-1)

    def to_dict(self) -> dict[str, list[float]]:
        """JSON-ready lists (``inf`` as a float); ``Bounds(**d)`` inverts it."""
        return {name: getattr(self, name).tolist() for name in BOUND_NAMES}


BOUND_NAMES = ("action_low", "action_high", "state_low", "state_high")


class PlantBase:
    """Input checking, noise and validity shared by concrete plants.

    Subclasses set the attributes of :class:`Plant` and implement ``_set_state``,
    ``_get_state``, ``_advance(action, disturbance)`` and ``_default_state``; ``rollout`` defaults
    to a loop over ``_advance`` and may be overridden by a batched one.
    """

    state_names: tuple[str, ...]
    action_names: tuple[str, ...]
    periodic: np.ndarray
    state_low: np.ndarray
    state_high: np.ndarray
    action_low: np.ndarray
    action_high: np.ndarray
    dt: float

    def _init_noise(
        self, noise: ProcessNoise | None, rng: np.random.Generator | int | None
    ) -> None:
        self.set_noise(noise)
        self._rng = as_rng(rng)

    def set_noise(self, noise: ProcessNoise | None) -> None:
        """Change the process noise (None: none); the generator is kept."""
        self.noise = noise if noise is not None else ProcessNoise()
        self._state_std = _per_dimension(self.noise.state_std, self.state_dim, "state_std")
        self._force_std = _per_dimension(self.noise.force_std, self.action_dim, "force_std")

    @property
    def state_dim(self) -> int:
        return len(self.state_names)

    @property
    def action_dim(self) -> int:
        return len(self.action_names)

    @property
    def state(self) -> np.ndarray:
        """The current state, shape (nx,)."""
        return self._get_state()

    def index(self, name: str) -> int:
        """Index of the state dimension called ``name``."""
        try:
            return self.state_names.index(name)
        except ValueError:
            raise ValueError(f"no state called {name!r}; states are {self.state_names}") from None

    # -- checks ---------------------------------------------------------------------------
    def check_states(self, states: np.ndarray, *, what: str = "state") -> np.ndarray:
        """Return ``states`` as a float array of shape (..., nx); raise on bad shape or NaN."""
        states = np.asarray(states, dtype=float)
        if states.ndim == 0 or states.shape[-1] != self.state_dim:
            raise ValueError(
                f"{what} must have trailing dimension {self.state_dim} {self.state_names}, "
                f"got shape {states.shape}"
            )
        check_finite(states, what)
        return states

    def check_actions(self, actions: np.ndarray, *, what: str = "action") -> np.ndarray:
        """Return ``actions`` as a float array of shape (..., nu); raise on bad shape or NaN."""
        actions = np.asarray(actions, dtype=float)
        if actions.ndim == 0 and self.action_dim == 1:
            actions = actions.reshape(1)
        if actions.ndim == 0 or actions.shape[-1] != self.action_dim:
            raise ValueError(
                f"{what} must have trailing dimension {self.action_dim} {self.action_names}, "
                f"got shape {actions.shape}"
            )
        check_finite(actions, what)
        return actions

    def clip_actions(self, actions: np.ndarray) -> np.ndarray:
        """Actions limited to the actuator bounds, as the actuator itself would."""
        return np.clip(actions, self.action_low, self.action_high)

    def is_valid(self, states: np.ndarray) -> np.ndarray:
        """Whether states lie in the valid region; shape (...,) for states of shape (..., nx)."""
        states = np.asarray(states, dtype=float)
        return np.all((states >= self.state_low) & (states <= self.state_high), axis=-1)

    @property
    def ended(self) -> bool:
        """The system ended the run by itself (an environment's termination, e.g. at its goal):
        further steps are invalid until the next ``reset``."""
        return not self._alive()

    def wrap(self, states: np.ndarray) -> np.ndarray:
        """States with their periodic dimensions wrapped into [-pi, pi)."""
        return wrap_angles(states, self.periodic)

    # -- interface --------------------------------------------------------------------------
    def reset(self, state: np.ndarray | None = None, *, seed: int | None = None) -> np.ndarray:
        """Put the plant in ``state`` (default: the model's initial state) and return it.

        Args:
            state: shape (nx,); must lie in the valid region.
            seed: reseeds the process-noise generator when given.

        Raises:
            ValueError: wrong shape, non-finite, or outside ``[state_low, state_high]``.
        """
        if seed is not None:
            self._rng = as_rng(seed)
        if state is None:
            state = self._default_state()
        state = self.wrap(self.check_states(state))
        if state.ndim != 1:
            raise ValueError(
                f"reset takes one state of shape ({self.state_dim},), got {state.shape}"
            )
        if not self.is_valid(state):
            bad = [
                f"{n}={v:g} not in [{lo:g}, {hi:g}]"
                for n, v, lo, hi in zip(self.state_names, state, self.state_low, self.state_high)
                if not lo <= v <= hi
            ]
            raise ValueError(f"state outside the model's valid region: {', '.join(bad)}")
        self._set_state(state)
        return self._get_state()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, bool]:
        """Apply ``action`` (clipped to the bounds) for one control period ``dt``.

        Args:
            action: shape (nu,).

        Returns:
            ``(state, valid)``: the next state, shape (nx,), and whether it is in the valid
            region (False once the cart-pole touches the end of its rail) and the run had not
            ended before this step (:attr:`ended`): the step that ends it is a real transition.
        """
        action = self.check_actions(action)
        if action.ndim != 1:
            raise ValueError(
                f"step takes one action of shape ({self.action_dim},), got {action.shape}"
            )
        disturbance = (
            self._rng.normal(0.0, self._force_std, self.action_dim) if self.noise.forced else None
        )
        alive = self._alive()
        self._advance(self.clip_actions(action), disturbance)
        if np.any(self._state_std > 0):
            noisy = self._get_state() + self._rng.normal(0.0, 1.0, self.state_dim) * self._state_std
            self._set_state(self.wrap(np.clip(noisy, self.state_low, self.state_high)))
        state = self._get_state()
        return state, bool(self.is_valid(state)) and alive

    def rollout(self, states: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Noise-free open-loop rollouts from many start states.

        Args:
            states: start states, shape (N, nx) or (nx,).
            actions: action sequences, shape (N, T, nu) or (T, nu) (shared by all starts).

        Returns:
            ``(trajectories, valid)`` of shapes (N, T+1, nx) and (N, T+1); ``valid[i, t]`` is
            False from the first invalid state of rollout ``i`` on, or from the state after
            the one at which an environment ended the run (terminated).
        """
        starts, controls = self._check_rollout_args(states, actions)
        trajectories, alive = self._rollout(starts, self.clip_actions(controls))
        valid = np.logical_and.accumulate(self.is_valid(trajectories) & alive, axis=1)
        return trajectories, valid

    def _check_rollout_args(
        self, states: np.ndarray, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        starts = np.atleast_2d(self.check_states(states, what="rollout states"))
        controls = self.check_actions(actions, what="rollout actions")
        if controls.ndim == 2:
            controls = np.broadcast_to(controls, (starts.shape[0], *controls.shape))
        if starts.ndim != 2 or controls.ndim != 3 or controls.shape[0] != starts.shape[0]:
            raise ValueError(
                f"rollout expects states (N, {self.state_dim}) and actions (N, T, "
                f"{self.action_dim}) or (T, {self.action_dim}); got {starts.shape} and "
                f"{np.shape(actions)}"
            )
        return starts, controls

    def _rollout(self, starts: np.ndarray, controls: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Trajectories (N, T+1, nx) and ``_alive`` after each step (N, T+1), by stepping."""
        saved, saved_rng, saved_noise = self._get_state(), self._rng, self.noise
        self.set_noise(None)
        out = np.empty((starts.shape[0], controls.shape[1] + 1, self.state_dim))
        alive = np.ones(out.shape[:2], bool)
        try:
            for i, (start, seq) in enumerate(zip(starts, controls)):
                self._start_run(self.wrap(start))
                out[i, 0] = self._get_state()
                for t, action in enumerate(seq):
                    alive[i, t + 1] = self._alive()
                    self._advance(action, None)
                    out[i, t + 1] = self._get_state()
        finally:
            self.set_noise(saved_noise)
            self._rng = saved_rng
            self._set_state(saved)
        return out, alive

    # -- for subclasses -----------------------------------------------------------------------
    def _default_state(self) -> np.ndarray:
        raise NotImplementedError

    def _get_state(self) -> np.ndarray:
        raise NotImplementedError

    def _set_state(self, state: np.ndarray) -> None:
        raise NotImplementedError

    def _advance(self, action: np.ndarray, disturbance: np.ndarray | None) -> None:
        raise NotImplementedError

    def _start_run(self, state: np.ndarray) -> None:
        """Begin a rollout from ``state`` (a system with run state of its own clears it)."""
        self._set_state(state)

    def _alive(self) -> bool:
        """False once the system has ended the run by itself (an environment's termination)."""
        return True


def _per_dimension(std: float | tuple[float, ...], n: int, what: str) -> np.ndarray:
    """A noise level as one value per dimension (n,); ValueError for one of another length."""
    std = np.asarray(std, dtype=float)
    if std.ndim == 1 and std.size != n:
        raise ValueError(f"{what} has {std.size} values for {n} dimensions")
    return np.broadcast_to(std, (n,)).copy()
