"""The ``rompla`` command."""

from __future__ import annotations

import argparse
import contextlib
import signal
import sys
import threading
from collections.abc import Sequence
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from rompla.plants.base import Plant

__all__ = ["NOT_SOLVED", "main"]

# Exit status of a learning run that ended without solving the task (a crash exits with 1, bad
# input with 2), so scripts can tell "did not learn" from "broke".
NOT_SOLVED = 3


def _write_json(path: str | None, payload: dict) -> None:
    if path:
        from rompla.persistence import write_json

        write_json(path, payload)
        print(f"wrote {path}")


def _logger(args: argparse.Namespace, app_id: str):
    from rompla.viz import NullLogger

    if not (args.record or args.spawn):
        return NullLogger()
    from rompla.viz.rerun_logger import RerunLogger

    return RerunLogger(app_id, save_path=args.record, spawn=args.spawn)


def _cmd_tasks(args: argparse.Namespace) -> int:
    from rompla.plants.dmc import PREFIX, SUITE_GOALS
    from rompla.tasks.registry import TASKS, make

    suite = [f"{PREFIX}{domain}-{task}" for domain, task in sorted(SUITE_GOALS)]
    for name in [*sorted(TASKS), *suite]:
        plant, task = make(name)
        bounds = ", ".join(
            f"{n} in [{lo:g}, {hi:g}]"
            for n, lo, hi in zip(plant.action_names, plant.action_low, plant.action_high)
        )
        print(
            f"{name:<22} states ({', '.join(plant.state_names)}); {bounds}; "
            f"dt {plant.dt:g} s; goal {task.goal.round(3).tolist()}"
        )
    return 0


def _cmd_simulate(args: argparse.Namespace) -> int:
    """Drive the plant with seeded random pushes held for ``--hold`` seconds and report it."""
    from rompla.phases.pipeline import log_execution
    from rompla.plants.base import ProcessNoise
    from rompla.tasks.registry import make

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
    log_execution(logger, plant, states_arr, actions_arr)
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


# The MJCF of a run on one's own model is kept in the run folder, for `rompla eval DIR`.
PLANT_FILE = "plant.xml"


def _is_suite_plant(plant: object) -> bool:
    # dm_control is imported only when the plant may be one of its tasks.
    if "dm_control" not in sys.modules:
        return False
    from rompla.plants.dmc import DmControlPlant

    return isinstance(plant, DmControlPlant)


def _plant_and_task(args: argparse.Namespace):
    """The built-in task's plant and task, a suite task with the goal of its task file, or an
    MJCF plant with its task file (each with the file's settings table), the MJCF copied into
    the run folder."""
    from rompla.plants.mujoco_plant import MujocoPlant
    from rompla.tasks.registry import make
    from rompla.tasks.task_file import load_task

    if args.task.startswith("dmc:") and args.task_file:
        from rompla.plants.dmc import load_suite_task

        return load_suite_task(args.task, args.task_file)
    if not args.task.endswith(".xml"):
        if args.task_file:
            raise ValueError(
                "--task FILE goes with an MJCF model or a dm_control task (dmc:DOMAIN-TASK), "
                "not a built-in task"
            )
        return (*make(args.task), None)
    if not args.task_file:
        raise ValueError(f"an MJCF model ({args.task}) needs its task: --task FILE.toml")
    plant = MujocoPlant(args.task)
    task, settings = load_task(args.task_file, plant)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / PLANT_FILE).write_text(Path(args.task).read_text())
    return plant, task, settings


