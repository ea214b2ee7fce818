"""Phase 2 of RoMPLA: a closed-loop controller learned around the phase-1 solution.

The phase-1 state trajectory is smoothed (:func:`~rompla.planning.smoothing.smooth`) into a
reference that GAL-MPC tracks with the learned forward model; every episode's transitions update the
model online, so the model learns where the controller goes — near the reference and, after it,
while balancing at the goal.  Episodes repeat until the controller succeeds (reaches the goal and
holds it) and its tracking error is low and stable over several episodes.
"""

from __future__ import annotations

import json
import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from rompla.checkpoint import load_checkpoint, save_checkpoint
from rompla.control.galmpc import GALMPC, EpisodeRecord, GALMPCConfig, run_episode
from rompla.kipla import TransitionBuffer, learn_from_run
from rompla.learning.model import ForwardModel, LWPRModel, model_size
from rompla.planning.smoothing import smooth
from rompla.plant import Plant, ProcessNoise, plant_bounds
from rompla.task import Task
from rompla.utils import as_rng

__all__ = [
    "ClosedLoopLearner",
    "Controller",
    "EpisodeSummary",
    "Phase2Config",
    "evaluate",
    "load_controller",
    "make_reference",
]

CONTROLLER_VERSION = 1


def make_reference(
    times: np.ndarray, states: np.ndarray, task: Task, *, order: int | None = None
) -> np.ndarray:
    """The smoothed reference (K+1, nx) of a phase-1 trajectory (section V-B-1)."""
    return smooth(times, states, order=order, periodic=task.periodic)


