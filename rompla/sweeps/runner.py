"""``rompla sweep``: every run of a sweep file, each in its own folder, and one table of them all.

A run is a :func:`rompla.learn` (or its phase 1) from scratch in ``DIR/<task>/<cell>/seed-<s>/``,
then the evaluation the sweep file asks for; when it ends, ``result.json`` is written beside its
outputs.  Running the same sweep again skips every run with a ``result.json`` and resumes one
interrupted mid-way from its checkpoints (on a shared disk; a Ray worker's checkpoints stay with
it, so such a run starts over).  A run that raises, or whose worker dies, is retried once, then
reported in the table with its error.
"""

from __future__ import annotations

import csv
import io
import json
import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

import numpy as np

from rompla.persistence import write_json
from rompla.sweeps.executor import Executor, JobError, or_local, run_jobs
from rompla.sweeps.spec import RunSpec, SweepSpec

__all__ = ["FIGURES", "learn_run", "run_sweep", "table"]

RESULT_FILE = "result.json"
# A run's figures in the table, and how the table names them.
FIGURES = {
    "success": "solved",
    "phase1_iterations": "iterations",
    "phase2_episodes": "episodes",
    "real_interaction_s": "interaction s",
    "wall_s": "wall s",
    "eval_success": "eval success",
}


def learn_run(run: RunSpec, run_dir: str | None) -> dict:
    """One run of a sweep, from scratch or from its checkpoints in ``run_dir``.

    Args:
        run: what to learn.
        run_dir: the run's folder on a disk the driver shares (None: a temporary folder, whose
            files come back in the result).

    Returns:
        ``summary`` (the run's figures, evaluation included) and ``files`` (relative path ->
        bytes; empty when ``run_dir`` was given).
    """
    from rompla.phases.pipeline import learn, learn_phase1

    plant, task, settings = run.settings()
    with tempfile.TemporaryDirectory(prefix="rompla-run-") as tmp:
        out = Path(run_dir or tmp)
        resume = (out / "phase1" / "state.json").is_file()
        options = dict(settings=settings, seed=run.seed, out_dir=out, resume=resume)
        if run.phase == "1":
            kipla = learn_phase1(plant, task, **options)
            summary = {**kipla.summary(), "phase1_iterations": len(kipla.history)}
            summary.pop("per_iteration")
            controller = None
        else:
            result = learn(plant, task, **options)
            summary, controller = dict(result.summary), result.controller
        summary["eval_success"] = None
        if controller is not None and run.evaluation.episodes:
            summary["eval_success"] = _evaluate(run, controller, task, plant)
        files = {} if run_dir else _files(out)
    return {"summary": summary, "files": files}


def _evaluate(run: RunSpec, controller: object, task: object, plant: object) -> float:
    from rompla.phases.episodes import evaluate
    from rompla.plants.base import ProcessNoise

    half_range = float(np.max(np.asarray(plant.action_high) - plant.action_low) / 2)
    noise = ProcessNoise(force_std=run.evaluation.noise * half_range)

    def make_plant(seed: int) -> object:
        return run.task.load(noise=noise, rng=seed)[0]

    score = evaluate(
        controller, make_plant, task, episodes=run.evaluation.episodes, seconds=task.horizon
    )
    return score["success_rate"]


def _files(folder: Path) -> dict[str, bytes]:
    return {
        str(path.relative_to(folder)): path.read_bytes()
        for path in sorted(folder.rglob("*"))
        if path.is_file()
    }


