"""``rompla bench kipla``: phase 1 learning from scratch over seeds."""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from rompla.learning.model import model_size
from rompla.phases.kipla import KiPLA
from rompla.phases.pipeline import new_model
from rompla.phases.settings import derive_settings
from rompla.sweeps.executor import Executor, map_jobs, or_local
from rompla.tasks.registry import make

__all__ = ["format_table", "run", "run_seed"]


def run_seed(
    task_name: str, seed: int, plain: bool = False, max_iterations: int | None = None
) -> dict:
    """One KiPLA run from scratch; returns its figures."""
    plant, task = make(task_name)
    settings = derive_settings(plant, task)
    config = settings.kipla
    if max_iterations is not None:
        config = replace(config, max_iterations=max_iterations)
    model = new_model(plant, task, settings=settings, plain=plain)
    kipla = KiPLA(plant, task, model, config=config, rng=seed)
    start = time.perf_counter()
    kipla.run()
    wall = time.perf_counter() - start
    planning = [r.planning_s for r in kipla.history]
    tolerance = config.match_tolerance
    return {
        "seed": seed,
        "success": kipla.solved,
        "iterations": len(kipla.history),
        "real_interaction_s": kipla.real_interaction_s,
        "wall_s": wall,
        "planning_s_per_iteration": float(np.mean(planning)),
        "final_rfs": model_size(kipla.model),
        # where the iterations went: near misses finished from where they ended, and matched
        # executions left outside the goal region (see KiPLAConfig.finishes)
        "finished": sum(r.finishes > 0 for r in kipla.history),
        "missed": sum(
            r.plan_reached_goal and r.divergence <= tolerance and not r.executed_in_goal
            for r in kipla.history
        ),
    }


def _median(runs: list[dict], key: str) -> float:
    return float(np.median([r[key] for r in runs]))


def run(
    *,
    task: str = "cartpole-swingup",
    seeds: int = 10,
    plain: bool = True,
    max_iterations: int | None = None,
    executor: Executor | None = None,
) -> dict:
    """KiPLA with the derived settings over ``seeds`` seeds, and (``plain``) the paper's plain
    model beside it when the derived model has structure; the seeds run on ``executor``
    (default: a local process per core), each as it would alone."""
    variants = {"derived": False}
    if plain and derive_settings(*make(task)).structure is not None:
        variants["plain"] = True
    jobs = [
        ((name, s), run_seed, (task, s, is_plain, max_iterations))
        for name, is_plain in variants.items()
        for s in range(seeds)
    ]
    start = time.perf_counter()
    with or_local(executor) as executor:
        done = map_jobs(executor, jobs, what="bench kipla")
    result: dict = {
        "task": task,
        "seeds": seeds,
        "workers": executor.workers,
        "wall_s": time.perf_counter() - start,
        "variants": {},
    }
    for name in variants:
        runs = [done[(name, s)] for s in range(seeds)]
        result["variants"][name] = {
            "runs": runs,
            "successes": sum(r["success"] for r in runs),
            "median": {
                k: _median(runs, k)
                for k in (
                    "iterations",
                    "real_interaction_s",
                    "wall_s",
                    "planning_s_per_iteration",
                    "final_rfs",
                    "finished",
                    "missed",
                )
            },
        }
    return result


def format_table(result: dict) -> str:
    """Per seed and median, for each model variant."""
    lines = []
    columns = (
        ("seed", 6),
        ("ok", 3),
        ("iters", 6),
        ("real s", 8),
        ("wall s", 8),
        ("plan s/it", 10),
        ("RFs", 6),
        ("fin", 4),
        ("miss", 5),
    )
    head = " ".join(f"{name:>{width}}" for name, width in columns)
    for name, variant in result["variants"].items():
        lines += [
            f"{result['task']}, {name} model: {variant['successes']}/{result['seeds']} solved",
            head,
        ]
        rows = [*variant["runs"], {"seed": "median", "success": "", **variant["median"]}]
        for r in rows:
            ok = "" if r["success"] == "" else ("yes" if r["success"] else "no")
            lines.append(
                f"{r['seed']!s:>6} {ok:>3} {r['iterations']:>6.0f} {r['real_interaction_s']:>8.1f} "
                f"{r['wall_s']:>8.1f} {r['planning_s_per_iteration']:>10.2f} {r['final_rfs']:>6.0f}"
                f" {r['finished']:>4.0f} {r['missed']:>5.0f}"
            )
        lines.append("")
    lines.append(f"{result['wall_s']:.0f} s wall clock in all, {result['workers']} worker(s)")
    return "\n".join(lines)
