"""``rompla bench generality``: systems nobody tuned for, learned end to end with the defaults.

A seeded family of cart-poles and torque-limited pendulums (the bench's own seed is printed) is
written as MJCF by :mod:`rompla.plants.builder` and learned from scratch with the settings
:func:`~rompla.phases.settings.derive_settings` gives, then each controller is evaluated under a
force/torque noise of 10 % of its limit.  A drawn system that Blind-RRT cannot swing up with its
true dynamics (the MuJoCo model itself) within a generous budget is infeasible: it is replaced by
the next draw and counted.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterator
from dataclasses import replace

import mujoco
import numpy as np

from rompla.bench.rows import RowsFile
from rompla.learning.model import TrueModel
from rompla.phases.episodes import evaluate
from rompla.phases.pipeline import LearnResult, learn
from rompla.phases.settings import derive_settings
from rompla.planning.blind_rrt import BlindRRT
from rompla.plants.base import ProcessNoise
from rompla.plants.builder import cartpole_mjcf, pendulum_mjcf
from rompla.plants.mujoco_plant import MujocoPlant
from rompla.sweeps.executor import Executor, JobError, or_local, run_jobs
from rompla.tasks.task import Task

__all__ = [
    "draw",
    "fall_speed",
    "feasible",
    "format_row",
    "format_table",
    "learn_drawn",
    "learn_one",
    "run",
    "summarise",
    "system",
    "why",
]

GRAVITY = 9.8
HORIZON = 10.0
KINDS = ("cartpole", "pendulum")
ROBUST = 0.9  # the evaluation success a learned controller needs
FEASIBILITY_NODES = 5  # times the derived node budget


def draw(kind: str, rng: np.random.Generator) -> dict:
    """One system's parameters, uniform in the issue's ranges."""
    u = rng.uniform
    if kind == "cartpole":
        return {
            "cart_mass": u(0.3, 3.0),
            "pole_mass": u(0.05, 1.0),
            "pole_length": u(0.3, 1.5),
            "cart_damping": u(0.0, 0.5),
            "hinge_damping": u(0.0, 0.01),
            "force_limit": u(5.0, 20.0),
            "rail": u(1.5, 3.0),
            "start_fraction": u(-0.8, 0.8),  # of the rail
        }
    mass, length = u(0.2, 2.0), u(0.3, 1.0)
    return {
        "mass": mass,
        "length": length,
        "torque_limit": u(0.3, 0.7) * mass * GRAVITY * length / 2,
    }


def fall_speed(length: float) -> float:
    """Twice a uniform rod's angular speed after falling from upright to hanging."""
    return 2.0 * np.sqrt(3.0 * GRAVITY / length)


def system(kind: str, params: dict) -> tuple[MujocoPlant, Task, float]:
    """The plant, task and noise level (10 % of the limit) of drawn ``params``."""
    if kind == "cartpole":
        p = dict(params)
        fraction = p.pop("start_fraction")
        text = cartpole_mjcf(gravity=GRAVITY, **p)
        state = ("hinge", "hinge_dot", "slider_dot", "slider")
        plant = MujocoPlant(mujoco.MjModel.from_xml_string(text))
        rail = p["rail"]
        high = np.array([np.pi, fall_speed(p["pole_length"]), 5.0, rail])
        values = {"start": [-np.pi, 0.0, 0.0, fraction * rail], "goal": np.zeros(4)}
        tolerance = [0.2, 1.0, 0.5, 0.3]
        limit = p["force_limit"]
    else:
        text = pendulum_mjcf(gravity=GRAVITY, **params)
        state = ("hinge", "hinge_dot")
        plant = MujocoPlant(mujoco.MjModel.from_xml_string(text))
        high = np.array([np.pi, fall_speed(params["length"])])
        values = {"start": [np.pi, 0.0], "goal": np.zeros(2)}
        tolerance = [0.2, 1.0]
        limit = params["torque_limit"]
    order = [plant.state_names.index(n) for n in state]  # the task in the plant's own order
    inverse = np.argsort(order)
    task = Task(
        name=f"generated-{kind}",
        state_names=plant.state_names,
        start=np.asarray(values["start"], float)[inverse],
        goal=np.asarray(values["goal"], float)[inverse],
        tolerance=np.asarray(tolerance, float)[inverse],
        weights=(1.0 / high)[inverse],
        sample_low=-high[inverse],
        sample_high=high[inverse],
        periodic=plant.periodic,
        horizon=HORIZON,
    )
    return plant, task, 0.1 * limit


