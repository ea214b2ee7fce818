"""``rompla bench pipeline``: all the real interaction RoMPLA needs, and what its controller does.

Per task and seed, learning from scratch (both phases, the derived settings, or a settings
file over them: ``--settings FILE``, as ``rompla learn`` takes it):

- the seconds of interaction with the plant while learning, by phase: every step of phase 1's
  executions and of phase 2's episodes, counted by the learners (``real_interaction_s``);
- the wall clock of the whole learning run (the curve's scoring left out);
- a learning curve: after phase 1 and after every phase-2 episode, a copy of the controller as it
  stands is scored (:func:`rompla.bench.scoring.score`: success at a force noise of a tenth of
  the action half-range, or the suite's return on dm_control) over ``curve_episodes`` episodes.
  Those episodes are not learning: they are not counted, and the learner never sees them (a deep
  copy of the controller, plants of their own seeds);
- the final controller's score over ``episodes`` episodes, not counted either.

The seeds: 0-9 for the paper's cart-pole and the mountain car; on ``dmc:cartpole-swingup``,
0-3 and four seeds fixed here before any run looked at them (:data:`DMC_SEEDS`).
"""

from __future__ import annotations

import copy
import os
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from rompla.bench.rows import RowsFile, run_rows
from rompla.bench.scoring import score
from rompla.control.controller import Controller
from rompla.phases.closed_loop import ClosedLoopLearner
from rompla.phases.pipeline import learn
from rompla.phases.settings import derive_settings, load_settings
from rompla.sweeps.executor import Executor
from rompla.tasks.registry import make

__all__ = [
    "DMC_SEEDS",
    "PUBLISHED",
    "TASKS",
    "Published",
    "format_table",
    "learn_one",
    "run",
    "summarise",
]

TASKS = ("cartpole-swingup", "mountain-car", "dmc:cartpole-swingup")


@dataclass(frozen=True)
class Published:
    """A published learner's real interaction to learn a task like one of the bench's, s (a
    figure to compare against, not a setting: their cart-pole is not the same MJCF)."""

    name: str
    low_s: float
    high_s: float
    source: str


PUBLISHED = {
    "cartpole-swingup": (
        Published("PILCO", 17.5, 17.5, "Deisenroth & Rasmussen, ICML 2011"),
        Published("Black-DROPS", 16.0, 20.0, "Chatzilygeroudis et al., IROS 2017 (medians)"),
    ),
}
DMC_SEEDS = (0, 1, 2, 3, 50, 51, 52, 53)


def seeds_of(task_name: str, seeds: int) -> list[int]:
    """The bench's first ``seeds`` seeds of a task (see the module docstring)."""
    if task_name.startswith("dmc:"):
        return list(DMC_SEEDS[:seeds])
    return list(range(seeds))


def learn_one(
    task_name: str,
    seed: int,
    episodes: int,
    curve_episodes: int,
    settings_path: str | None = None,
) -> dict:
    """One row: learn ``task_name`` from scratch with ``seed``, its curve, its final score;
    with ``settings_path``, the settings that file gives over the derived ones."""
    plant, task = make(task_name)
    settings = None
    if settings_path is not None:
        settings = load_settings(settings_path, base=derive_settings(plant, task))
    curve: list[dict] = []
    scoring_s = 0.0  # the curve's scoring inside learn(), not part of its wall clock

    def point(controller: Controller, phase2_s: float, episode: int) -> dict:
        nonlocal scoring_s
        start = time.perf_counter()
        # A copy is scored, so that scoring changes nothing the learner holds.
        scored = score(
            copy.deepcopy(controller), task_name, episodes=curve_episodes, seed=10_000 + seed
        )
        scoring_s += time.perf_counter() - start
        return {"phase2_s": phase2_s, "phase2_episode": episode, **scored}

    def on_episode(learner: ClosedLoopLearner, summary, record) -> None:
        curve.append(point(learner.controller, summary.real_interaction_s, summary.episode))

    start = time.perf_counter()
    result = learn(plant, task, settings=settings, seed=seed, on_episode=on_episode)
    wall = time.perf_counter() - start - scoring_s
    s = result.summary
    if result.controller is not None:  # the controller as phase 1 left it
        c = result.controller
        phase1 = Controller.for_plant(
            result.phase1_model,
            plant,
            task,
            c.reference_times,
            c.reference_states,
            config=c.config,
            rng=seed,
        )
        curve.insert(0, point(phase1, 0.0, 0))
    for p in curve:
        p["interaction_s"] = s["phase1_real_interaction_s"] + p["phase2_s"]
    row = {
        "task": task_name,
        "seed": seed,
        "learned": s["success"],
        "phase1_learned": s["phase1_success"],
        "phase1_s": s["phase1_real_interaction_s"],
        "phase2_s": s["phase2_real_interaction_s"],
        "total_s": s["real_interaction_s"],
        "env_steps": round(s["real_interaction_s"] / plant.dt),
        "phase1_iterations": s["phase1_iterations"],
        "phase2_episodes": s["phase2_episodes"],
        "wall_s": wall,
        "curve": curve,
        "final": None,
    }
    if result.controller is not None:
        row["final"] = score(result.controller, task_name, episodes=episodes, seed=20_000 + seed)
    return row


