"""Blind-RRT with the true cart-pole model (eqs. 5-6): plan a swing-up, replay it on MuJoCo.

Usage::

    python examples/blind_rrt_true_model.py --seed 0 --nodes 20000
"""

from __future__ import annotations

import argparse

import rompla
from rompla.phases.kipla import execute_open_loop


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--nodes", type=int, default=20000, help="node budget")
    parser.add_argument("--task", default="cartpole-swingup")
    args = parser.parse_args(argv)

    plant, task = rompla.make(args.task)
    model = (
        rompla.TrueModel.cartpole(plant)
        if args.task == "cartpole-swingup"
        else rompla.TrueModel.of_plant(plant)
    )
    config = rompla.BlindRRTConfig(
        max_nodes=args.nodes, goal_bias=0.2, goal_region=True, batch_size=16
    )
    plan = rompla.BlindRRT.for_plant(model, plant, task, config=config, rng=args.seed).plan(
        task.start
    )
    replay = execute_open_loop(plant, task.start, plan.actions)
    result = {
        "reached_goal": plan.reached_goal,
        "nodes": plan.n_nodes,
        "planning_s": plan.wall_s,
        "swing_up_s": plan.duration_s,
        "replay_in_goal": bool(task.is_goal(replay.states[-1])),
        "replay_deviation": float(task.distance(replay.states[-1], plan.states[-1])),
    }
    print(result)
    return result


if __name__ == "__main__":
    main()
