"""``rompla bench closed-loop``: the whole pipeline, then its controller under noise.

Per seed: RoMPLA learns the task from scratch; its controller (horizon-mode GAL-MPC with the learned
model) is evaluated under random force disturbances and start perturbations, beside the paper's
one-step mode with the same model and the phase-1 open-loop plan replayed under the same noise.
Optionally phase 2 is run a second time from the same phase-1 model with the active-learning term
on (K > 0), to measure what it changes.
"""

from __future__ import annotations

import copy
import time
from dataclasses import replace

import numpy as np

from rompla.control.controller import Controller
from rompla.control.smoothing import make_reference
from rompla.phases.closed_loop import ClosedLoopLearner
from rompla.phases.episodes import evaluate
from rompla.phases.pipeline import learn
from rompla.phases.settings import derive_settings
from rompla.plants.base import ProcessNoise
from rompla.sweeps.executor import Executor, map_jobs, or_local
from rompla.tasks.registry import make

__all__ = ["format_table", "run"]


class _OpenLoop:
    """The phase-1 plan as a "controller": its actions in order, then zero."""

    def __init__(self, actions: np.ndarray) -> None:
        self.actions = actions
        self.t = 0

    def reset(self, state: np.ndarray | None = None) -> None:
        self.t = 0

    def act(self, state: np.ndarray) -> np.ndarray:
        self.t += 1
        if self.t <= len(self.actions):
            return self.actions[self.t - 1]
        return np.zeros(self.actions.shape[1])


def _plants(task: str, sigma: float):
    def make_plant(seed: int):
        return make(task, noise=ProcessNoise(force_std=sigma), rng=seed)[0]

    return make_plant


def run(
    *,
    task: str = "cartpole-swingup",
    seeds: int = 3,
    first_seed: int = 0,
    episodes: int = 100,
    noise: tuple[float, ...] = (0.5, 1.0, 2.0),
    start_noise: float = 0.5,
    active_K: float | None = 5.0,
    executor: Executor | None = None,
) -> dict:
    """Learn from scratch for each seed and evaluate.

    Args:
        task: the task.
        seeds: learning runs, with seeds ``first_seed, first_seed + 1, ...``.
        first_seed: the first seed.
        episodes: evaluation episodes per noise level (and per mode).
        noise: force-disturbance stds, N.
        start_noise: start perturbation std in units of the goal tolerance, applied at the
            middle noise level as an extra condition (0: none).
        active_K: also rerun phase 2 from the same phase-1 model with this K (None: skip).
        executor: where the seeds run, one job each (default: a local process per core).
    """
    seed_list = list(range(first_seed, first_seed + seeds))
    jobs = [
        (s, run_seed, (task, s, episodes, tuple(noise), start_noise, active_K)) for s in seed_list
    ]
    with or_local(executor) as executor:
        done = map_jobs(executor, jobs, what="bench closed-loop")
    results = [done[s] for s in seed_list]
    return {"task": task, "episodes": episodes, "noise": list(noise), "runs": results}


def run_seed(
    task: str,
    seed: int,
    episodes: int,
    noise: tuple[float, ...],
    start_noise: float,
    active_K: float | None,
) -> dict:
    """One seed of :func:`run`: learn from scratch, then every evaluation."""
    settings = derive_settings(*make(task))
    plant, spec = make(task)
    start = time.perf_counter()
    learned = learn(plant, spec, seed=seed)
    wall = time.perf_counter() - start
    row = {"seed": seed, **learned.summary, "wall_s": wall}
    if learned.controller is None:
        return row
    controller = learned.controller
    one_step = Controller.for_plant(
        controller.model,
        plant,
        spec,
        controller.reference_times,
        controller.reference_states,
        config=replace(controller.config, mode="one_step"),
        rng=seed,
    )
    replay = _OpenLoop(learned.kipla.last_plan.actions)
    row["eval"] = {}
    for sigma in noise:
        cell = {}
        for name, ctrl in (
            ("horizon", controller),
            ("one_step", one_step),
            ("open_loop", replay),
        ):
            cell[name] = evaluate(
                ctrl, _plants(task, sigma), spec, episodes=episodes, rng=1000 + seed
            )
        row["eval"][f"{sigma:g}N"] = cell
    if start_noise:
        mid = noise[len(noise) // 2]
        row["eval"][f"{mid:g}N+start"] = {
            "horizon": evaluate(
                controller,
                _plants(task, mid),
                spec,
                episodes=episodes,
                start_noise=start_noise * spec.tolerance,
                rng=2000 + seed,
            )
        }
    # Controller step latency as measured over the middle noise level's episodes.
    middle = row["eval"][f"{noise[len(noise) // 2]:g}N"]
    row["latency_us"] = {m: 1e3 * middle[m]["mean_act_ms"] for m in ("horizon", "one_step")}
    if active_K is not None:
        row["active_learning"] = _active(learned, task, seed, active_K, settings, episodes)
    return row


def _active(learned, task: str, seed: int, K: float, settings, episodes: int) -> dict:
    """Phase 2 again, from a copy of the phase-1 model, with the active-learning term."""
    plant, spec = make(task)
    execution = learned.kipla.last_execution
    times = plant.dt * np.arange(len(execution.states))
    reference = make_reference(times, execution.states, spec)
    config = replace(settings.phase2, mpc=replace(settings.phase2.mpc, K=K))
    controller = Controller.for_plant(
        copy.deepcopy(learned.phase1_model),
        plant,
        spec,
        times,
        reference,
        config=config.mpc,
        rng=seed,
    )
    learner = ClosedLoopLearner(plant, spec, controller, config=config, rng=seed + 1)
    learner.run()
    score = evaluate(controller, _plants(task, 1.0), spec, episodes=episodes, rng=1000 + seed)
    return {
        "K": K,
        "phase2_episodes": len(learner.history),
        "solved": learner.solved,
        "phase2_real_interaction_s": learner.real_interaction_s,
        "eval_1N": score,
    }


def format_table(result: dict) -> str:
    """One block per seed: learning figures, then success rates per noise level and mode."""
    lines = [f"{result['task']}: {result['episodes']} evaluation episodes per cell"]
    for row in result["runs"]:
        lines.append(
            f"seed {row['seed']}: success {row['success']}, phase-1 iterations "
            f"{row['phase1_iterations']}, phase-2 episodes {row['phase2_episodes']}, real "
            f"interaction {row['real_interaction_s']:.1f} s, wall {row['wall_s']:.1f} s"
        )
        for condition, cell in row.get("eval", {}).items():
            rates = "  ".join(
                f"{mode} {score['success_rate']:.0%} (goal {score['reached_goal_rate']:.0%})"
                for mode, score in cell.items()
            )
            lines.append(f"  {condition:>10}: {rates}")
        if "latency_us" in row:
            lat = row["latency_us"]
            lines.append(
                f"  step latency: horizon {lat['horizon']:.0f} us, one-step "
                f"{lat['one_step']:.0f} us"
            )
        if "active_learning" in row:
            a = row["active_learning"]
            lines.append(
                f"  K={a['K']:g}: phase-2 episodes {a['phase2_episodes']}, "
                f"1 N success {a['eval_1N']['success_rate']:.0%}"
            )
    return "\n".join(lines)
