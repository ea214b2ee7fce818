"""The whole RoMPLA pipeline on the cart-pole swing-up, from scratch.

Phase 1 (KiPLA) learns an LWPR model and an open-loop swing-up; phase 2 smooths it and learns a
GAL-MPC controller around it; the controller is then evaluated under force noise.

Usage::

    python examples/swingup.py --seed 0 --out runs/swingup --record runs/swingup/run.rrd
"""

from __future__ import annotations

import argparse
from dataclasses import replace

import rompla
from rompla.phases.settings import derive_settings
from rompla.viz import NullLogger


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", help="output folder (controller, metrics)")
    parser.add_argument("--record", metavar="PATH", help="record to this .rrd file")
    parser.add_argument("--spawn", action="store_true", help="also open a Rerun viewer")
    parser.add_argument("--iterations", type=int, help="phase-1 iteration budget")
    parser.add_argument("--episodes", type=int, help="phase-2 episode budget")
    parser.add_argument("--eval-episodes", type=int, default=10)
    args = parser.parse_args(argv)

    plant, task = rompla.make("cartpole-swingup")
    settings = derive_settings(plant, task)
    if args.iterations:
        settings = replace(settings, kipla=replace(settings.kipla, max_iterations=args.iterations))
    if args.episodes:
        settings = replace(settings, phase2=replace(settings.phase2, max_episodes=args.episodes))
    if args.record or args.spawn:
        from rompla.viz.rerun_logger import RerunLogger

        logger = RerunLogger("rompla-swingup", save_path=args.record, spawn=args.spawn)
    else:
        logger = NullLogger()
    try:
        result = rompla.learn(
            plant,
            task,
            settings=settings,
            seed=args.seed,
            out_dir=args.out,
            logger=logger,
        )
    finally:
        logger.close()
    print(result.summary)
    if result.controller is None:
        return result.summary

    def noisy_plant(seed: int) -> rompla.Plant:
        return rompla.make(task.name, noise=rompla.ProcessNoise(force_std=1.0), rng=seed)[0]

    scores = rompla.evaluate(result.controller, noisy_plant, task, episodes=args.eval_episodes)
    print(f"under 1 N force noise: {scores}")
    return {**result.summary, "eval": scores}


if __name__ == "__main__":
    main()