def feasible(plant: MujocoPlant, task: Task, *, seed: int, max_time_s: float | None = None) -> bool:
    """Blind-RRT reaches the goal with the true dynamics within a generous budget: five times
    the derived node budget (and ``max_time_s``, if given).

    The verdict is the seed's alone by default: a wall-clock limit (60 s, once) made it the
    machine's load's, and on a loaded machine four feasible cart-poles of the bench's draws
    (9,600-14,000 nodes, 44-67 s) were replaced as infeasible."""
    planner_config = derive_settings(plant, task).kipla.planner
    config = replace(
        planner_config,
        max_nodes=FEASIBILITY_NODES * planner_config.max_nodes,
        max_time_s=max_time_s,
    )
    planner = BlindRRT.for_plant(TrueModel.of_plant(plant), plant, task, config=config, rng=seed)
    return planner.plan().reached_goal


def why(result: LearnResult, eval_success: float | None) -> str:
    """Why a system was not learned and robust ("" if it was)."""
    summary = result.summary
    if not summary["phase1_success"]:
        history = result.kipla.history
        tolerance = result.kipla.config.match_tolerance
        reached = [r for r in history if r.plan_reached_goal]
        closest = min((r.divergence for r in reached), default=np.inf)
        missed = sum(r.divergence <= tolerance for r in reached)
        return (
            f"phase 1: {len(reached)} of {len(history)} plans reached the goal in the model; their "
            f"closest execution diverged by {closest:.2f} (a match is <= {tolerance})"
            + (
                f"; {missed} matched, but ended outside the goal or left the valid region"
                if missed
                else ""
            )
        )
    if not summary["phase2_success"]:
        learner = result.closed_loop
        episodes, config = learner.history, learner.config
        won = f"phase 2: {sum(e.success for e in episodes)} of {len(episodes)} episodes succeeded"
        imagined = [e.imagined_success for e in episodes if e.imagined_success is not None]
        siblings = [e.sibling_wins / e.sibling_run for e in episodes if e.sibling_run]
        calibrated = [e for e in episodes if e.calibration_run]
        if calibrated:
            last = calibrated[-1]
            return (
                f"{won}; after {len(calibrated)} of them the noisy episodes in the model passed, "
                "but the model held tighter than the real system: none of its episodes held as "
                f"wide as the real success (last {last.calibration_spread:.2f} against "
                f"{last.hold_spread:.2f})"
            )
        if siblings and max(imagined) >= config.imagined_success:
            return (
                f"{won}; in sibling models at most {100 * max(siblings):.0f} % of the noisy "
                f"episodes did (a stop needs {100 * config.imagined_success:.0f} %)"
            )
        if imagined:
            return (
                f"{won}; in the model at most {100 * max(imagined):.0f} % of the noisy episodes "
                f"did (a stop needs {100 * config.imagined_success:.0f} %)"
            )
        return f"{won}, never {learner.required_in_a_row()} stable in a row"
    if eval_success is not None and eval_success < ROBUST:
        return f"evaluation: {100 * eval_success:.0f} % < {100 * ROBUST:.0f} %"
    return ""


def learn_one(kind: str, draw_index: int, params: dict, episodes: int) -> dict:
    """Check, learn and evaluate one drawn system: its table row (``infeasible`` rows are
    replaced by the next draw)."""
    return learn_drawn(
        *system(kind, params), kind=kind, draw_index=draw_index, params=params, episodes=episodes
    )


