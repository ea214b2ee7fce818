"""GAL-MPC with the true cart-pole model: track a swing-up reference, then balance under noise.

1. A reference: horizon-mode GAL-MPC drives the noise-free cart-pole from the task's start towards
   the goal (no reference yet, only the goal); the states until 0.3 s after it entered the goal
   region are smoothed (section V-B-1) and become the reference.
2. Episodes of ``--seconds`` under force noise of each ``--noise`` level, for each ``--modes``;
   prints success rate, tracking MSE and the controller's time per ``act``.

Usage::

    python examples/galmpc_true_model.py --episodes 3 --noise 0 1 --modes horizon one_step
"""

from __future__ import annotations

import argparse
import time

import numpy as np

import rompla
from rompla.control.galmpc import GALMPC, GALMPCConfig
from rompla.control.smoothing import smooth
from rompla.learning.model import TrueModel
from rompla.phases.episodes import run_episode


def make_reference(*, seed: int = 0, after_goal: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
    """A swing-up reference ``(times (K+1,), states (K+1, nx))`` ending inside the goal region."""
    plant, task = rompla.make("cartpole-swingup")
    controller = GALMPC.for_plant(TrueModel.cartpole(plant), plant, task, rng=seed)
    states = [plant.reset(task.start)]
    goal_step = None
    for step in range(round(task.horizon / plant.dt)):
        state, valid = plant.step(controller.act(states[-1]))
        states.append(state)
        if not valid:
            break
        if goal_step is None and task.is_goal(state):
            goal_step = step + 1
        if goal_step is not None and step + 1 >= goal_step + round(after_goal / plant.dt):
            break
    if goal_step is None:
        raise RuntimeError("the reference run did not reach the goal")
    times = plant.dt * np.arange(len(states))
    smoothed = smooth(times, np.asarray(states), periodic=task.periodic)
    if not task.is_goal(smoothed[-1]):
        raise RuntimeError("the smoothed reference does not end in the goal region")
    return times, smoothed


def evaluate(
    mode: str,
    force_std: float,
    reference: tuple[np.ndarray, np.ndarray],
    *,
    episodes: int,
    seconds: float,
    seed: int = 0,
) -> dict[str, float]:
    """Success and goal-reached rates, mean tracking MSE and mean µs per ``act``."""
    successes, reached, mse, elapsed, steps = 0, 0, [], 0.0, 0
    for episode in range(episodes):
        plant, task = rompla.make(
            "cartpole-swingup",
            noise=rompla.ProcessNoise(force_std=force_std),
            rng=1000 * seed + episode,
        )
        controller = GALMPC.for_plant(
            TrueModel.cartpole(plant),
            plant,
            task,
            *reference,
            config=GALMPCConfig(mode=mode),
            rng=episode,
        )
        start = time.perf_counter()
        record = run_episode(controller, plant, task, seconds=seconds)
        elapsed += time.perf_counter() - start
        steps += len(record.actions)
        successes += record.success
        reached += record.reached_goal
        mse.append(record.tracking_mse)
    return {
        "success_rate": successes / episodes,
        "reached_rate": reached / episodes,
        "tracking_mse": float(np.mean(mse)),
        "us_per_act": 1e6 * elapsed / max(steps, 1),
    }


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--episodes", type=int, default=1, help="episodes per mode and noise")
    parser.add_argument("--seconds", type=float, default=10.0, help="episode length, s")
    parser.add_argument("--noise", type=float, nargs="+", default=[0.0, 1.0], help="force std, N")
    parser.add_argument(
        "--modes",
        nargs="+",
        default=["horizon", "one_step"],
        choices=["one_step", "horizon", "hybrid"],
    )
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    times, states = make_reference(seed=args.seed)
    end = np.round(states[-1], 3)
    print(f"reference: {len(times)} points over {times[-1]:.2f} s, ends at {end}")
    results: dict = {}
    for mode in args.modes:
        for force_std in args.noise:
            stats = evaluate(
                mode,
                force_std,
                (times, states),
                episodes=args.episodes,
                seconds=args.seconds,
                seed=args.seed,
            )
            print(
                f"{mode:9s} sigma={force_std:3.1f} N  success {stats['success_rate']:.2f}  "
                f"reached goal {stats['reached_rate']:.2f}  "
                f"tracking MSE {stats['tracking_mse']:.4f}  {stats['us_per_act']:.0f} us/act"
            )
            results.setdefault(mode, {})[force_std] = stats
    return results


if __name__ == "__main__":
    main()