def _cmd_learn(args: argparse.Namespace) -> int:
    """Learn a task from scratch (or from a saved model) and write the results to DIR."""
    from dataclasses import replace

    from rompla.phases.pipeline import learn, learn_phase1, load_model, new_model
    from rompla.phases.settings import Settings, derive_settings, load_settings

    plant, task, task_settings = _plant_and_task(args)
    derived = derive_settings(plant, task)
    if task_settings is not None:
        derived = Settings.from_dict(task_settings, base=derived)
    written = Path(args.out) / "settings.json"
    if args.settings:
        settings = load_settings(args.settings, base=derived)
    elif args.resume and written.is_file():
        settings = load_settings(written)  # a resumed run goes on with its own settings
    else:
        settings = derived
    if args.max_iterations is not None:
        kipla_config = replace(settings.kipla, max_iterations=args.max_iterations)
        settings = replace(settings, kipla=kipla_config)
    if args.model:
        model = load_model(args.model)
    else:
        model = new_model(plant, task, settings=settings, plain=args.plain_model)
    options = dict(
        model=model,
        settings=settings,
        seed=args.seed,
        out_dir=args.out,
        resume=args.resume,
        progress=not args.quiet,
    )
    logger = _logger(args, f"rompla-learn-{args.task}")
    try:
        if args.phase == "1":
            kipla = learn_phase1(plant, task, logger=logger, **options)
            summary = {**kipla.summary(), "phase1_iterations": len(kipla.history)}
        else:
            with _executor(args) as executor:
                result = learn(plant, task, logger=logger, executor=executor, **options)
            summary = result.summary
            if _is_suite_plant(plant) and result.controller is not None:
                _score_suite(result, plant, args)
    finally:
        logger.close()
    print(
        f"{task.name}: {_verdict(summary)}; "
        f"{summary['phase1_iterations']} phase-1 iterations, "
        f"{summary.get('phase2_episodes', 0)} phase-2 episodes, "
        f"{summary['real_interaction_s']:.1f} s of real interaction, "
        f"{summary['wall_s']:.1f} s wall clock; wrote {args.out}"
    )
    if args.record:
        print(f"recorded {args.record}")
    return 0 if summary["success"] else NOT_SOLVED


def _verdict(summary: dict) -> str:
    """How a run's end is worded: solved, not verified (phase 2 succeeded, but its stop rule
    never passed: the budget ran out first) or not solved."""
    verdict = summary.get("verdict", "solved" if summary["success"] else "not solved")
    if verdict == "not verified":
        real = summary["evidence"]["real"]
        return (
            f"NOT verified ({real['successes']} of {real['episodes']} phase-2 episodes "
            "succeeded, but the stop rule never passed)"
        )
    return "solved" if verdict == "solved" else "NOT solved"


def _score_suite(result, plant, args: argparse.Namespace) -> None:
    """The suite's own score of a dm_control controller, to ``DIR/suite_score.json``."""

    from rompla.persistence import write_json
    from rompla.plants.dmc import suite_score

    score = suite_score(result.controller, plant, episodes=args.score_episodes, seed=args.seed)
    score["env_steps"] = round(result.summary["real_interaction_s"] / plant.dt)
    write_json(Path(args.out) / "suite_score.json", score)
    print(
        f"{plant.name} suite return {score['mean_return']:.1f} +- {score['std_return']:.1f} "
        f"over {score['episodes']} episodes, after {score['env_steps']} env steps of learning"
    )


def _cmd_eval(args: argparse.Namespace) -> int:
    """Evaluate a learned controller under force noise."""
    from rompla.control.controller import load_controller
    from rompla.phases.episodes import evaluate

    controller = load_controller(args.run_dir).warm_up()
    name = controller.task.name
    mjcf = Path(args.run_dir) / PLANT_FILE
    make_plant = partial(_noisy_plant, mjcf if mjcf.is_file() else None, name, args.noise)
    start_noise = None if args.start_noise == 0 else args.start_noise * controller.task.tolerance
    task = controller.task
    if args.start_box:
        task = task.with_start_box(*parse_start_box(args.start_box, task))
    with _executor(args) as executor:
        result = evaluate(
            controller,
            make_plant,
            task,
            episodes=args.episodes,
            seconds=args.seconds,
            start_noise=start_noise,
            rng=args.seed,
            executor=executor,
        )
    result = {"task": name, "noise": args.noise, **result}
    for key, value in result.items():
        print(f"{key:<20} {value}")
    _write_json(args.json, result)
    return 0