def learn_drawn(
    plant: MujocoPlant,
    task: Task,
    noise: float | tuple[float, ...],
    *,
    kind: str,
    draw_index: int,
    params: dict,
    episodes: int,
) -> dict:
    """The row of a drawn system: infeasible, or learned with the defaults and evaluated
    under ``noise`` (a force std, or one per actuator) over ``episodes``."""
    row = {"kind": kind, "draw": draw_index, "params": params, "infeasible": False}
    if not feasible(plant, task, seed=draw_index):
        return row | {"infeasible": True}
    start = time.perf_counter()
    result = learn(plant, task, seed=draw_index)
    row |= {
        "solved": bool(result.summary["success"]),
        "phase1_solved": bool(result.summary["phase1_success"]),
        "phase1_s": result.summary["phase1_real_interaction_s"],
        "phase2_s": result.summary["phase2_real_interaction_s"],
        "phase1_iterations": result.summary["phase1_iterations"],
        "phase2_episodes": result.summary["phase2_episodes"],
        "wall_s": time.perf_counter() - start,
        "noise": noise,
        "model_rfs": result.summary["model_rfs"],
        "eval_success": None,
    }
    if result.controller is not None:
        model = plant.model  # each evaluation plant steps its own MjData of this model

        def make_plant(s: int) -> MujocoPlant:
            return MujocoPlant(model, noise=ProcessNoise(force_std=noise), rng=s)

        score = evaluate(
            result.controller, make_plant, task, episodes=episodes, seconds=task.horizon, rng=1
        )
        row["eval_success"] = score["success_rate"]
        row["act_ms"] = score["mean_act_ms"]
    return row | {"why": why(result, row["eval_success"])}


def _draws(
    kind: str, seed: int, kinds: tuple[str, ...], draw: Callable[[str, np.random.Generator], dict]
) -> Iterator[dict]:
    """The endless, seeded draws of one kind (a stream of its own, so one kind's infeasible
    draws do not shift the other's)."""
    rng = np.random.default_rng([seed, kinds.index(kind)])
    while True:
        yield draw(kind, rng)


def run(
    *,
    seed: int = 2026,
    per_kind: int = 10,
    episodes: int = 50,
    executor: Executor | None = None,
    rows_path: str | os.PathLike | None = None,
    on_row: Callable[[dict], None] | None = None,
    job: Callable[[str, int, dict, int], dict] = learn_one,
    kinds: tuple[str, ...] = KINDS,
    draw: Callable[[str, np.random.Generator], dict] = draw,
    bench: str = "generality",
) -> dict:
    """Learn the first ``per_kind`` feasible systems of each kind drawn from ``seed``.

    Args:
        seed: the draws' seed.
        per_kind: feasible systems of each kind.
        episodes: evaluation episodes per learned controller.
        executor: where the systems are learned, one job each (default: a local process per
            core).
        rows_path: a JSON-lines file each finished row is appended to as it comes; a run given
            the file of an interrupted one goes on where it stopped.
        on_row: called with each finished row (e.g. to print it).
        job: ``(kind, draw, params, episodes) -> row`` (default :func:`learn_one`).
        kinds, draw, bench: the kinds of system, ``draw(kind, rng) -> params`` and the bench's
            name (another family of drawn systems, e.g. :mod:`rompla.bench.systems`).

    Returns:
        The seed, the rows of the feasible systems, the count of infeasible draws per kind,
        the counts learned and robust, and the medians.
    """
    header = {"bench": bench, "seed": seed, "episodes": episodes}
    rows_file = RowsFile(rows_path, header, key=lambda row: (row["kind"], row["draw"]))
    done = rows_file.done
    streams = {kind: enumerate(_draws(kind, seed, kinds, draw)) for kind in kinds}
    rows: dict[tuple[str, int], dict] = {}

    def accept(row: dict, *, record: bool) -> None:
        rows[(row["kind"], row["draw"])] = row
        if record:
            rows_file.append(row)
        if on_row is not None:
            on_row(row)

    def next_draw(kind: str) -> list:
        """The job of the next draw of ``kind`` to learn, the file's rows taken as they are."""
        while True:
            index, params = next(streams[kind])
            if (kind, index) not in done:
                return [((kind, index), job, (kind, index, params, episodes))]
            accept(done[(kind, index)], record=False)
            if not done[(kind, index)]["infeasible"]:
                return []

    def finished(key: tuple[str, int], row: dict | JobError) -> None:
        if isinstance(row, JobError):  # reported, not recorded: a rerun tries it again
            accept(_error_row(*key, row), record=False)
        else:
            accept(row, record=True)

    def more(key: tuple[str, int], row: dict | JobError) -> list:
        # an infeasible draw is replaced by the next one
        return next_draw(key[0]) if isinstance(row, dict) and row["infeasible"] else []

    jobs = [j for kind in kinds for _ in range(per_kind) for j in next_draw(kind)]
    with or_local(executor) as executor:
        run_jobs(executor, jobs, on_done=finished, more=more)
    ordered = sorted(rows, key=lambda k: (kinds.index(k[0]), k[1]))
    return summarise(seed, [rows[k] for k in ordered], kinds=kinds)


