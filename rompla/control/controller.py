"""The controller RoMPLA learns: GAL-MPC with its learned model and reference, saved and loaded."""

from __future__ import annotations

import json
import os
from dataclasses import asdict
from pathlib import Path

import numpy as np

from rompla.control.galmpc import GALMPC, GALMPCConfig
from rompla.learning.model import LWPRModel
from rompla.persistence import write_json
from rompla.plants.base import Bounds
from rompla.tasks.task import Task

__all__ = ["Controller", "load_controller"]


CONTROLLER_VERSION = 2


class Controller(GALMPC):
    """The output of RoMPLA: a :class:`GALMPC` with its learned model and reference that saves
    itself (:meth:`save`) and is read back (:meth:`load`) to act identically, its generator's
    state included."""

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
