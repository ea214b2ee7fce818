"""The controller RoMPLA learns: GAL-MPC with its learned model and reference, saved and loaded."""

from __future__ import annotations

import json
import os
from dataclasses import asdict
from pathlib import Path

import numpy as np

from rompla.control.galmpc import GALMPC, GALMPCConfig
from rompla.control.reference import ReferenceTracker
from rompla.learning.model import ForwardModel, LWPRModel
from rompla.persistence import write_json
from rompla.plants.base import Bounds, Plant
from rompla.tasks.task import Task
from rompla.utils import as_rng

__all__ = ["Controller", "load_controller"]


CONTROLLER_VERSION = 2


class Controller:
    """The output of RoMPLA: GAL-MPC with its learned model and reference.

    Args:
        model: the forward model.
        task: metric and goal.
        reference_times: (K+1,), s.
        reference_states: (K+1, nx).
        bounds: the action bounds and the valid region.
        config: GAL-MPC options.
        rng: seeds the GA; a reloaded controller continues from the saved generator state.
    """

    def __init__(
        self,
        model: ForwardModel,
        task: Task,
        reference_times: np.ndarray,
        reference_states: np.ndarray,
        *,
        bounds: Bounds,
        config: GALMPCConfig,
        rng: np.random.Generator | int | None = None,
    ) -> None:
        self.model, self.task, self.config, self.bounds = model, task, config, bounds
        self.rng = as_rng(rng)
        self.mpc = GALMPC(
            model,
            task,
            reference_times,
            reference_states,
            bounds=bounds,
            config=config,
            rng=self.rng,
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
        rng: np.random.Generator | int | None = None,
    ) -> Controller:
        """A controller with the plant's bounds."""
        return cls(
            model,
            task,
            reference_times,
            reference_states,
            bounds=Bounds.of(plant),
            config=config,
            rng=rng,
        )

    @property
    def reference(self) -> ReferenceTracker:
        """The reference and the point selected on it (``index``, ``point``)."""
        return self.mpc.reference

    @property
    def reference_times(self) -> np.ndarray:
        return self.mpc.reference_times

    @property
    def reference_states(self) -> np.ndarray:
        return self.mpc.reference_states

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
            "bounds": self.bounds.to_dict(),
            "rng_state": self.rng.bit_generator.state,
        }
        write_json(directory / "controller.json", meta)

    @classmethod
    def load(cls, directory: str | os.PathLike) -> Controller:
        """Read a controller written by :meth:`save`.

        Raises:
            FileNotFoundError: no controller in ``directory``.
            ValueError: the files are not a rompla controller's of this format.
        """
        directory = Path(directory)
        path = directory / "controller.json"
        if not path.is_file():
            raise FileNotFoundError(f"no controller (controller.json) in {directory}")
        try:
            meta = json.loads(path.read_text())
            version = meta.get("format_version")
            if meta.get("kind") != "rompla-controller" or version != CONTROLLER_VERSION:
                raise ValueError(
                    f"not a rompla controller of format {CONTROLLER_VERSION} (format {version}; "
                    "a controller of an older rompla must be learned again)"
                )
            task = Task.from_dict(meta["task"])
            config = GALMPCConfig.from_dict(meta["config"])
            bounds = Bounds(**meta["bounds"])
        except (json.JSONDecodeError, KeyError, TypeError) as err:
            raise ValueError(f"{path} is not a rompla controller: {err}") from err
        model = LWPRModel.load(directory / "model.npz")
        with np.load(directory / "reference.npz") as ref:
            times, states = ref["times"], ref["states"]
        rng = np.random.default_rng()
        rng.bit_generator.state = meta["rng_state"]
        return cls(model, task, times, states, bounds=bounds, config=config, rng=rng)


def load_controller(directory: str | os.PathLike) -> Controller:
    """The controller a ``rompla learn`` run wrote: ``DIR/controller`` or ``DIR`` itself."""
    directory = Path(directory)
    inner = directory / "controller"
    return Controller.load(inner if (inner / "controller.json").is_file() else directory)
