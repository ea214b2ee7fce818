"""The tutorial's robot learned from Python: what ``rompla learn robot.xml --task task.toml``
does, then the controller scored under noise.

Usage (beside robot.xml and task.toml)::

    python learn_robot.py
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

import rompla
from rompla.tasks.task_file import load_task

HERE = Path(__file__).resolve().parent


def python_task(plant: rompla.MujocoPlant) -> rompla.Task:
    """task.toml's task, written in Python."""
    low, high = np.array([-3.14159, -10.0]), np.array([3.14159, 10.0])
    return rompla.Task(
        name="pendulum-swingup",
        state_names=plant.state_names,  # ("hinge", "hinge_dot"), from the MJCF's joint
        start=[3.14059, 0.0],
        goal=[0.0, 0.0],
        tolerance=[0.2, 1.0],
        weights=2.0 / (high - low),  # what a task file without `weights` gets
        sample_low=low,
        sample_high=high,
        periodic=plant.periodic,  # the hinge is an angle: it has no range in the MJCF
        horizon=6.0,
    )


def main(out_dir: str | Path = "runs/robot-python") -> dict:
    # The plant: state, action bounds, valid region and control period, all from the MJCF.
    plant = rompla.MujocoPlant(HERE / "robot.xml")
    # The task, from the task file (its [settings] table too: None, as it has none) ...
    task, settings_table = load_task(HERE / "task.toml", plant)
    # ... or the same task written in Python.
    assert task.to_dict() == python_task(plant).to_dict()

    # The settings follow from the plant and the task; a [settings] table overrides some.
    settings = rompla.derive_settings(plant, task)
    if settings_table is not None:
        settings = rompla.Settings.from_dict(settings_table, base=settings)

    # Phase 1, smoothing and phase 2, from scratch; the same files as `rompla learn --out`.
    result = rompla.learn(plant, task, settings=settings, seed=0, out_dir=out_dir)
    print(result.summary["verdict"])  # "solved"

    # Twenty episodes under a torque noise of 0.1 N m, each on a freshly seeded plant.
    def noisy(seed: int) -> rompla.MujocoPlant:
        noise = rompla.ProcessNoise(force_std=0.1)
        return rompla.MujocoPlant(HERE / "robot.xml", noise=noise, rng=seed)

    score = rompla.evaluate(result.controller, noisy, task, episodes=20)
    print(score["success_rate"], score["success_interval"])
    return {"summary": result.summary, "score": score}


if __name__ == "__main__":
    main()