def _noisy_plant(mjcf: Path | None, name: str, noise: float, seed: int) -> Plant:
    """The plant of a run's task (of its MJCF copy, if it has one) under a force noise of std
    ``noise``, seeded with ``seed``: ``rompla eval``'s episodes, one a job."""
    from rompla.plants.base import ProcessNoise
    from rompla.plants.mujoco_plant import MujocoPlant
    from rompla.tasks.registry import make

    force = ProcessNoise(force_std=noise)
    if mjcf is not None:
        return MujocoPlant(mjcf, noise=force, rng=seed)
    if name.startswith("dmc:"):  # its goal may have come from a task file
        from rompla.plants.dmc import suite_plant

        return suite_plant(name, noise=force, rng=seed)
    return make(name, noise=force, rng=seed)[0]


def parse_start_box(items: Sequence[str], task) -> tuple[np.ndarray, np.ndarray]:
    """``["theta=-3.14:3.14", "x=-1.5:1.5"]`` -> the start box ``(low, high)`` (nx,) of
    ``task``, its start in the dimensions not named.

    Raises:
        ValueError: a malformed item or an unknown state name.
    """
    low, high = task.start.copy(), task.start.copy()
    for item in items:
        name, _, span = item.partition("=")
        lo, _, hi = span.partition(":")
        if name not in task.state_names:
            raise ValueError(f"--start-box: {name!r} is not a state of {task.state_names}")
        try:
            i = task.state_names.index(name)
            low[i], high[i] = float(lo), float(hi)
        except ValueError:
            raise ValueError(f"--start-box items look like NAME=LOW:HIGH, got {item!r}") from None
    return low, high


def _cmd_plot(args: argparse.Namespace) -> int:
    """PNG figures of a run."""
    from rompla.viz.plots import plot_run

    for path in plot_run(args.run_dir, out_dir=args.out):
        print(f"wrote {path}")
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    """Every run of a sweep file, then its table (and the spread's PNG, with matplotlib)."""
    from tqdm import tqdm

    from rompla.sweeps.runner import format_table, run_sweep
    from rompla.sweeps.spec import load_sweep

    spec = load_sweep(args.sweep)
    with (
        _executor(args) as executor,
        tqdm(total=len(spec.runs), desc="sweep", unit="run", disable=args.quiet) as bar,
    ):

        def on_run(run, row) -> None:
            bar.update(1)
            if row.get("error"):
                bar.write(f"{run.name}: {row['error']}")

        result = run_sweep(spec, args.out, executor=executor, on_run=on_run)
    print(format_table(result))
    try:
        from rompla.viz.plots import plot_sweep

        print(f"wrote {plot_sweep(result, args.out)}")
    except ValueError as err:  # matplotlib is an optional extra
        print(f"no spread figure: {err}")
    errors = sum(bool(r["error"]) for r in result["runs"])
    return 0 if errors == 0 else 1


@contextlib.contextmanager
def _executor(args: argparse.Namespace):
    """The executor ``--workers``/``--ray`` ask for, closed afterwards."""
    from rompla.sweeps.executor import make_executor

    executor = make_executor(workers=args.workers, ray=args.ray)
    try:
        yield executor
    except BaseException:
        executor.terminate()  # nobody is left to collect the running jobs' results
        raise
    executor.close()


@contextlib.contextmanager
def _sigterm_exits():
    """SIGTERM raises SystemExit(143), so that a terminated command ends as an interrupted one
    does: its workers stopped, its files closed (the default handler kills this process alone).
    An interruption that numba reported as a SystemError (:func:`_interruption`) is raised as
    itself."""

    def handler(signum: int, frame: object) -> None:
        raise SystemExit(128 + signum)

    if threading.current_thread() is not threading.main_thread():
        yield  # only the main thread may handle signals
        return
    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    except SystemError as err:
        interruption = _interruption(err)
        if interruption is None:
            raise
        raise interruption from None
    finally:
        signal.signal(signal.SIGTERM, previous)