def run(
    *,
    tasks: Sequence[str] = TASKS,
    seeds: int = 10,
    episodes: int = 100,
    curve_episodes: int = 10,
    executor: Executor | None = None,
    rows_path: str | os.PathLike | None = None,
    on_row: Callable[[dict], None] | None = None,
    settings_path: str | os.PathLike | None = None,
    job: Callable[[str, int, int, int, str | None], dict] = learn_one,
) -> dict:
    """Learn every task on its first ``seeds`` seeds (dm_control: at most 8).

    Args:
        tasks: registry names.
        seeds: seeds per task.
        episodes: the final controller's scoring episodes (dm_control: suite episodes).
        curve_episodes: scoring episodes per point of the learning curve.
        executor: where the runs go, one job each (default: a local process per core).
        rows_path: a JSON-lines file each finished row is appended to; a run given the file of
            an interrupted one goes on where it stopped.
        on_row: called with each finished row (e.g. to print it).
        settings_path: a settings file over every task's derived settings (None: those).
        job: ``(task, seed, episodes, curve_episodes, settings_path) -> row`` (default
            :func:`learn_one`).

    Returns:
        The options, the rows by task and seed, and per task the medians (:func:`summarise`).
    """
    if seeds < 1 or episodes < 1 or curve_episodes < 1:
        raise ValueError("seeds, episodes and curve_episodes must be >= 1")
    header = {"bench": "pipeline", "episodes": episodes, "curve_episodes": curve_episodes}
    settings = None if settings_path is None else str(settings_path)
    if settings is not None:
        load_settings(settings)  # a bad file fails here, not in every job
        header["settings"] = settings  # rows learned with other settings are another run's
    rows_file = RowsFile(rows_path, header, key=lambda row: (row["task"], row["seed"]))
    keys = [(t, s) for t in tasks for s in seeds_of(t, seeds)]

    def failed(key: tuple[str, int], err: object) -> dict:
        return {"task": key[0], "seed": key[1], "learned": False, "error": str(err)}

    ordered = run_rows(
        rows_file, keys, job, lambda key: (*key, episodes, curve_episodes, settings),
        executor=executor,
        on_row=on_row, failed=failed,
    )  # fmt: skip
    return {**header, "rows": ordered, "summary": summarise(ordered)}


def summarise(rows: list[dict]) -> dict:
    """Per task: seeds learned, the medians of interaction and wall clock, the final scores."""
    out = {}
    for task_name in dict.fromkeys(r["task"] for r in rows):
        mine = [r for r in rows if r["task"] == task_name]
        ok = [r for r in mine if "error" not in r]

        finals = [r["final"] for r in ok if r["final"] is not None]
        metric = "suite_return" if finals and "suite_return" in finals[0] else "success"
        scores = [f[metric] for f in finals]
        out[task_name] = {
            "seeds": len(mine),
            "learned": sum(bool(r["learned"]) for r in mine),
            **{
                f"median_{f}": _median([r[f] for r in ok])
                for f in ("phase1_s", "phase2_s", "total_s", "wall_s", "env_steps")
            },
            "metric": metric,
            "median_final": _median(scores),
            "min_final": float(np.min(scores)) if len(scores) == len(mine) else float("nan"),
        }
    return out


def _median(values: list) -> float:
    return float(np.median(values)) if values else float("nan")


def format_row(r: dict) -> str:
    """One Markdown table row."""
    if "error" in r:
        return f"| {r['task']} | {r['seed']} | error: {r['error'][:80]} | | | | | | |"
    final = r["final"]
    if final is None:
        shown = "-"
    elif "suite_return" in final:
        shown = f"return {final['suite_return']:.0f}"
    else:
        shown = f"{final['success']:.0%}"
    return (
        f"| {r['task']} | {r['seed']} | {'yes' if r['learned'] else 'NO'} | "
        f"{r['phase1_s']:.1f} | {r['phase2_s']:.1f} | {r['total_s']:.1f} | {r['env_steps']} | "
        f"{r['wall_s']:.0f} | {shown} |"
    )


def format_table(result: dict) -> str:
    """The rows, then one line of medians per task."""
    lines = [
        f"final score over {result['episodes']} episodes (not counted); curve points over "
        f"{result['curve_episodes']}",
        "| task | seed | learned | phase-1 s | phase-2 s | total s | env steps | wall s | final |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |",
        *(format_row(r) for r in result["rows"]),
    ]
    for task_name, s in result["summary"].items():
        lines.append(
            f"{task_name}: learned {s['learned']}/{s['seeds']}; medians: phase 1 "
            f"{s['median_phase1_s']:.1f} s, phase 2 {s['median_phase2_s']:.1f} s, total "
            f"{s['median_total_s']:.1f} s ({s['median_env_steps']:.0f} env steps), wall "
            f"{s['median_wall_s']:.0f} s; final {s['metric']}: median {s['median_final']:.3g}, "
            f"worst {s['min_final']:.3g}"
        )
    return "\n".join(lines)
