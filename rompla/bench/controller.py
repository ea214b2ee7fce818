"""``rompla bench controller``: GAL-MPC's time per control step against its control period.

Per task, one learned controller (a ``rompla learn`` run folder, or learned here from scratch
with seed 0) runs the same seeded episodes with three implementations of its population cost:

- ``compiled``, today's: every candidate's rollout through LWPR's local-linear form and eq. 4
  along it in one compiled parallel loop per generation (:mod:`rompla.control._cost_kernels`),
  on numba's threads (every core);
- ``one_thread``: the same on one thread;
- ``stepped``, the first: the population stepped through ``predict_next`` one control period at
  a time and costed in NumPy (what any model without a compiled form still gets).

Each controller is warmed up first (:meth:`~rompla.control.controller.Controller.warm_up`).  For
each: the wall-clock time of every ``act`` (median, p99), the real-time factor (control period
/ median step), the p99 of the tracking steps alone and the steps of re-plans' leads apart
(:attr:`~rompla.control.controller.Controller.planning_ahead`: a committed action and a tree
grown by a fixed share, which set the p99) and what the controller achieves at that speed: its
success at a force noise of a tenth of the action half-range (1 N on the paper's cart-pole), or
on a dm_control task the suite's own return.

And the cold start.  The first step in a new process, with numba's cache warm (what every run
after the first pays): without ``warm_up`` and after it.  And the time to compile the kernels a
learning run needs, in a fresh process with an empty numba cache (what the first run after
installing pays), against the same with the cache warm.
"""

from __future__ import annotations

import contextlib
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from pathlib import Path

import numba
import numpy as np

from rompla.bench import scoring
from rompla.control.controller import Controller, load_controller
from rompla.phases.pipeline import learn
from rompla.tasks.registry import make

__all__ = ["compile_kernels", "first_steps", "format_table", "run"]

IMPLEMENTATIONS = ("compiled", "one_thread", "stepped")
TASKS = ("cartpole-swingup", "dmc:cartpole-swingup")


class _Stepped:
    """A model seen only through ``predict_next``: GAL-MPC then steps it period by period."""

    def __init__(self, model) -> None:
        self._model = model
        self.state_dim, self.action_dim, self.dt = model.state_dim, model.action_dim, model.dt
        self.periodic = model.periodic

    def predict_next(self, states, actions, *, return_std=False):
        return self._model.predict_next(states, actions, return_std=return_std)


def _controller(run_dir: Path, implementation: str) -> Controller:
    controller = load_controller(run_dir)
    if implementation == "stepped":
        controller.model = _Stepped(controller.model)
    return controller.warm_up()


@contextlib.contextmanager
def _threads(implementation: str) -> Iterator[int]:
    """numba's threads for ``implementation`` (one for ``one_thread``), restored after."""
    before = numba.get_num_threads()
    numba.set_num_threads(1 if implementation == "one_thread" else numba.config.NUMBA_NUM_THREADS)
    try:
        yield numba.get_num_threads()
    finally:
        numba.set_num_threads(before)


def measure(run_dir: str | os.PathLike, *, episodes: int, seed: int = 0) -> dict:
    """Every implementation of the controller in ``run_dir`` over the same episodes, and its
    first steps in a new process."""
    run_dir = Path(run_dir)
    task_name = load_controller(run_dir).task.name
    dt = make(task_name)[0].dt
    row: dict = {"task": task_name, "run": str(run_dir), "dt_ms": 1e3 * dt}
    for implementation in IMPLEMENTATIONS:
        with _threads(implementation) as threads:
            timed = scoring.TimedController(_controller(run_dir, implementation))
            score = scoring.score(timed, task_name, episodes=episodes, seed=seed)
        steps, lead = np.asarray(timed.step_s), np.asarray(timed.lead, bool)
        median = float(np.median(steps))
        row[implementation] = {
            "threads": threads,
            "median_us": 1e6 * median,
            "p99_us": 1e6 * float(np.percentile(steps, 99)),
            "real_time_factor": dt / median,
            "steps": int(steps.size),
            **_split(steps, lead),
            **score,
        }
    row["first_steps"] = {
        mode: first_steps(run_dir, warm_up=mode == "warm_up") for mode in ("cold", "warm_up")
    }
    return row


def _split(steps: np.ndarray, lead: np.ndarray) -> dict:
    """The steps of re-plans' leads (committed actions, a tree growing) apart from the others
    (GAL-MPC tracking), whose p99 is the controller's own."""
    lead_median = 1e6 * float(np.median(steps[lead])) if lead.any() else None
    return {
        "lead_steps": int(lead.sum()),
        "lead_median_us": lead_median,
        "tracking_p99_us": 1e6 * float(np.percentile(steps[~lead], 99)),
    }


_FIRST_STEPS = """
import json, sys, time
start = time.perf_counter()
from rompla.control.controller import load_controller
from rompla.tasks.registry import make
controller = load_controller(sys.argv[1])
plant, task = make(controller.task.name)
out = {"load_s": time.perf_counter() - start}
if sys.argv[2] == "1":
    start = time.perf_counter()
    controller.warm_up()
    out["warm_up_s"] = time.perf_counter() - start
state = plant.reset(task.start)
controller.reset(state)
out["step_s"] = []
for _ in range(int(sys.argv[3])):
    start = time.perf_counter()
    action = controller.act(state)
    out["step_s"].append(time.perf_counter() - start)
    state, _ = plant.step(action)
print(json.dumps(out))
"""


