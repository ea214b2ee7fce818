"""The ``rompla`` command."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

__all__ = ["main"]


def _write_json(path: str | None, payload: dict) -> None:
    if path:
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text(json.dumps(payload, indent=2))
        print(f"wrote {path}")


def _logger(args: argparse.Namespace, app_id: str):
    from rompla.viz import NullLogger

    if not (args.record or args.spawn):
        return NullLogger()
    from rompla.viz.rerun_logger import RerunLogger

    return RerunLogger(app_id, save_path=args.record, spawn=args.spawn)


def _cmd_tasks(args: argparse.Namespace) -> int:
    from rompla.registry import TASKS, make

    for name in sorted(TASKS):
        plant, task = make(name)
        bounds = ", ".join(
            f"{n} in [{lo:g}, {hi:g}]"
            for n, lo, hi in zip(plant.action_names, plant.action_low, plant.action_high)
        )
        print(
            f"{name:<18} states ({', '.join(plant.state_names)}); {bounds}; "
            f"dt {plant.dt:g} s; goal {task.goal.round(3).tolist()}"
        )
    return 0


def _cmd_simulate(args: argparse.Namespace) -> int:
    """Drive the plant with seeded random pushes held for ``--hold`` seconds and report it."""
    from rompla.plant import ProcessNoise
    from rompla.registry import make

    plant, task = make(args.task, noise=ProcessNoise(force_std=args.noise), rng=args.seed)
    rng = np.random.default_rng(args.seed)
    hold = max(1, round(args.hold / plant.dt))
    n_steps = max(1, round(args.seconds / plant.dt))
    states, actions = [plant.reset(task.start)], []
    valid = True
    for t in range(n_steps):
        if t % hold == 0:
            action = rng.uniform(plant.action_low, plant.action_high)
        state, valid = plant.step(action)
        states.append(state)
        actions.append(action)
        if not valid:
            break
    states_arr, actions_arr = np.array(states), np.array(actions)
    times = np.arange(len(states_arr)) * plant.dt
    header = "  ".join(f"{n:>10}" for n in ("t", *plant.state_names, *plant.action_names))
    print(header)
    every = max(1, len(actions_arr) // 10)
    for i in range(0, len(actions_arr), every):
        row = [times[i], *states_arr[i], *actions_arr[i]]
        print("  ".join(f"{v:>10.4f}" for v in row))
    reason = "left the valid region" if not valid else "reached the time limit"
    distance = float(task.distance(states_arr[-1]))
    print(f"simulated {times[-1]:.2f} s of {args.task} ({reason}); distance to goal {distance:.3f}")
    logger = _logger(args, f"rompla-simulate-{args.task}")
    logger.log_run(
        "plant",
        times,
        states_arr,
        actions_arr,
        state_names=plant.state_names,
        action_names=plant.action_names,
    )
    if args.task.startswith("cartpole"):
        from rompla.cartpole import CartPoleParams

        params = CartPoleParams.from_model(plant.model)
        logger.log_cartpole(
            "plant/animation",
            times,
            states_arr[:, plant.index("x")],
            states_arr[:, plant.index("theta")],
            rail=float(plant.state_high[-1]),
            pole_length=2 * params.half_length,
        )
    logger.close()
    if args.record:
        print(f"recorded {args.record}")
    _write_json(
        args.json,
        {
            "task": args.task,
            "seconds": float(times[-1]),
            "valid": valid,
            "final_state": states_arr[-1].tolist(),
            "distance_to_goal": distance,
        },
    )
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    if args.what == "plant":
        from rompla.bench import plant as bench

        result = bench.run(task=args.task)
    elif args.what == "lwpr":
        from rompla.bench import lwpr as bench

        result = bench.run(seeds=args.seeds, quick=args.quick)
    else:  # argparse restricts the choices
        raise AssertionError(args.what)
    print(bench.format_table(result))
    _write_json(args.json, result)
    return 0


def _add_recording(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--record", metavar="PATH", help="save a Rerun recording (.rrd)")
    parser.add_argument("--spawn", action="store_true", help="also open a Rerun viewer")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``rompla``."""
    parser = argparse.ArgumentParser(prog="rompla", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("tasks", help="list the built-in tasks")
    p.set_defaults(run=_cmd_tasks)

    p = sub.add_parser("simulate", help="drive a plant with seeded random pushes and report it")
    p.add_argument("task", help="task name, e.g. cartpole-swingup")
    p.add_argument("--seconds", type=float, default=5.0, help="simulated time (default 5)")
    p.add_argument("--hold", type=float, default=0.2, help="seconds each random push is held")
    p.add_argument("--noise", type=float, default=0.0, help="force disturbance std (N)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--json", metavar="PATH", help="also write the result as JSON")
    _add_recording(p)
    p.set_defaults(run=_cmd_simulate)

    p = sub.add_parser("bench", help="benchmarks: plant, lwpr")
    p.add_argument("what", choices=["plant", "lwpr"])
    p.add_argument("--task", default="cartpole-swingup", help="task whose plant to measure")
    p.add_argument("--seeds", type=int, default=5, help="seeds for accuracy figures")
    p.add_argument("--quick", action="store_true", help="a reduced run (smoke test)")
    p.add_argument("--json", metavar="PATH", help="also write the figures as JSON")
    p.set_defaults(run=_cmd_bench)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``rompla`` console script."""
    args = build_parser().parse_args(argv)
    try:
        return args.run(args)
    except (ValueError, FileNotFoundError) as err:
        print(f"rompla: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
