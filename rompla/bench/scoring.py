"""What a controller achieves on a task, as the benches report it."""

from __future__ import annotations

import copy
import time

import numpy as np

from rompla.phases.episodes import evaluate
from rompla.phases.settings import NOISE_FRACTION_OF_ACTION
from rompla.plants.base import ProcessNoise
from rompla.tasks.registry import make
from rompla.tasks.task import Task

__all__ = ["TimedController", "score"]


class TimedController:
    """A controller whose every ``act`` is timed (wall clock, s, in ``step_s``), with whether
    it was a step of a re-plan's lead (``lead``, :attr:`Controller.planning_ahead`);
    everything else is the controller's own.  Its deep copies time into the same lists."""

    def __init__(self, controller: object) -> None:
        self.controller = controller
        self.step_s: list[float] = []
        self.lead: list[bool] = []

    def __getattr__(self, name: str) -> object:
        if name.startswith("__") or name == "controller":  # copy and pickle probe a
            raise AttributeError(name)  # half-built object (no controller yet) for these
        return getattr(self.controller, name)

    def __deepcopy__(self, memo: dict) -> TimedController:
        # evaluate runs a copy of the controller each episode: the copies time into these lists
        twin = TimedController(copy.deepcopy(self.controller, memo))
        twin.step_s, twin.lead = self.step_s, self.lead
        return twin

    def reset(self, state: np.ndarray | None = None) -> None:
        self.controller.reset(state)

    def act(self, state: np.ndarray) -> np.ndarray:
        self.lead.append(bool(getattr(self.controller, "planning_ahead", False)))
        start = time.perf_counter()
        action = self.controller.act(state)
        self.step_s.append(time.perf_counter() - start)
        return action


def score(
    controller: object,
    task_name: str,
    *,
    episodes: int,
    seed: int,
    task: Task | None = None,
    details: bool = False,
) -> dict:
    """``controller``'s success rate over ``episodes`` episodes of the task's horizon under a
    force noise of a tenth of the action half-range (1 N on the paper's cart-pole), or on a
    dm_control task the suite's own mean return.

    Args:
        task: the task episodes are scored on (default the registry's): e.g. with a start box.
        details: also return what :func:`~rompla.phases.episodes.evaluate` reports besides.

    Returns:
        ``{"success": rate, "noise": std}`` or ``{"suite_return": mean}``.
    """
    plant, registered = make(task_name)
    task = registered if task is None else task
    if task_name.startswith("dmc:"):
        from rompla.plants.dmc import suite_score

        result = suite_score(controller, plant, episodes=episodes, seed=seed)
        return {"suite_return": result["mean_return"]}
    half_range = float(np.max(plant.action_high - plant.action_low) / 2)
    noise = NOISE_FRACTION_OF_ACTION * half_range

    def make_plant(plant_seed: int):
        return make(task_name, noise=ProcessNoise(force_std=noise), rng=plant_seed)[0]

    result = evaluate(
        controller, make_plant, task, episodes=episodes, seconds=task.horizon, rng=seed
    )
    extra = {k: v for k, v in result.items() if k != "success_rate"} if details else {}
    return {"success": result["success_rate"], "noise": noise, **extra}