def _error_row(kind: str, index: int, error: JobError) -> dict:
    nan = float("nan")
    return {
        "kind": kind,
        "draw": index,
        "infeasible": False,
        "solved": False,
        "phase1_solved": False,
        "phase1_s": nan,
        "phase2_s": nan,
        "phase1_iterations": 0,
        "phase2_episodes": 0,
        "wall_s": nan,
        "eval_success": None,
        "why": f"error: {error}",
    }


def summarise(seed: int, rows: list[dict], *, kinds: tuple[str, ...] = KINDS) -> dict:
    """The bench's result from its rows (infeasible ones counted, not tabled)."""
    systems = [r for r in rows if not r["infeasible"]]
    good = [r for r in systems if r["solved"] and (r["eval_success"] or 0) >= ROBUST]
    return {
        "seed": seed,
        "systems": len(systems),
        "infeasible_draws": {
            k: sum(r["infeasible"] and r["kind"] == k for r in rows) for k in kinds
        },
        "learned": sum(r["solved"] for r in systems),
        "learned_and_robust": len(good),
        "median": {
            k: float(np.nanmedian([r[k] for r in systems])) if systems else float("nan")
            for k in ("phase1_s", "phase2_s", "wall_s")
        },
        "rows": systems,
    }


def format_row(r: dict, *, model: bool = False) -> str:
    """One system's table row; with ``model``, the model's receptive fields and the
    controller's time per step too."""
    if r["infeasible"]:
        return f"| {r['kind']} draw {r['draw']} | infeasible: replaced by the next draw |"
    ev = "-" if r["eval_success"] is None else f"{100 * r['eval_success']:.0f} %"
    sizes = ""
    if model:
        act = "-" if r.get("act_ms") is None else f"{r['act_ms']:.1f}"
        sizes = f"| {r.get('model_rfs', '-')} | {act} "
    return (
        f"| {r['kind']} {r['draw']} | {'yes' if r['solved'] else 'NO'} | {r['phase1_s']:.1f} "
        f"| {r['phase2_s']:.1f} | {r['phase1_iterations']} | {r['phase2_episodes']} "
        f"| {r['wall_s']:.0f} | {ev} {sizes}| {r['why']} |"
    )


def format_table(result: dict, *, model: bool = False) -> str:
    """The bench's table (``model`` as in :func:`format_row`) and its totals."""
    sizes = ("| RFs | ms per step ", "| --- | --- ") if model else ("", "")
    lines = [
        f"bench seed {result['seed']}; infeasible draws replaced: {result['infeasible_draws']}",
        "| system (draw) | solved | phase-1 s | phase-2 s | iterations | episodes | wall s "
        f"| eval {sizes[0]}| why not |",
        f"| --- | --- | --- | --- | --- | --- | --- | --- {sizes[1]}| --- |",
    ]
    lines += [format_row(r, model=model) for r in result["rows"]]
    m = result["median"]
    lines.append(
        f"learned {result['learned']}/{result['systems']}, learned and >= {100 * ROBUST:.0f} % in "
        f"evaluation {result['learned_and_robust']}/{result['systems']}; medians: phase 1 "
        f"{m['phase1_s']:.1f} s, phase 2 {m['phase2_s']:.1f} s, wall {m['wall_s']:.0f} s"
    )
    return "\n".join(lines)
