"""``rompla bench generality``: systems nobody tuned for, learned end to end with the defaults.

A seeded family of cart-poles and torque-limited pendulums (the bench's own seed is printed) is
written as MJCF by :mod:`rompla.plants.builder` and learned from scratch with the settings
:func:`~rompla.phases.settings.derive_settings` gives, then each controller is evaluated under a
force/torque noise of 10 % of its limit.  A drawn system that Blind-RRT cannot swing up with its
true dynamics (the MuJoCo model itself) within a generous budget is infeasible: it is replaced by
the next draw and counted.
"""

from __future__ import annotations

import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import replace

import mujoco
import numpy as np

from rompla.learning.model import TrueModel
from rompla.phases.episodes import evaluate
from rompla.phases.pipeline import learn
from rompla.phases.settings import derive_settings
from rompla.planning.blind_rrt import BlindRRT
from rompla.plants.base import ProcessNoise
from rompla.plants.builder import cartpole_mjcf, pendulum_mjcf
from rompla.plants.mujoco_plant import MujocoPlant
from rompla.tasks.task import Task

__all__ = ["draw", "format_table", "run", "system"]

GRAVITY = 9.8
HORIZON = 10.0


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


def _speed(length: float) -> float:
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
        high = np.array([np.pi, _speed(p["pole_length"]), 5.0, rail])
        values = {"start": [-np.pi, 0.0, 0.0, fraction * rail], "goal": np.zeros(4)}
        tolerance = [0.2, 1.0, 0.5, 0.3]
        limit = p["force_limit"]
    else:
        text = pendulum_mjcf(gravity=GRAVITY, **params)
        state = ("hinge", "hinge_dot")
        plant = MujocoPlant(mujoco.MjModel.from_xml_string(text))
        high = np.array([np.pi, _speed(params["length"])])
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


def feasible(plant: MujocoPlant, task: Task, *, seed: int, max_time_s: float = 60.0) -> bool:
    """Blind-RRT reaches the goal with the true dynamics within a generous budget."""
    planner_config = derive_settings(plant, task).kipla.planner
    config = replace(planner_config, max_nodes=20000, max_time_s=max_time_s)
    planner = BlindRRT.for_plant(TrueModel.of_plant(plant), plant, task, config=config, rng=seed)
    return planner.plan().reached_goal


def _one(job: tuple[str, int, dict, int]) -> dict:
    kind, index, params, episodes = job
    plant, task, noise = system(kind, params)
    start = time.perf_counter()
    result = learn(plant, task, seed=index)
    row = {
        "kind": kind,
        "index": index,
        "params": params,
        "solved": bool(result.summary["success"]),
        "phase1_solved": bool(result.summary["phase1_success"]),
        "phase1_s": result.summary["phase1_real_interaction_s"],
        "phase2_s": result.summary["phase2_real_interaction_s"],
        "phase1_iterations": result.summary["phase1_iterations"],
        "phase2_episodes": result.summary["phase2_episodes"],
        "wall_s": time.perf_counter() - start,
        "noise": noise,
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
    return row


def run(*, seed: int = 2026, per_kind: int = 10, episodes: int = 50, workers: int = 2) -> dict:
    """Draw ``per_kind`` feasible systems of each kind from ``seed`` and learn each."""
    rng = np.random.default_rng(seed)
    jobs, infeasible = [], {"cartpole": 0, "pendulum": 0}
    for kind in ("cartpole", "pendulum"):
        found = 0
        while found < per_kind:
            params = draw(kind, rng)
            plant, task, _ = system(kind, params)
            if not feasible(plant, task, seed=found):
                infeasible[kind] += 1
                continue
            jobs.append((kind, found, params, episodes))
            found += 1
    with ProcessPoolExecutor(max_workers=workers) as pool:
        rows = list(pool.map(_one, jobs))
    good = [r for r in rows if r["solved"] and (r["eval_success"] or 0) >= 0.9]
    return {
        "seed": seed,
        "systems": len(rows),
        "infeasible_draws": infeasible,
        "learned": sum(r["solved"] for r in rows),
        "learned_and_robust": len(good),
        "median": {
            k: float(np.median([r[k] for r in rows])) for k in ("phase1_s", "phase2_s", "wall_s")
        },
        "rows": rows,
    }


def format_table(result: dict) -> str:
    lines = [
        f"bench seed {result['seed']}; infeasible draws replaced: {result['infeasible_draws']}",
        "| system | solved | phase-1 s | phase-2 s | iterations | episodes | wall s | eval |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for r in result["rows"]:
        ev = "-" if r["eval_success"] is None else f"{100 * r['eval_success']:.0f} %"
        lines.append(
            f"| {r['kind']} {r['index']} | {'yes' if r['solved'] else 'NO'} | {r['phase1_s']:.1f} "
            f"| {r['phase2_s']:.1f} | {r['phase1_iterations']} | {r['phase2_episodes']} "
            f"| {r['wall_s']:.0f} | {ev} |"
        )
    m = result["median"]
    lines.append(
        f"learned {result['learned']}/{result['systems']}, learned and >= 90 % in evaluation "
        f"{result['learned_and_robust']}/{result['systems']}; medians: phase 1 "
        f"{m['phase1_s']:.1f} s, phase 2 {m['phase2_s']:.1f} s, wall {m['wall_s']:.0f} s"
    )
    return "\n".join(lines)