def first_steps(run_dir: str | os.PathLike, *, warm_up: bool, steps: int = 5) -> dict:
    """The first ``steps`` control steps' seconds (``step_s``) of the controller in ``run_dir``
    in a new process (numba's cache as it is), from its task's start, after
    :meth:`~rompla.control.controller.Controller.warm_up` (``warm_up_s``) if ``warm_up``; and
    the seconds to import rompla and load the controller (``load_s``)."""
    args = [sys.executable, "-c", _FIRST_STEPS, str(run_dir), str(int(warm_up)), str(steps)]
    done = subprocess.run(args, check=True, capture_output=True, text=True)
    return json.loads(done.stdout.strip().splitlines()[-1])


def compile_kernels() -> None:
    """Run every compiled kernel of a learning run once, on the paper's cart-pole: LWPR's
    updates and predictions, Blind-RRT's planning with a learned model, the plant, and
    GAL-MPC's population cost."""
    from dataclasses import replace

    from rompla.control.galmpc import GALMPC
    from rompla.phases.episodes import run_episode
    from rompla.phases.kipla import KiPLA
    from rompla.phases.pipeline import new_model
    from rompla.phases.settings import derive_settings

    plant, task = make("cartpole-swingup")
    settings = derive_settings(plant, task)
    planner = replace(settings.kipla.planner, max_nodes=300)
    config = replace(settings.kipla, max_iterations=2, planner=planner)
    model = new_model(plant, task, settings=settings)
    KiPLA(plant, task, model, config=config, rng=0).run()
    reference = np.linspace(task.start, task.goal, 20)
    controller = GALMPC.for_plant(
        model, plant, task, reference_states=reference, config=settings.phase2.mpc, rng=0
    )
    run_episode(controller, plant, task, seconds=0.2)


def cold_start() -> dict:
    """Seconds of :func:`compile_kernels` in a fresh process, with an empty numba cache and
    then with the cache it left (the difference is the compile time a first run pays): wall
    clock, and CPU time (compiling is single-threaded, so on a busy machine CPU time is what
    it would take on an idle one)."""
    code = "from rompla.bench.controller import compile_kernels; compile_kernels()"
    out = {}
    with tempfile.TemporaryDirectory() as cache:
        env = {**os.environ, "NUMBA_CACHE_DIR": cache}
        for name in ("cold", "warm"):
            cpu = _children_cpu_s()
            start = time.perf_counter()
            subprocess.run([sys.executable, "-c", code], env=env, check=True)
            out[f"{name}_s"] = time.perf_counter() - start
            out[f"{name}_cpu_s"] = _children_cpu_s() - cpu
    out["compile_s"] = out["cold_s"] - out["warm_s"]
    out["compile_cpu_s"] = out["cold_cpu_s"] - out["warm_cpu_s"]
    return out


def _children_cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def run(
    *,
    tasks: tuple[str, ...] = TASKS,
    runs: tuple[str, ...] = (),
    episodes: int | None = None,
    out_dir: str | os.PathLike | None = None,
    with_cold_start: bool = True,
) -> dict:
    """The table: each run folder in ``runs``, else each task learned from scratch (seed 0,
    into ``out_dir`` or a temporary folder), measured over ``episodes`` episodes (default 20;
    10 suite episodes of a dm_control task)."""
    rows = []
    with tempfile.TemporaryDirectory() as scratch:
        base = Path(out_dir or scratch)
        folders = [Path(r) for r in runs]
        for name in tasks if not runs else ():
            folder = base / name.replace(":", "_")
            plant, task = make(name)
            learn(plant, task, seed=0, out_dir=folder)
            folders.append(folder)
        for folder in folders:
            dmc = load_controller(folder).task.name.startswith("dmc:")
            n = episodes if episodes is not None else (10 if dmc else 20)
            rows.append(measure(folder, episodes=n))
    result: dict = {"rows": rows}
    if with_cold_start:
        result["cold_start"] = cold_start()
    return result


def format_table(result: dict) -> str:
    """One line per task and implementation, then each task's first steps."""
    lines = [
        f"{'task':<22} {'implementation':<15} {'threads':>7} {'median us':>10} {'p99 us':>9} "
        f"{'RT factor':>10} {'score':>14} {'tracking p99 us':>16} {'lead steps':>10} "
        f"{'lead median us':>15}"
    ]
    for row in result["rows"]:
        for implementation in IMPLEMENTATIONS:
            r = row[implementation]
            if "suite_return" in r:
                score = f"return {r['suite_return']:.0f}"
            else:
                score = f"{100 * r['success']:.0f} % at {r['noise']:g}"
            lead = "-" if r["lead_median_us"] is None else f"{r['lead_median_us']:.0f}"
            lines.append(
                f"{row['task']:<22} {implementation:<15} {r['threads']:>7} {r['median_us']:>10.0f} "
                f"{r['p99_us']:>9.0f} {r['real_time_factor']:>10.1f} {score:>14} "
                f"{r['tracking_p99_us']:>16.0f} {r['lead_steps']:>10} {lead:>15}"
            )
    for row in result["rows"]:
        cold, warm = row["first_steps"]["cold"], row["first_steps"]["warm_up"]
        lines.append(
            f"{row['task']} in a new process: first steps "
            f"{', '.join(f'{1e3 * s:.1f}' for s in cold['step_s'])} ms; after warm_up "
            f"({warm['warm_up_s']:.2f} s): {', '.join(f'{1e3 * s:.1f}' for s in warm['step_s'])} ms"
        )
    cold = result.get("cold_start")
    if cold:
        lines.append(
            f"cold start: {cold['cold_s']:.1f} s with an empty numba cache, {cold['warm_s']:.1f} s "
            f"warm: {cold['compile_s']:.1f} s of compilation ({cold['compile_cpu_s']:.1f} s of CPU)"
        )
    return "\n".join(lines)