def run_sweep(
    spec: SweepSpec,
    out_dir: str | os.PathLike,
    *,
    executor: Executor | None = None,
    on_run: Callable[[RunSpec, dict], None] | None = None,
    job: Callable[[RunSpec, str | None], dict] = learn_run,
) -> dict:
    """Make every run of ``spec`` not yet finished in ``out_dir``, then write the table.

    Args:
        spec: the sweep.
        out_dir: its folder; each run gets ``out_dir/<run.name>``.
        executor: where runs go (default: a local pool of every core).
        on_run: called with each run and its row as it finishes (or is found finished).
        job: ``(run, run_dir) -> {"summary", "files"}`` (default :func:`learn_run`).

    Returns:
        The table (:func:`table`), also written to ``out_dir/sweep.json``, ``sweep.csv`` and
        ``sweep.md``.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    runs = {run.name: run for run in spec.runs}
    rows: dict[str, dict] = {}

    def record(name: str, row: dict) -> None:
        rows[name] = row
        if on_run is not None:
            on_run(runs[name], row)

    def done(name: str, result: dict | JobError) -> None:
        folder = out / name
        if isinstance(result, JobError):
            row = {"error": str(result)}
        else:
            if result["files"]:  # a remote run's whole folder: nothing stale of an older attempt
                shutil.rmtree(folder, ignore_errors=True)
            for relative, data in result["files"].items():
                path = folder / relative
                path.parent.mkdir(parents=True, exist_ok=True)
                path.write_bytes(data)
            row = {"error": None, **result["summary"]}
            write_json(folder / RESULT_FILE, row)  # last: the run is finished
        record(name, row)

    with or_local(executor) as executor:
        todo = []
        for name, run in runs.items():
            finished = out / name / RESULT_FILE
            if finished.is_file():
                record(name, json.loads(finished.read_text()))
                continue
            (out / name).mkdir(parents=True, exist_ok=True)
            run_dir = str(out / name) if executor.shared_disk else None
            todo.append((name, job, (run, run_dir)))
        run_jobs(executor, todo, on_done=done)
    result = table(spec, rows)
    write_json(out / "sweep.json", result)
    (out / "sweep.csv").write_text(_csv(result))
    (out / "sweep.md").write_text(format_table(result) + "\n")
    return result


def table(spec: SweepSpec, rows: dict[str, dict]) -> dict:
    """Every run's row and, per cell, the count solved and each figure's median and spread
    (the 25th and 75th percentiles) over its seeds, errors left out."""
    runs = [
        {"run": r.name, "cell": r.cell, "seed": r.seed, **rows.get(r.name, {"error": "not run"})}
        for r in spec.runs
    ]
    cells: dict[str, dict] = {}
    for cell in dict.fromkeys(r["cell"] for r in runs):
        members = [r for r in runs if r["cell"] == cell]
        ok = [r for r in members if not r["error"]]
        stats = {}
        for key in FIGURES:
            values = [float(r[key]) for r in ok if r.get(key) is not None]
            if values:
                q25, q50, q75 = np.percentile(values, [25, 50, 75])
                stats[key] = {"median": q50, "q25": q25, "q75": q75}
        cells[cell] = {
            "runs": len(members),
            "errors": len(members) - len(ok),
            "solved": sum(bool(r["success"]) for r in ok),
            "figures": stats,
        }
    return {"sweep": str(spec.path), "runs": runs, "cells": cells}


def format_table(result: dict) -> str:
    """Markdown: one row per run, then one per cell with its medians [25th-75th percentile]."""
    keys = list(FIGURES)
    lines = [
        "| run | seed | " + " | ".join(FIGURES.values()) + " | error |",
        "|" + " --- |" * (len(keys) + 3),
    ]
    for r in result["runs"]:
        values = ["" if r["error"] else _cell_value(r.get(k)) for k in keys]
        lines.append(
            f"| {r['run']} | {r['seed']} | " + " | ".join(values) + f" | {r['error'] or ''} |"
        )
    lines += ["", "| cell | solved | " + " | ".join(list(FIGURES.values())[1:]) + " | errors |"]
    lines.append("|" + " --- |" * (len(keys) + 2))
    for name, cell in result["cells"].items():
        values = []
        for key in keys[1:]:
            f = cell["figures"].get(key)
            values.append("" if f is None else f"{f['median']:.3g} [{f['q25']:.3g}-{f['q75']:.3g}]")
        lines.append(
            f"| {name} | {cell['solved']}/{cell['runs']} | " + " | ".join(values)
            + f" | {cell['errors']} |"
        )  # fmt: skip
    return "\n".join(lines)


def _cell_value(value: object) -> str:
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    return f"{value:.4g}" if isinstance(value, float) else str(value)


def _csv(result: dict) -> str:
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=["run", "cell", "seed", *FIGURES, "error"])
    writer.writeheader()
    for r in result["runs"]:
        writer.writerow({k: r.get(k) for k in writer.fieldnames})
    return buffer.getvalue()
