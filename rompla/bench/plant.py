"""``rompla bench plant``: control steps per second, single and batched."""

from __future__ import annotations

import time

import numpy as np

from rompla.tasks.registry import make

__all__ = ["format_table", "run"]


def _rate(fn, count: int, *, repeats: int = 3) -> float:
    best = np.inf
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - start)
    return count / best


def run(
    *,
    task: str = "cartpole-swingup",
    steps: int = 2000,
    batch: int = 256,
    horizon: int = 100,
    seed: int = 0,
) -> dict:
    """Measure ``step`` and ``rollout`` throughput of a task's plant.

    Returns:
        A JSON-ready dict: control steps per second for single ``step`` calls, for a Python loop
        of steps over a batch, and for one batched ``rollout`` call.
    """
    plant, spec = make(task)
    rng = np.random.default_rng(seed)
    low, high = plant.action_low, plant.action_high
    actions = rng.uniform(low, high, (batch, horizon, plant.action_dim))
    starts = np.repeat(spec.start[None], batch, axis=0)

    def single() -> None:
        plant.reset(spec.start)
        for i in range(steps):
            plant.step(actions[i % batch, i % horizon])

    def batched() -> None:
        plant.rollout(starts, actions)

    def looped() -> None:
        for start, seq in zip(starts[:16], actions[:16]):
            plant.rollout(start, seq)

    return {
        "task": task,
        "control_period_s": plant.dt,
        "single_step_per_s": _rate(single, steps),
        "rollout_looped_steps_per_s": _rate(looped, 16 * horizon),
        "rollout_batched_steps_per_s": _rate(batched, batch * horizon),
        "batch": batch,
        "horizon": horizon,
    }


def format_table(result: dict) -> str:
    """The result as an aligned text table."""
    rows = [
        ("task", result["task"]),
        ("control period", f"{result['control_period_s']:g} s"),
        ("step() calls", f"{result['single_step_per_s']:,.0f} steps/s"),
        ("rollout() one start at a time", f"{result['rollout_looped_steps_per_s']:,.0f} steps/s"),
        (
            f"rollout() batch {result['batch']} x {result['horizon']}",
            f"{result['rollout_batched_steps_per_s']:,.0f} steps/s",
        ),
    ]
    width = max(len(r[0]) for r in rows)
    return "\n".join(f"{k:<{width}}  {v}" for k, v in rows)