class Controller:
    """The output of RoMPLA: GAL-MPC with its learned model and reference.

    Args:
        model: the forward model.
        task: metric and goal.
        reference_times: (K+1,), s.
        reference_states: (K+1, nx).
        action_low, action_high: action bounds (nu,).
        valid_low, valid_high: the valid region (nx,).
        config: GAL-MPC options.
        seed: seeds the GA; a reloaded controller continues from the saved generator state.
    """

    def __init__(
        self,
        model: ForwardModel,
        task: Task,
        reference_times: np.ndarray,
        reference_states: np.ndarray,
        *,
        action_low: np.ndarray,
        action_high: np.ndarray,
        valid_low: np.ndarray,
        valid_high: np.ndarray,
        config: GALMPCConfig,
        seed: np.random.Generator | int | None = None,
    ) -> None:
        self.model, self.task, self.config = model, task, config
        self.bounds = {
            "action_low": np.asarray(action_low, float),
            "action_high": np.asarray(action_high, float),
            "valid_low": np.asarray(valid_low, float),
            "valid_high": np.asarray(valid_high, float),
        }
        self.rng = as_rng(seed)
        self.mpc = GALMPC(
            model,
            task,
            reference_times,
            reference_states,
            config=config,
            rng=self.rng,
            **self.bounds,
        )

    @classmethod
    def for_plant(
        cls,
        model: ForwardModel,
        plant: Plant,
        task: Task,
        reference_times: np.ndarray,
        reference_states: np.ndarray,
        *,
        config: GALMPCConfig,
        seed: np.random.Generator | int | None = None,
    ) -> Controller:
        return cls(
            model,
            task,
            reference_times,
            reference_states,
            config=config,
            seed=seed,
            **plant_bounds(plant),
        )

    @property
    def reference_times(self) -> np.ndarray:
        return self.mpc.reference_times

    @property
    def reference_states(self) -> np.ndarray:
        return self.mpc.reference_states

    @property
    def reference_index_(self) -> int:
        return self.mpc.reference_index_

    @property
    def reference_state_(self) -> np.ndarray:
        return self.mpc.reference_state_

    def reset(self) -> Controller:
        """Start of an episode."""
        self.mpc.reset()
        return self

    def act(self, state: np.ndarray) -> np.ndarray:
        """The action (nu,) for ``state`` (nx,)."""
        return self.mpc.act(state)

    def save(self, directory: str | os.PathLike) -> None:
        """Write the controller to ``directory``: ``controller.json``, ``reference.npz`` and the
        model (``model.npz`` + ``model.json``)."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        if not isinstance(self.model, LWPRModel):
            raise ValueError("only controllers with a learned LWPRModel can be saved")
        self.model.save(directory / "model.npz")
        np.savez(
            directory / "reference.npz", times=self.reference_times, states=self.reference_states
        )
        meta = {
            "format_version": CONTROLLER_VERSION,
            "kind": "rompla-controller",
            "task": self.task.to_dict(),
            "config": asdict(self.config),
            "bounds": {k: v.tolist() for k, v in self.bounds.items()},
            "rng_state": self.rng.bit_generator.state,
        }
        tmp = directory / "controller.json.tmp"
        tmp.write_text(json.dumps(meta, indent=1))
        os.replace(tmp, directory / "controller.json")

    @classmethod
    def load(cls, directory: str | os.PathLike) -> Controller:
        """Read a controller written by :meth:`save`.

        Raises:
            FileNotFoundError: no controller in ``directory``.
            ValueError: the files are not a rompla controller's.
        """
        directory = Path(directory)
        path = directory / "controller.json"
        if not path.is_file():
            raise FileNotFoundError(f"no controller (controller.json) in {directory}")
        try:
            meta = json.loads(path.read_text())
            if meta.get("kind") != "rompla-controller" or meta.get("format_version") != 1:
                raise ValueError("not a rompla controller of format 1")
            task = Task.from_dict(meta["task"])
            config = GALMPCConfig(**_tuples(meta["config"]))
            bounds = {k: np.array(v, float) for k, v in meta["bounds"].items()}
        except (json.JSONDecodeError, KeyError, TypeError) as err:
            raise ValueError(f"{path} is not a rompla controller: {err}") from err
        model = LWPRModel.load(directory / "model.npz")
        with np.load(directory / "reference.npz") as ref:
            times, states = ref["times"], ref["states"]
        rng = np.random.default_rng()
        rng.bit_generator.state = meta["rng_state"]
        return cls(model, task, times, states, config=config, seed=rng, **bounds)


def _tuples(config: dict) -> dict:
    return {k: tuple(v) if isinstance(v, list) else v for k, v in config.items()}


def load_controller(directory: str | os.PathLike) -> Controller:
    """The controller a ``rompla learn`` run wrote: ``DIR/controller`` or ``DIR`` itself."""
    directory = Path(directory)
    inner = directory / "controller"
    return Controller.load(inner if (inner / "controller.json").is_file() else directory)


@dataclass(frozen=True)
class Phase2Config:
    """Options of closed-loop learning.

    Attributes:
        max_episodes: give up after this many episodes.
        episode_seconds: length of an episode, s.
        stable_episodes: learning ends after this many consecutive successful episodes whose
            tracking MSE is stable (each within ``mse_rtol`` of their mean).
        mse_rtol: see ``stable_episodes``.
        learning_noise: force-disturbance std during learning episodes (the plant's units);
            0 learns in the nominal system.
        replay_passes: extra passes of the model over all phase-2 transitions after each
            episode (LWPR's local regressions converge over several passes).
        smoothing_order: polynomial order of the reference (default: the paper's 80 % rule).
        max_goal_lag: an episode succeeds only if it enters the goal region at most this many
            seconds after the reference ends (None: at any time).  A controller that falls short
            of the top and swings up once more still ends balanced, but it has not tracked the
            reference; with a lag bound such an episode is a failure and learning goes on.
        mpc: GAL-MPC options.
    """

    max_episodes: int = 20
    episode_seconds: float = 10.0
    stable_episodes: int = 3
    mse_rtol: float = 0.5
    learning_noise: float = 0.0
    replay_passes: int = 0
    smoothing_order: int | None = None
    max_goal_lag: float | None = None
    mpc: GALMPCConfig = field(default_factory=GALMPCConfig)

    def __post_init__(self) -> None:
        if self.max_episodes < 1 or self.stable_episodes < 1:
            raise ValueError("max_episodes and stable_episodes must be >= 1")
        if not self.episode_seconds > 0 or not self.mse_rtol > 0 or self.learning_noise < 0:
            raise ValueError("need episode_seconds > 0, mse_rtol > 0 and learning_noise >= 0")
        if self.replay_passes < 0:
            raise ValueError(f"replay_passes must be >= 0, got {self.replay_passes}")
        if self.max_goal_lag is not None and not self.max_goal_lag >= 0:
            raise ValueError(f"max_goal_lag must be >= 0 or None, got {self.max_goal_lag}")


@dataclass
class EpisodeSummary:
    """One phase-2 episode; times in seconds."""

    episode: int
    success: bool
    reached_goal: bool
    balanced: bool
    valid: bool
    tracking_mse: float
    steps: int
    real_interaction_s: float  # cumulative over phase-2 episodes
    wall_s: float
    act_ms: float  # mean controller latency per step
    model_rfs: int


EpisodeCallback = Callable[["ClosedLoopLearner", EpisodeSummary, EpisodeRecord], None]


class ClosedLoopLearner:
    """Phase 2: GAL-MPC episodes on the plant, the model learning from each.

    Args:
        plant: the real system.
        task: the task.
        controller: the controller to run and teach (its model is updated online).
        config: options.
        rng: seeds the learning noise.
        callback: called after every episode with ``(learner, summary, record)``.
        checkpoint_dir: checkpoint after every episode there, for :meth:`resume`.
    """

    def __init__(
        self,
        plant: Plant,
        task: Task,
        controller: Controller,
        *,
        config: Phase2Config | None = None,
        rng: np.random.Generator | int | None = None,
        callback: EpisodeCallback | None = None,
        checkpoint_dir: str | os.PathLike | None = None,
    ) -> None:
        self.plant, self.task, self.controller = plant, task, controller
        self.config = config or Phase2Config()
        self.rng = as_rng(rng)
        self.callback = callback
        self.checkpoint_dir = None if checkpoint_dir is None else Path(checkpoint_dir)
        self.history: list[EpisodeSummary] = []
        self.last_record: EpisodeRecord | None = None
        self.data = TransitionBuffer.empty(plant.state_dim, plant.action_dim)

    @property
    def model(self) -> ForwardModel:
        return self.controller.model

    @property
    def real_interaction_s(self) -> float:
        return self.history[-1].real_interaction_s if self.history else 0.0

    @property
    def solved(self) -> bool:
        k = self.config.stable_episodes
        recent = self.history[-k:]
        if len(recent) < k or not all(e.success for e in recent):
            return False
        mse = np.array([e.tracking_mse for e in recent])
        return bool(np.all(np.abs(mse - mse.mean()) <= self.config.mse_rtol * mse.mean()))

    def run(self) -> list[EpisodeSummary]:
        """Episodes until :attr:`solved` or ``config.max_episodes``."""
        while not self.solved and len(self.history) < self.config.max_episodes:
            self.episode()
        return self.history

    def episode(self) -> EpisodeSummary:
        """One closed-loop episode, then the model learns its transitions."""
        noise_seed = int(self.rng.integers(2**31))
        self.plant.set_noise(ProcessNoise(force_std=self.config.learning_noise))
        self.plant.reset(self.task.start, seed=noise_seed)
        start = time.perf_counter()
        record = run_episode(
            self.controller, self.plant, self.task, seconds=self.config.episode_seconds
        )
        control_s = time.perf_counter() - start
        learn_from_run(
            self.model,
            self.data,
            record.states,
            record.actions,
            valid=record.valid,
            replay_passes=self.config.replay_passes,
            rng=self.rng,
        )
        lag = self.config.max_goal_lag
        on_time = lag is None or record.goal_time <= self.controller.reference_times[-1] + lag
        summary = EpisodeSummary(
            episode=len(self.history) + 1,
            success=bool(record.success and on_time),
            reached_goal=record.reached_goal,
            balanced=record.balanced,
            valid=record.valid,
            tracking_mse=record.tracking_mse,
            steps=len(record.actions),
            real_interaction_s=self.real_interaction_s + len(record.actions) * self.plant.dt,
            wall_s=time.perf_counter() - start,
            act_ms=1e3 * control_s / max(len(record.actions), 1),
            model_rfs=model_size(self.model),
        )
        self.history.append(summary)
        self.last_record = record
        if self.checkpoint_dir is not None:
            self.save_checkpoint(self.checkpoint_dir)
        if self.callback is not None:
            self.callback(self, summary, record)
        return summary

    def summary(self) -> dict:
        return {
            "success": self.solved,
            "episodes": len(self.history),
            "real_interaction_s": self.real_interaction_s,
            "wall_s": sum(e.wall_s for e in self.history),
            "per_episode": [asdict(e) for e in self.history],
        }

    def save_checkpoint(self, directory: str | os.PathLike) -> None:
        """Model, reference, history, and the RNGs of noise and GA after the last episode."""
        save_checkpoint(
            directory,
            kind="phase2",
            task=self.task.name,
            step=len(self.history),
            model=self.model,
            arrays={
                "reference_times": self.controller.reference_times,
                "reference_states": self.controller.reference_states,
                **self.data.arrays(),
            },
            rng=self.rng,
            payload={
                "history": [asdict(e) for e in self.history],
                "controller_rng": self.controller.rng.bit_generator.state,
            },
        )

    @classmethod
    def resume(
        cls,
        directory: str | os.PathLike,
        plant: Plant,
        task: Task,
        *,
        config: Phase2Config,
        callback: EpisodeCallback | None = None,
    ) -> ClosedLoopLearner:
        """Continue the phase-2 run checkpointed in ``directory``.

        Raises:
            FileNotFoundError: no checkpoint there.
            ValueError: a checkpoint of another kind or task, or one without a model.
        """
        saved = load_checkpoint(directory, kind="phase2", task=task.name)
        if saved.model is None:
            raise ValueError(f"the phase-2 checkpoint in {directory} holds no model")
        rng = np.random.default_rng()
        rng.bit_generator.state = saved.payload["controller_rng"]
        controller = Controller.for_plant(
            saved.model,
            plant,
            task,
            saved.arrays["reference_times"],
            saved.arrays["reference_states"],
            config=config.mpc,
            seed=rng,
        )
        learner = cls(
            plant,
            task,
            controller,
            config=config,
            rng=0,
            callback=callback,
            checkpoint_dir=directory,
        )
        learner.rng.bit_generator.state = saved.rng_state
        learner.history = [EpisodeSummary(**e) for e in saved.payload["history"]]
        learner.data = TransitionBuffer.from_arrays(saved.arrays)
        return learner


def evaluate(
    controller: Controller,
    make_plant: Callable[[int], Plant],
    task: Task,
    *,
    episodes: int,
    seconds: float = 10.0,
    start_noise: np.ndarray | None = None,
    seed: int = 0,
) -> dict:
    """Success rate of ``controller`` over noisy episodes, learning nothing.

    Args:
        controller: the controller (its model is not updated).
        make_plant: ``seed -> plant`` with the noise to evaluate under.
        task: the task; an episode succeeds when it reaches the goal region and then holds the
            pole (``run_episode``'s definition) without touching the rail.
        episodes: how many.
        seconds: episode length.
        start_noise: std of a Gaussian perturbation of the start state (nx,), or None.
        seed: seeds plants and start perturbations.

    Returns:
        ``success_rate``, ``episodes``, ``mean_tracking_mse``, ``reached_goal_rate`` and
        ``mean_act_ms``.
    """
    rng = np.random.default_rng(seed)
    results, act_s, steps = [], 0.0, 0
    for _ in range(episodes):
        plant = make_plant(int(rng.integers(2**31)))
        start = task.start.copy()
        if start_noise is not None:
            start = plant.wrap(start + rng.normal(0.0, 1.0, start.shape) * start_noise)
            start = np.clip(start, plant.state_low, plant.state_high)
        t0 = time.perf_counter()
        record = run_episode(controller, plant, task, seconds=seconds, start=start)
        act_s += time.perf_counter() - t0
        steps += len(record.actions)
        results.append(record)
    mse = [r.tracking_mse for r in results if np.isfinite(r.tracking_mse)]
    return {
        "episodes": episodes,
        "success_rate": float(np.mean([r.success for r in results])),
        "reached_goal_rate": float(np.mean([r.reached_goal for r in results])),
        "mean_tracking_mse": float(np.mean(mse)) if mse else float("nan"),
        "mean_act_ms": 1e3 * act_s / max(steps, 1),
    }
