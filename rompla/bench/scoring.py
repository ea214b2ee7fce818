"""What a controller achieves on a task, as the benches report it."""

from __future__ import annotations

import numpy as np

from rompla.phases.episodes import evaluate
from rompla.phases.settings import NOISE_FRACTION_OF_ACTION
from rompla.plants.base import ProcessNoise
from rompla.tasks.registry import make

__all__ = ["score"]


def score(controller: object, task_name: str, *, episodes: int, seed: int) -> dict:
    """``controller``'s success rate over ``episodes`` episodes of the task's horizon under a
    force noise of a tenth of the action half-range (1 N on the paper's cart-pole), or on a
    dm_control task the suite's own mean return.

    Returns:
        ``{"success": rate, "noise": std}`` or ``{"suite_return": mean}``.
    """
    plant, task = make(task_name)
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
    return {"success": result["success_rate"], "noise": noise}