def _interruption(err: BaseException) -> SystemExit | KeyboardInterrupt | None:
    """The SystemExit or KeyboardInterrupt behind ``err``, if any.

    A signal handled while a compiled kernel is calling back into Python (numba unpickles
    constants that way) raises in that callback, and numba reports it as a SystemError caused
    by the interruption."""
    seen = set()
    while err is not None and id(err) not in seen:
        if isinstance(err, (SystemExit, KeyboardInterrupt)):
            return err
        seen.add(id(err))
        err = err.__cause__ or err.__context__
    return None


def _cmd_bench(args: argparse.Namespace) -> int:
    if args.what == "plant":
        from rompla.bench import plant as bench

        result = bench.run(task=args.task or "cartpole-swingup")
    elif args.what == "lwpr":
        from rompla.bench import lwpr as bench

        result = bench.run(seeds=args.seeds or 5, quick=args.quick)
    elif args.what == "kipla":
        from rompla.bench import kipla as bench

        with _executor(args) as executor:
            result = bench.run(
                task=args.task or "cartpole-swingup",
                seeds=args.seeds or 10,
                plain=not args.no_plain,
                max_iterations=args.max_iterations,
                executor=executor,
            )
    elif args.what in ("generality", "systems"):
        from rompla.bench import generality, systems

        bench = generality if args.what == "generality" else systems
        # the seed and the count the command leaves out are the bench's own defaults
        given = {"seed": args.bench_seed, "per_kind": args.per_kind}
        with _executor(args) as executor:
            result = bench.run(
                **{k: v for k, v in given.items() if v is not None},
                episodes=args.episodes if args.episodes is not None else 50,
                executor=executor,
                rows_path=args.rows,
                on_row=lambda row: print(bench.format_row(row), file=sys.stderr, flush=True),
            )
    elif args.what == "controller":
        from rompla.bench import controller as bench

        result = bench.run(
            tasks=(args.task,) if args.task else bench.TASKS,
            runs=tuple(args.runs or ()),
            episodes=args.episodes,
            out_dir=args.out,
            with_cold_start=not args.no_cold_start,
        )
    elif args.what == "pipeline":
        from rompla.bench import pipeline as bench

        with _executor(args) as executor:
            result = bench.run(
                tasks=(args.task,) if args.task else bench.TASKS,
                seeds=args.seeds or 10,
                episodes=args.episodes if args.episodes is not None else 100,
                curve_episodes=args.curve_episodes,
                executor=executor,
                rows_path=args.rows,
                on_row=lambda row: print(bench.format_row(row), file=sys.stderr, flush=True),
                settings_path=args.settings,
            )
        if args.png:
            from rompla.viz.plots import plot_learning_curves

            plot_learning_curves(result, args.png, published=bench.PUBLISHED)
    elif args.what == "starts":
        from rompla.bench import starts as bench

        with _executor(args) as executor:
            result = bench.run(
                tasks=(args.task,) if args.task else ("cartpole-swingup",),
                seeds=args.seeds or 3,
                episodes=args.episodes if args.episodes is not None else 100,
                executor=executor,
                rows_path=args.rows,
                on_row=lambda row: print(bench.format_row(row), file=sys.stderr, flush=True),
            )
    elif args.what == "closed-loop":
        from rompla.bench import closed_loop as bench

        with _executor(args) as executor:
            result = bench.run(
                task=args.task or "cartpole-swingup",
                seeds=args.seeds or 3,
                first_seed=args.first_seed,
                episodes=args.episodes if args.episodes is not None else 100,
                executor=executor,
            )
    else:
        from rompla.bench import planner as bench

        if args.expansions:
            result = bench.expansion_rates(batch_size=args.batch_size)
        else:
            result = bench.run(
                trials=args.trials,
                time_limit=args.time_limit,
                planners=tuple(p for p in args.ompl_planners.split(",") if p),
            )
    print(bench.format_table(result))
    if args.json:
        from rompla.bench.provenance import provenance

        _write_json(args.json, {**result, "provenance": provenance(args.argv)})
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

    p = sub.add_parser(
        "learn", help="learn a task from scratch: phase 1 (KiPLA), phase 2 (GAL-MPC)"
    )
    p.add_argument(
        "task", help="task name, e.g. cartpole-swingup, or an MJCF file (with --task FILE)"
    )
    p.add_argument(
        "--task",
        dest="task_file",
        metavar="FILE",
        help="the TOML task file of an MJCF model, or the goal of a dmc:* task (see "
        "rompla/tasks/task_file.py)",
    )
    p.add_argument("--phase", choices=["1", "all"], default="all", help="phase 1 only, or both")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", required=True, metavar="DIR", help="output folder")
    p.add_argument("--resume", action="store_true", help="continue the run in DIR")
    p.add_argument(
        "--score-episodes",
        type=int,
        default=10,
        help="dmc:* tasks: suite episodes the learned controller is scored on",
    )
    p.add_argument("--model", metavar="DIR", help="start from the model learned in another run")
    p.add_argument(
        "--settings",
        metavar="FILE",
        help="settings (.json or .toml, the layout of DIR/settings.json) instead of the ones "
        "derived from the plant and the task",
    )
    p.add_argument("--max-iterations", type=int, help="override the phase-1 iteration budget")
    p.add_argument(
        "--plain-model",
        action="store_true",
        help="the paper's plain LWPR model (all rates from all inputs), without the structure "
        "derived from the MJCF",
    )
    p.add_argument(
        "--workers",
        type=int,
        help="local processes phase 2's imagined episodes run on (default: every core; the "
        "result is the same for any number)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    _add_recording(p)
    p.set_defaults(run=_cmd_learn, ray=None)

    p = sub.add_parser("eval", help="success rate of a learned controller under noise")
    p.add_argument("run_dir", metavar="DIR", help="a `rompla learn` output folder")
    p.add_argument("--noise", type=float, default=1.0, help="force disturbance std (default 1)")
    p.add_argument("--episodes", type=int, default=20)
    p.add_argument("--seconds", type=float, default=10.0, help="episode length")
    p.add_argument(
        "--start-noise",
        type=float,
        default=0.0,
        help="start perturbation std, in units of the goal tolerance",
    )
    p.add_argument(
        "--start-box",
        nargs="+",
        metavar="NAME=LOW:HIGH",
        help="start episodes uniformly in this box, by state name (unnamed states as the "
        "task's start); default the task's own start box, or its start",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--workers",
        type=int,
        help="local processes the episodes run on (default: every core; the result is the "
        "same for any number)",
    )
    p.add_argument("--json", metavar="PATH", help="also write the result as JSON")
    p.set_defaults(run=_cmd_eval, ray=None)

    p = sub.add_parser("plot", help="PNG figures of a `rompla learn` run (needs matplotlib)")
    p.add_argument("run_dir", metavar="DIR", help="a `rompla learn` output folder")
    p.add_argument("--out", metavar="DIR", help="where to write the PNGs (default: DIR)")
    p.set_defaults(run=_cmd_plot)

    p = sub.add_parser("sweep", help="a grid of learning runs from a sweep file, and their table")
    p.add_argument("sweep", help="the sweep file (TOML: tasks, seeds, [settings], [grid], ...)")
    p.add_argument("--out", required=True, help="folder of the runs and the table")
    p.add_argument("--workers", type=int, help="local processes (default: every core)")
    p.add_argument(
        "--ray", metavar="ADDRESS", help="run on Ray: 'local' starts it here, or a cluster address"
    )
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run=_cmd_sweep)

    p = sub.add_parser(
        "bench",
        help="benchmarks: plant, lwpr, kipla, planner, closed-loop, generality, systems, "
        "controller, pipeline, starts",
    )
    p.add_argument(
        "what",
        choices=[
            "plant",
            "lwpr",
            "kipla",
            "planner",
            "closed-loop",
            "generality",
            "systems",
            "controller",
            "pipeline",
            "starts",
        ],
    )
    p.add_argument(
        "--task",
        help="task to measure (plant, kipla, controller, pipeline, starts; default "
        "cartpole-swingup; controller: it and dmc:cartpole-swingup; pipeline: those and "
        "mountain-car)",
    )
    p.add_argument(
        "--run",
        action="append",
        dest="runs",
        metavar="DIR",
        help="controller: a `rompla learn` folder to measure instead of learning (repeatable)",
    )
    p.add_argument(
        "--out", metavar="DIR", help="controller: keep the runs it learns in this folder"
    )
    p.add_argument(
        "--no-cold-start", action="store_true", help="controller: skip the compile-time check"
    )
    p.add_argument("--seeds", type=int, help="seeds (lwpr: 5, kipla: 10, pipeline: 10, starts: 3)")
    p.add_argument("--max-iterations", type=int, help="kipla: override the iteration budget")
    p.add_argument(
        "--no-plain", action="store_true", help="kipla: the derived model only, not the plain one"
    )
    p.add_argument("--trials", type=int, default=20, help="planner: trials per planner")
    p.add_argument("--first-seed", type=int, default=0, help="closed-loop: the first seed")
    p.add_argument(
        "--episodes",
        type=int,
        help="evaluation episodes (closed-loop: per noise level and mode, 100; generality: 50; "
        "controller: 20, suite episodes 10; pipeline, starts: 100)",
    )
    p.add_argument(
        "--curve-episodes",
        type=int,
        default=10,
        help="pipeline: scoring episodes per point of the learning curve",
    )
    p.add_argument("--png", metavar="PATH", help="pipeline: the learning curves' figure")
    p.add_argument(
        "--settings",
        metavar="FILE",
        help="pipeline: a settings file over each task's derived settings (as `rompla learn`)",
    )
    p.add_argument(
        "--bench-seed", type=int, help="generality, systems: the draws' seed (2026, 2027)"
    )
    p.add_argument("--per-kind", type=int, help="generality, systems: systems of each kind (10, 5)")
    p.add_argument(
        "--workers",
        type=int,
        help="kipla, closed-loop, generality, systems, pipeline: processes (default: every core)",
    )
    p.add_argument(
        "--ray",
        metavar="ADDRESS",
        help="kipla, closed-loop, generality, systems, pipeline: run on Ray ('local' or an "
        "address)",
    )
    p.add_argument(
        "--rows",
        metavar="PATH",
        help="generality, systems, pipeline, starts: append each finished row to this "
        "JSON-lines file; given the file of an interrupted run, go on where it stopped",
    )
    p.add_argument("--time-limit", type=float, default=10.0, help="planner: seconds per trial")
    p.add_argument(
        "--ompl-planners",
        default="RRT,KPIECE1,EST",
        help="planner: OMPL planners beside Blind-RRT, comma-separated ('' for none)",
    )
    p.add_argument(
        "--expansions",
        action="store_true",
        help="planner: Blind-RRT's own expansions/s at 1k, 10k and 100k nodes instead",
    )
    p.add_argument("--batch-size", type=int, default=1, help="planner --expansions: batch size")
    p.add_argument("--quick", action="store_true", help="lwpr: a reduced run (smoke test)")
    p.add_argument("--json", metavar="PATH", help="also write the figures as JSON")
    p.set_defaults(run=_cmd_bench)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``rompla`` console script."""
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    args.argv = argv  # a bench's result records the command that made it
    try:
        with _sigterm_exits():
            return args.run(args)
    except (ValueError, FileNotFoundError) as err:
        print(f"rompla: error: {err}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
