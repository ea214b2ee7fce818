"""The controller RoMPLA learns: GAL-MPC with its learned model and reference, saved and loaded."""

from __future__ import annotations

import json
import os
from dataclasses import asdict
from pathlib import Path

import numpy as np

from rompla.control.galmpc import GALMPC, GALMPCConfig
from rompla.learning.model import ForwardModel, LWPRModel
from rompla.persistence import write_json
from rompla.plants.base import Plant, plant_bounds
from rompla.tasks.task import Task
from rompla.utils import as_rng

__all__ = ["Controller", "load_controller"]


CONTROLLER_VERSION = 1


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
        write_json(directory / "controller.json", meta)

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
