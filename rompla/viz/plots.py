"""``rompla plot``: PNG figures of a run for people who will not open a viewer.

Needs matplotlib (the ``plot`` extra); it is imported only here.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from rompla.viz.logger import split_at_wraps

if TYPE_CHECKING:
    from matplotlib.axes import Axes

    from rompla.bench.pipeline import Published

__all__ = ["draw_learning_curves", "plot_learning_curves", "plot_run", "plot_sweep"]

_WINDOW = 25


def _pyplot():
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as err:  # an optional extra
        raise ValueError("rompla plot needs matplotlib: pip install 'rompla[plot]'") from err
    return plt


def plot_run(run_dir: str | os.PathLike, *, out_dir: str | os.PathLike | None = None) -> list[Path]:
    """Write the figures of a ``rompla learn`` run as PNG files.

    Args:
        run_dir: the run's output folder (``phase1.json``, ``phase1_last.npz``, maybe
            ``phase2.json``).
        out_dir: where to write (default ``run_dir``).

    Returns:
        The files written: the last tree with its planned (yellow) and executed (red)
        trajectories per projection (Figs. 9-11), the executed state series (Fig. 12), the
        phase-1 error curve (Fig. 14) and, after phase 2, the tracking MSE (Fig. 15).

    Raises:
        FileNotFoundError: ``run_dir`` holds no phase-1 results.
    """
    run_dir = Path(run_dir)
    out = Path(out_dir) if out_dir is not None else run_dir
    out.mkdir(parents=True, exist_ok=True)
    last, summary = run_dir / "phase1_last.npz", run_dir / "phase1.json"
    if not last.is_file() or not summary.is_file():
        raise FileNotFoundError(f"{run_dir} holds no phase-1 results (phase1.json, {last.name})")
    plt = _pyplot()
    with np.load(last) as f:
        data = {k: f[k] for k in f.files}
    written = [*_trees(plt, data, out), _states(plt, data, out)]
    written.append(_phase1_errors(plt, json.loads(summary.read_text()), out))
    phase2 = run_dir / "phase2.json"
    if phase2.is_file():
        written.append(_phase2_errors(plt, json.loads(phase2.read_text()), out))
    return written


def _pairs(names: list[str]) -> list[tuple[int, int]]:
    wanted = [("theta_dot", "x"), ("theta", "theta_dot")]
    pairs = [(names.index(a), names.index(b)) for a, b in wanted if a in names and b in names]
    return pairs or [(0, 1)]


def _trees(plt, data: dict, out: Path) -> list[Path]:
    names = [str(n) for n in data["state_names"]]
    periodic = data["periodic"].astype(bool)
    parents, steps = data["tree_parents"], data["tree_edge_steps"]
    files = []
    for i, j in _pairs(names):
        fig, ax = plt.subplots(figsize=(7, 5))
        per = periodic[[i, j]]
        for k in range(1, len(parents)):
            edge = np.vstack(
                [data["tree_states"][parents[k]], data["tree_edge_states"][k, : steps[k]]]
            )
            for piece in split_at_wraps(edge[:, [i, j]], per):
                ax.plot(piece[:, 0], piece[:, 1], color="tab:blue", lw=0.4, alpha=0.5)
        for key, style, label in (
            ("plan_states", dict(color="gold", lw=2.5), "planned (model)"),
            ("executed_states", dict(color="red", lw=1.5, ls="--"), "executed (plant)"),
        ):
            for n, piece in enumerate(split_at_wraps(data[key][:, [i, j]], per)):
                ax.plot(piece[:, 0], piece[:, 1], label=label if n == 0 else None, **style)
        ax.set_xlabel(names[i])
        ax.set_ylabel(names[j])
        ax.set_title(f"Blind-RRT tree of the last iteration ({len(parents)} nodes)")
        ax.legend(loc="best")
        path = out / f"tree_{names[i]}-{names[j]}.png"
        fig.savefig(path, dpi=110, bbox_inches="tight")
        plt.close(fig)
        files.append(path)
    return files


def _states(plt, data: dict, out: Path) -> Path:
    names = [str(n) for n in data["state_names"]]
    periodic = data["periodic"].astype(bool)
    # Angles unwrapped along time, so that a swing through +-pi is no jump.
    executed, planned = (np.array(data[k]) for k in ("executed_states", "plan_states"))
    for series in (executed, planned):
        series[:, periodic] = np.unwrap(series[:, periodic], axis=0)
    dt = float(data["dt"])
    fig, axes = plt.subplots(len(names) + 1, 1, figsize=(7, 1.8 * (len(names) + 1)), sharex=True)
    for k, name in enumerate(names):
        axes[k].plot(
            dt * np.arange(len(planned)), planned[:, k], color="gold", lw=2.5, label="planned"
        )
        axes[k].plot(dt * np.arange(len(executed)), executed[:, k], "r--", label="executed")
        axes[k].set_ylabel(name)
    axes[0].legend(loc="best")
    actions = data["executed_actions"]
    # a file written before the actions were named has their count only
    action_names = data.get("action_names", [f"u{i}" for i in range(actions.shape[1])])
    for column, name in zip(actions.T, action_names, strict=True):
        axes[-1].step(dt * np.arange(len(column)), column, where="post", label=str(name))
    axes[-1].legend(loc="best")
    axes[-1].set_ylabel("action")
    axes[-1].set_xlabel("time (s)")
    path = out / "states.png"
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def _phase1_errors(plt, summary: dict, out: Path) -> Path:
    errors = np.array([r["final_error"] for r in summary["per_iteration"]])
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(
        np.arange(1, len(errors) + 1), errors, ".-", color="gray", lw=0.8, label="per iteration"
    )
    starts = np.arange(0, len(errors), _WINDOW)
    windows = [errors[s : s + _WINDOW] for s in starts]
    centres = starts + np.array([len(w) for w in windows]) / 2 + 0.5
    ax.plot(centres, [w.mean() for w in windows], "o-", color="tab:blue", label="window mean")
    ax.fill_between(
        centres,
        [w.min() for w in windows],
        [w.max() for w in windows],
        color="tab:blue",
        alpha=0.2,
        label=f"min-max per {_WINDOW} iterations",
    )
    ax.set_xlabel("iteration")
    ax.set_ylabel("final-state error (task metric)")
    ax.set_title(
        f"Phase 1: {'solved' if summary['success'] else 'not solved'} in "
        f"{summary['iterations']} iterations"
    )
    ax.legend(loc="best")
    path = out / "phase1_errors.png"
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def _phase2_errors(plt, summary: dict, out: Path) -> Path:
    episodes = summary["per_episode"]
    fig, ax = plt.subplots(figsize=(7, 4))
    x = [e["episode"] for e in episodes]
    mse = [e["tracking_mse"] for e in episodes]
    ax.plot(x, mse, "o-", color="tab:green")
    for e in episodes:
        if not e["success"]:
            ax.plot(e["episode"], e["tracking_mse"], "x", color="red", ms=10)
    ax.set_xlabel("episode")
    ax.set_ylabel("tracking MSE")
    ax.set_yscale("log")
    ax.set_title("Phase 2: GAL-MPC tracking error (x: failed episode)")
    path = out / "phase2_errors.png"
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def plot_sweep(result: dict, out_dir: str | os.PathLike) -> Path:
    """The spread over seeds of each cell of a sweep (its ``sweep.json``): a box of the real
    interaction and of the wall clock per cell, the runs as dots, failed ones hollow."""
    plt = _pyplot()
    cells = list(result["cells"])
    fig, axes = plt.subplots(1, 2, figsize=(5 + 1.2 * len(cells), 4), squeeze=False)
    for ax, key, label in zip(
        axes[0], ("real_interaction_s", "wall_s"), ("real interaction, s", "wall clock, s")
    ):
        for i, cell in enumerate(cells):
            runs = [r for r in result["runs"] if r["cell"] == cell and not r["error"]]
            values = np.array([r[key] for r in runs], float)
            if values.size:
                ax.boxplot(values, positions=[i], widths=0.5, showfliers=False)
            for r, v in zip(runs, values):
                ax.plot(i, v, "o", mfc="tab:blue" if r["success"] else "none", mec="tab:blue")
        ax.set_xticks(range(len(cells)), cells, rotation=20, ha="right", fontsize=8)
        ax.set_ylabel(label)
    fig.suptitle(f"{Path(result['sweep']).name}: spread over seeds (hollow: not solved)")
    path = Path(out_dir) / "spread.png"
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def plot_learning_curves(
    result: dict,
    path: str | os.PathLike,
    *,
    published: Mapping[str, Sequence[Published]] | None = None,
) -> None:
    """``rompla bench pipeline``'s learning curves (its ``result``), one panel per task: the
    score against the seconds of interaction, a line per seed, and for a task in
    ``published`` those learners' reported interaction as marks above full success."""
    plt = _pyplot()
    tasks = list(result["summary"])
    fig, axes = plt.subplots(1, len(tasks), figsize=(5 * len(tasks), 3.6), squeeze=False)
    for ax, task_name in zip(axes[0], tasks, strict=True):
        rows = [r for r in result["rows"] if r["task"] == task_name]
        metric = result["summary"][task_name]["metric"]
        draw_learning_curves(ax, rows, metric, (published or {}).get(task_name, ()))
        ax.set_title(task_name)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def draw_learning_curves(
    ax: Axes, rows: Sequence[dict], metric: str, published: Sequence[Published]
) -> None:
    """Draw the ``rows``' curves (``metric`` against interaction) into ``ax``; a published
    learner is a mark just above full success spanning its reported range of seconds."""
    for r in rows:
        if r.get("curve"):
            x = [p["interaction_s"] for p in r["curve"]]
            ax.plot(x, [p[metric] for p in r["curve"]], marker=".", label=f"seed {r['seed']}")
    for i, anchor in enumerate(published):  # above full success, clear of the curves
        ax.errorbar(
            (anchor.low_s + anchor.high_s) / 2,
            1.06 + 0.06 * i,
            xerr=(anchor.high_s - anchor.low_s) / 2,
            fmt="Ds"[i % 2],
            color="black",
            capsize=3,
            label=f"{anchor.name} (published)",
        )
    ax.set_xlabel("real interaction while learning, s")
    ax.set_ylabel("suite return" if metric == "suite_return" else "success at 10 % noise")
    ax.legend(fontsize=7)
