"""Gymnasium environments with a continuous ``Box`` action space as rompla plants.

Where the state comes from:

* **MuJoCo envs** (``env.unwrapped`` has ``model``, ``data`` and ``frame_skip``, as gymnasium's
  ``MujocoEnv`` does): the simulator, through a
  :class:`~rompla.plants.mujoco_plant.MujocoPlant` that steps the env's own ``MjData``.  The state
  is each joint's position, then each velocity; bounds come from ``ctrlrange`` and ``jnt_range``;
  ``rollout`` is batched.  Every joint must be a hinge or slide
  (Ant and Humanoid have a free joint: use ``state="observation"``).  The env's ``terminated``
  is a task rule (InvertedPendulum ends beyond 0.2 rad), not physics, so it is not applied.
* **Envs with a settable ``env.unwrapped.state``** (classic control: Pendulum, MountainCar...):
  that vector, stepped through ``env.unwrapped.step``.
* **Any other env** (``state="observation"``): the observation.  Such a plant cannot be put into
  a given state, so only ``reset()`` / ``reset(seed=...)`` (the env's own start) work, and it
  has no ``rollout`` and no state noise.

Outside MuJoCo, the step after which the env reports ``terminated`` is valid (its transition is
real: MountainCarContinuous terminates at its goal), the plant has then ``ended`` and every step
after it is invalid until the next reset; open-loop executions and episodes stop there.

The plant talks to ``env.unwrapped`` only: a plant steps far more often than one episode lasts and
jumps between states, so ``TimeLimit``, ``OrderEnforcing`` and ``PassiveEnvChecker`` are
bypassed.  Wrappers that change the action (or, in observation mode, the observation) space
would be bypassed too, so they are refused.
"""

from __future__ import annotations

import copy
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np

from rompla.plants.base import PlantBase, ProcessNoise
from rompla.plants.mujoco_plant import MujocoPlant
from rompla.utils import as_rng

if TYPE_CHECKING:
    import gymnasium

__all__ = ["GymnasiumPlant"]

_STATE_SOURCES = ("auto", "simulator", "observation")


def _import_gymnasium() -> Any:
    try:
        import gymnasium
    except ImportError as err:
        raise ImportError("GymnasiumPlant needs gymnasium: pip install 'rompla[gym]'") from err
    return gymnasium


def _is_mujoco_env(unwrapped: Any) -> bool:
    return (
        isinstance(getattr(unwrapped, "model", None), mujoco.MjModel)
        and isinstance(getattr(unwrapped, "data", None), mujoco.MjData)
        and hasattr(unwrapped, "frame_skip")
    )


def _box_bounds(space: Any, what: str, box_type: type) -> tuple[np.ndarray, np.ndarray]:
    """``(low, high)`` of a 1-D Box as float arrays; ValueError for any other space."""
    if not isinstance(space, box_type) or len(space.shape) != 1:
        raise ValueError(
            f"GymnasiumPlant needs a continuous 1-D gymnasium.spaces.Box {what}, got {space}"
        )
    return space.low.astype(float), space.high.astype(float)


def _settable_state(unwrapped: Any) -> np.ndarray | None:
    """The env's ``state`` as a vector if it is numeric, 1-D and assignable, else None."""
    state = getattr(unwrapped, "state", None)
    if state is None:
        return None
    try:
        vector = np.asarray(state, dtype=float)
        unwrapped.state = state  # assigning it back shows a plain attribute, not a read-only one
    except (TypeError, ValueError, AttributeError):
        return None
    return vector if vector.ndim == 1 else None


def _control_period(unwrapped: Any, dt: float | None, name: str) -> float:
    env_dt = getattr(unwrapped, "dt", None)
    if env_dt is None and dt is None:
        raise ValueError(f"{name} has no dt attribute: pass dt= (seconds per env step)")
    if env_dt is not None and dt is not None and not np.isclose(env_dt, dt, rtol=1e-9, atol=0):
        raise ValueError(f"dt={dt} contradicts {name}'s own dt={env_dt}")
    period = float(env_dt if env_dt is not None else dt)
    if not np.isfinite(period) or period <= 0:
        raise ValueError(f"dt must be a finite number of seconds > 0, got {period}")
    return period


