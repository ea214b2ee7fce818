"""``rompla bench starts``: a learned controller from whatever state the robot starts in.

On the paper's cart-pole, episodes start uniformly in :func:`start_box`: the pole at any angle,
the cart anywhere in [-1.5, 1.5] m, the velocities within half their sampling half-widths.
Per seed the pipeline learns twice from scratch:

- ``single``: on the paper's task, from its one start; the controller is then scored from the
  box, re-planning on its learned model where its reference does not reach;
- ``box``: on the task with the start box: phase 2 practises from starts drawn in it.

Each is scored over ``episodes`` episodes at a force noise of a tenth of the action half-range
(1 N), not counted as learning: success, how the episodes began (tracking a reference,
regulating, planning), the wall clock of that decision at the reset (median, max), and the
control step's wall clock during the episodes (median, p99, max) against the control period.
The ``box`` row's interaction, beside the ``single`` row's, is what learning over the
distribution costs.

On ``dmc:cartpole-swingup`` the suite draws its own starts: its controller is learned as
``rompla learn`` does and scored by the suite's return over ``episodes`` (at most 10) episodes,
re-planning at each reset where needed.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence

import numpy as np

from rompla.bench.pipeline import seeds_of
from rompla.bench.rows import RowsFile, run_rows
from rompla.bench.scoring import TimedController, score
from rompla.phases.pipeline import learn
from rompla.sweeps.executor import Executor
from rompla.tasks.registry import make
from rompla.tasks.task import Task

__all__ = ["MODES", "TASKS", "format_row", "format_table", "run", "start_box", "starts_one"]

TASKS = ("cartpole-swingup", "dmc:cartpole-swingup")
MODES = ("single", "box")
# The box on the paper's cart-pole: these positions, the velocities within this
# fraction of their sampling half-widths.
POSITIONS = {"theta": (-np.pi, np.pi), "x": (-1.5, 1.5)}
VELOCITY_FRACTION = 0.5


def start_box(task: Task) -> tuple[np.ndarray, np.ndarray]:
    """The benchmark's start box (low, high) (nx,) of a cart-pole task (module docstring)."""
    centre = (task.sample_low + task.sample_high) / 2
    half = VELOCITY_FRACTION * (task.sample_high - task.sample_low) / 2
    low, high = centre - half, centre + half
    for name, (lo, hi) in POSITIONS.items():
        i = task.state_names.index(name)
        low[i], high[i] = lo, hi
    return low, high


def starts_one(task_name: str, seed: int, mode: str, episodes: int) -> dict:
    """One row: learn ``task_name`` with ``seed`` (``mode`` as in the module docstring), then
    score its controller from the starts."""
    plant, task = make(task_name)
    suite = task_name.startswith("dmc:")
    boxed = None if suite else task.with_start_box(*start_box(task))
    start = time.perf_counter()
    result = learn(plant, boxed if mode == "box" else task, seed=seed)
    wall = time.perf_counter() - start
    s = result.summary
    row = {
        "task": task_name,
        "seed": seed,
        "mode": mode,
        "learned": s["success"],
        "phase1_s": s["phase1_real_interaction_s"],
        "phase2_s": s["phase2_real_interaction_s"],
        "total_s": s["real_interaction_s"],
        "phase2_episodes": s["phase2_episodes"],
        "wall_s": wall,
        "period_ms": 1e3 * plant.dt,
        "score": None,
    }
    if result.controller is None:
        return row
    timed = TimedController(result.controller)
    row["score"] = score(
        timed, task_name, episodes=episodes, seed=30_000 + seed, task=boxed, details=True
    )
    steps = 1e3 * np.asarray(timed.step_s)
    row["step_ms"] = {
        "median": float(np.median(steps)),
        "p99": float(np.percentile(steps, 99)),
        "max": float(np.max(steps)),
        "over_period": float(np.mean(steps > row["period_ms"])),
    }
    row["library"] = len(result.controller.library)
    return row


def run(
    *,
    tasks: Sequence[str] = ("cartpole-swingup",),
    seeds: int = 3,
    episodes: int = 100,
    executor: Executor | None = None,
    rows_path: str | os.PathLike | None = None,
    on_row: Callable[[dict], None] | None = None,
    job: Callable[[str, int, str, int], dict] = starts_one,
) -> dict:
    """Every task on its first ``seeds`` seeds, both modes on the cart-pole.

    Args:
        tasks: registry names (:data:`TASKS`).
        seeds: seeds per task.
        episodes: scoring episodes per row (dm_control: suite episodes).
        executor: where the runs go, one job each (default: a local process per core).
        rows_path: a JSON-lines file of finished rows; given an interrupted run's, it goes on.
        on_row: called with each finished row.
        job: ``(task, seed, mode, episodes) -> row`` (default :func:`starts_one`).

    Returns:
        The options and the rows by task, seed and mode.
    """
    if seeds < 1 or episodes < 1:
        raise ValueError("seeds and episodes must be >= 1")
    header = {"bench": "starts", "episodes": episodes}
    rows_file = RowsFile(rows_path, header, key=lambda r: (r["task"], r["seed"], r["mode"]))
    keys = [
        (t, s, m)
        for t in tasks
        for s in seeds_of(t, seeds)
        for m in (("suite",) if t.startswith("dmc:") else MODES)
    ]
    rows = run_rows(
        rows_file, keys, job, lambda key: (*key, episodes), executor=executor, on_row=on_row,
        failed=lambda key, err: {"task": key[0], "seed": key[1], "mode": key[2], "error": str(err)},
    )  # fmt: skip
    return {**header, "rows": rows}


def format_row(r: dict) -> str:
    """One Markdown table row."""
    head = f"| {r['task']} | {r['seed']} | {r['mode']} |"
    if "error" in r:
        return f"{head} error: {r['error'][:80]} |"
    learned = "yes" if r["learned"] else "NO"
    sc = r["score"]
    if sc is None:
        return f"{head} {learned} | {r['total_s']:.1f} | {r['phase2_episodes']} | - |"
    shown = f"{sc['suite_return']:.0f}" if "suite_return" in sc else f"{sc['success']:.0%}"
    kinds = " ".join(f"{k} {n}" for k, n in sc.get("start_kinds", {}).items())
    if "replans" in sc:
        kinds += f"; re-planned {sc['replans']}x during episodes"
    step = r["step_ms"]
    reset = (
        f"{sc['start_s_median']:.2f} / {sc['start_s_max']:.2f}" if "start_s_median" in sc else "-"
    )
    return (
        f"{head} {learned} | {r['total_s']:.1f} | {r['phase2_episodes']} | {shown} | {kinds} | "
        f"{reset} | {step['median']:.2f} / {step['p99']:.2f} / {step['max']:.1f} "
        f"({r['period_ms']:.0f}) | {r['wall_s']:.0f} |"
    )


def format_table(result: dict) -> str:
    """The rows."""
    return "\n".join(
        [
            f"scored over {result['episodes']} episodes from the starts (not counted)",
            "| task | seed | learned on | learned | interaction s | phase-2 episodes | success "
            "/ return | began by | reset s median / max | step ms median / p99 / max (period) "
            "| wall s |",
            "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
            *(format_row(r) for r in result["rows"]),
        ]
    )