class GymnasiumPlant(PlantBase):
    """A Gymnasium environment with a continuous ``Box`` action space as a :class:`Plant`.

    Example: ``GymnasiumPlant("Pendulum-v1", periodic=[True, False])`` has the state
    ``(theta, theta_dot)`` with the angle wrapped into [-pi, pi) (Pendulum itself never wraps
    it); ``GymnasiumPlant("InvertedPendulum-v5")`` has ``(slider, hinge, slider_dot, hinge_dot)``.

    Args:
        env: an env id for ``gymnasium.make`` or a ``gymnasium.Env``.
        state: ``"auto"`` (MuJoCo simulator, else a settable ``env.unwrapped.state``, else the
            observation), ``"simulator"`` (one of the first two, or ValueError) or
            ``"observation"``.
        periodic: bool per state dimension, True for angles, which are wrapped into [-pi, pi)
            and bounded by ±pi (default: none).  MuJoCo envs read it from the model (unlimited
            hinges) and refuse the argument.
        dt: seconds per env step, for envs without a ``dt`` attribute (MountainCarContinuous:
            ``dt=1.0``, a step being one time unit of its equations).
        noise: process noise.  Outside MuJoCo, ``force_std`` is a disturbance added to the
            action before the env sees it (envs that clip actions clip the sum).
        rng: seed or generator for the noise.

    Attributes:
        env: the environment as given or made (its wrappers are bypassed, see the module).
        name: the env id, or the env's class name when it has no spec.
        state_source: ``"mujoco"``, ``"env.state"`` or ``"observation"``.

    The bounds: MuJoCo envs as :class:`MujocoPlant`; a simulator state is unbounded (±pi for
    periodic dimensions); an observation is bounded by the observation space.  Actions are
    handed to the env in its action space's dtype, as any agent would: float32 for classic
    control, so that e.g. Pendulum computes its torque term in float32 (NumPy keeps a float32
    scalar times a Python float in float32).

    Raises:
        ImportError: gymnasium is not installed.
        ValueError: a non-Box action space, an unknown ``state`` option, a MuJoCo env whose
            action space is not its ``ctrlrange`` or whose joints are not all scalar, no ``dt``,
            a ``periodic`` of the wrong shape, or a wrapper changing the spaces.
    """

    def __init__(
        self,
        env: str | gymnasium.Env,
        *,
        state: str = "auto",
        periodic: Sequence[bool] | np.ndarray | None = None,
        dt: float | None = None,
        noise: ProcessNoise | None = None,
        rng: np.random.Generator | int | None = None,
    ) -> None:
        gym = _import_gymnasium()
        if state not in _STATE_SOURCES:
            raise ValueError(f"state must be one of {_STATE_SOURCES}, got {state!r}")
        self.env = gym.make(env) if isinstance(env, str) else env
        if not isinstance(self.env, gym.Env):
            raise ValueError(
                f"env must be an env id or a gymnasium.Env, got {type(self.env).__name__}"
            )
        self._unwrapped = self.env.unwrapped
        self.name = (
            self.env.spec.id if self.env.spec is not None else type(self._unwrapped).__name__
        )
        self.action_low, self.action_high = _box_bounds(
            self.env.action_space, "action space", gym.spaces.Box
        )
        self._refuse_space_wrappers("action_space")
        self._action_dtype = self.env.action_space.dtype
        self.action_names = tuple(f"u{i}" for i in range(len(self.action_low)))
        self._mujoco: MujocoPlant | None = None
        self._terminated = False
        self._observation = np.empty(0)
        if state != "observation" and _is_mujoco_env(self._unwrapped):
            self._init_mujoco(periodic)
        else:
            self._init_from_env(state, periodic, gym.spaces.Box)
        self.dt = _control_period(self._unwrapped, dt, self.name)
        self._init_noise(noise, rng)
        self.reset()

    # -- construction helpers ------------------------------------------------------------------
    def _refuse_space_wrappers(self, space: str) -> None:
        if getattr(self.env, space) != getattr(self._unwrapped, space):
            raise ValueError(
                f"a wrapper changes {self.name}'s {space} from {getattr(self._unwrapped, space)} "
                f"to {getattr(self.env, space)}; GymnasiumPlant steps env.unwrapped, so it would "
                "bypass that wrapper: pass the unwrapped env"
            )

    def _init_mujoco(self, periodic: Sequence[bool] | np.ndarray | None) -> None:
        env, model = self._unwrapped, self._unwrapped.model
        if periodic is not None:
            raise ValueError(
                f"{self.name} is a MuJoCo env: its periodic dimensions are the model's unlimited "
                "hinges, do not pass periodic"
            )
        try:
            self._mujoco = MujocoPlant(model, frame_skip=env.frame_skip, data=env.data)
        except ValueError as err:
            raise ValueError(f"{self.name}: {err} (or use state='observation')") from err
        sim = self._mujoco
        space = self.env.action_space
        for bound, ctrl in ((space.low, sim.action_low), (space.high, sim.action_high)):
            # The env builds its Box from ctrlrange cast to its dtype; compare in that dtype.
            if not np.array_equal(bound, ctrl.astype(space.dtype)):
                raise ValueError(
                    f"{self.name}'s action space {space} is not its model's ctrlrange "
                    f"[{sim.action_low}, {sim.action_high}]: actions would mean different things"
                )
        self.state_source = "mujoco"
        self.state_names, self.action_names = sim.state_names, sim.action_names
        self.periodic, self.state_low, self.state_high = sim.periodic, sim.state_low, sim.state_high
        self.action_low, self.action_high = sim.action_low, sim.action_high

    def _init_from_env(
        self, state: str, periodic: Sequence[bool] | np.ndarray | None, box_type: type
    ) -> None:
        # Classic-control envs create their `state` in reset, so look for it after one.
        observation, _ = self._unwrapped.reset()
        simulator = _settable_state(self._unwrapped) if state != "observation" else None
        if state == "simulator" and simulator is None:
            raise ValueError(
                f"{self.name} has no settable numeric env.unwrapped.state vector; "
                "use state='observation'"
            )
        if simulator is not None:
            self.state_source = "env.state"
            self.state_names = tuple(f"x{i}" for i in range(len(simulator)))
            low, high = np.full(len(simulator), -np.inf), np.full(len(simulator), np.inf)
        else:
            self.state_source = "observation"
            low, high = _box_bounds(self.env.observation_space, "observation space", box_type)
            self._refuse_space_wrappers("observation_space")
            self.state_names = tuple(f"obs{i}" for i in range(len(low)))
            self._observation = np.asarray(observation, dtype=float)
        n = len(self.state_names)
        self.periodic = np.zeros(n, bool) if periodic is None else np.asarray(periodic, bool)
        if self.periodic.shape != (n,):
            raise ValueError(
                f"periodic must have one bool per state dimension {self.state_names}, got "
                f"shape {self.periodic.shape}"
            )
        low[self.periodic], high[self.periodic] = -np.pi, np.pi
        self.state_low, self.state_high = low, high

    def _not_settable(self, what: str) -> ValueError:
        return ValueError(
            f"{self.name} with state='observation' cannot {what}: its state is only observed; "
            "reset() or reset(seed=...) start it from the env's own initial state"
        )

    # -- interface ---------------------------------------------------------------------------
    def set_noise(self, noise: ProcessNoise | None) -> None:
        """Change the process noise (None: none); the generator is kept.

        Raises:
            ValueError: state noise on a plant that cannot be put into a state.
        """
        if self.state_source == "observation" and noise is not None:
            if np.any(np.asarray(noise.state_std)):
                raise self._not_settable("take state noise")
        super().set_noise(noise)
        if self._mujoco is not None:
            self._mujoco.set_noise(noise)  # it maps force noise onto the actuated joints

    def reset(self, state: np.ndarray | None = None, *, seed: int | None = None) -> np.ndarray:
        """Put the plant in ``state``, or (None) in a start drawn by the env's own reset.

        Args:
            state: shape (nx,); must lie in the valid region.
            seed: reseeds the process-noise generator, and the env's generator when it draws
                the start.

        Raises:
            ValueError: as :meth:`PlantBase.reset`, or a state given in observation mode.
        """
        if state is None:
            if seed is not None:
                self._rng = as_rng(seed)
            observation, _ = self._unwrapped.reset(seed=seed)
            self._observation = np.asarray(observation, dtype=float)
            self._terminated = False
            return self._get_state()
        if self.state_source == "observation":
            raise self._not_settable("be put into a given state")
        state = super().reset(state, seed=seed)
        self._terminated = False
        return state

    def rollout(self, states: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """As :meth:`PlantBase.rollout` (batched for MuJoCo envs); a terminated env ends a
        rollout's valid part.

        Raises:
            ValueError: bad shapes, or a plant in observation mode.
        """
        if self._mujoco is not None:
            return self._mujoco.rollout(states, actions)  # batched by mujoco.rollout
        if self.state_source == "observation":
            raise self._not_settable("roll out from given states")
        return super().rollout(states, actions)

    def _rollout(self, starts: np.ndarray, controls: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        # The env's own state object and the run's termination are put back exactly.
        saved, saved_terminated = copy.deepcopy(self._unwrapped.state), self._terminated
        try:
            return super()._rollout(starts, controls)
        finally:
            self._unwrapped.state, self._terminated = saved, saved_terminated

    # -- PlantBase hooks -----------------------------------------------------------------------
    def _start_run(self, state: np.ndarray) -> None:
        self._set_state(state)
        self._terminated = False

    def _alive(self) -> bool:
        return not self._terminated

    def _get_state(self) -> np.ndarray:
        if self._mujoco is not None:
            return self._mujoco._get_state()
        if self.state_source == "observation":
            return self.wrap(self._observation)
        return self.wrap(np.asarray(self._unwrapped.state, dtype=float))

    def _set_state(self, state: np.ndarray) -> None:
        if self._mujoco is not None:
            self._mujoco._set_state(state)
        else:
            self._unwrapped.state = np.array(state, dtype=float)

    def _advance(self, action: np.ndarray, disturbance: np.ndarray | None) -> None:
        if self._mujoco is not None:
            self._mujoco._advance(action, disturbance)
            return
        push = action if disturbance is None else action + disturbance
        observation, _, terminated, _, _ = self._unwrapped.step(push.astype(self._action_dtype))
        self._observation = np.asarray(observation, dtype=float)
        self._terminated = self._terminated or bool(terminated)
