"""Sweeps: the same runs wherever they run, failures reported, finished runs never redone."""

import json
import os
import signal
import subprocess
import sys
import time
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

import numba
import numpy as np
import pytest

import rompla
from rompla.cli import main
from rompla.control.galmpc import GALMPC
from rompla.learning.model import LWPRModel, TrueModel
from rompla.persistence import write_json
from rompla.sweeps.executor import (
    JobError,
    LocalExecutor,
    RayExecutor,
    in_order,
    map_jobs,
    run_jobs,
)
from rompla.sweeps.runner import learn_run, run_sweep
from rompla.sweeps.spec import load_sweep

# Four small mountain-car phase-1 runs: two cells of two seeds.
SWEEP = """
tasks = ["mountain-car"]
seeds = [0, 1]
phase = "1"
[settings]
"kipla.max_iterations" = 1
"kipla.plans_per_iteration" = 1
kipla.planner.max_nodes = 300
[grid]
"kipla.replay_passes" = [0, 1]
"""
TIMING = ("wall_s", "planning_s_per_iteration")


@pytest.fixture
def sweep_file(tmp_path):
    path = tmp_path / "sweep.toml"
    path.write_text(SWEEP)
    return path


def _figures(result):
    return [{k: v for k, v in r.items() if k not in TIMING} for r in result["runs"]]


def test_a_sweep_file_makes_every_combination(sweep_file):
    spec = load_sweep(sweep_file)
    names = [r.name for r in spec.runs]
    assert names == [
        f"mountain-car/kipla.replay_passes={p}/seed-{s}" for p in (0, 1) for s in (0, 1)
    ]
    _, _, settings = spec.runs[3].settings()
    assert settings.kipla.replay_passes == 1 and settings.kipla.max_iterations == 1
    assert settings.kipla.planner.max_nodes == 300  # a dotted key, unquoted


def test_the_same_runs_sequentially_in_a_pool_and_on_ray(sweep_file, tmp_path):
    spec = load_sweep(sweep_file)
    sequential = run_sweep(spec, tmp_path / "one", executor=LocalExecutor(1))
    pool = run_sweep(spec, tmp_path / "pool", executor=LocalExecutor(2))
    assert _figures(pool) == _figures(sequential)
    assert all(r["error"] is None and r["phase1_iterations"] == 1 for r in pool["runs"])
    table = json.loads((tmp_path / "pool" / "sweep.json").read_text())
    assert table["cells"]["mountain-car kipla.replay_passes=0"]["runs"] == 2
    assert (tmp_path / "pool" / "sweep.csv").read_text().count("\n") == 1 + 4
    pytest.importorskip("ray", reason="Ray is an optional extra: pip install 'rompla[ray]'")
    ray = RayExecutor("local")
    try:
        on_ray = run_sweep(spec, tmp_path / "ray", executor=ray)
    finally:
        ray.close()
    assert _figures(on_ray) == _figures(sequential)
    # the run's files came back from the worker: no shared disk needed
    for run in spec.runs:
        assert (tmp_path / "ray" / run.name / "phase1" / "state.json").is_file()


def _fails_for_seed_1(run, run_dir):
    if run.seed == 1:
        raise RuntimeError(f"no luck with seed {run.seed}")
    return learn_run(run, run_dir)


def _dies_for_seed_1(run, run_dir):
    if run.seed == 1:
        os._exit(7)
    return learn_run(run, run_dir)


@pytest.mark.parametrize("job", [_fails_for_seed_1, _dies_for_seed_1], ids=["raises", "dies"])
def test_a_failing_run_is_reported_and_the_others_finish(sweep_file, tmp_path, job):
    result = run_sweep(load_sweep(sweep_file), tmp_path, executor=LocalExecutor(2), job=job)
    errors = {r["run"]: r["error"] for r in result["runs"]}
    failed = {name for name, error in errors.items() if error}
    assert failed == {n for n in errors if n.endswith("seed-1")}
    expected = "no luck with seed 1" if job is _fails_for_seed_1 else "worker process died"
    assert all(expected in errors[name] for name in failed)
    assert all(r["phase1_iterations"] == 1 for r in result["runs"] if not r["error"])
    assert all(cell["errors"] == 1 for cell in result["cells"].values())


def _population_costs(seed: int) -> tuple[np.ndarray, int]:
    """GAL-MPC's population cost (numba's parallel kernel) of random plans on a small learned
    mountain-car model, and the threads numba runs it on here."""
    plant, task = rompla.make("mountain-car")
    rng = np.random.default_rng(seed)
    states = task.sample(rng, 300)
    actions = rng.uniform(-1.0, 1.0, (300, 1))
    truth = TrueModel.of_plant(plant).predict_next(states, actions)
    model = LWPRModel.for_task(plant, task).update(states, actions, truth)
    controller = GALMPC.for_plant(model, plant, task, rng=seed)
    plans = rng.uniform(-1.0, 1.0, (8, controller.config.horizon_blocks, 1))
    costs, _ = controller.population_cost(task.start, plans, controller.reference.targets(0))
    return costs, numba.get_num_threads()


def test_a_pool_after_a_parallel_kernel_runs_it_on_the_workers_share_of_the_cores():
    """GNU OpenMP (numba's parallel kernels where it is found) kills a forked child that runs
    a parallel kernel once its parent has: the workers start from a clean process.  Each runs
    its kernels on its share of the cores, and the costs are this process's."""
    here, _ = _population_costs(0)  # this process has run it now
    executor = LocalExecutor(2)
    try:
        done = map_jobs(executor, [(s, _population_costs, (s,)) for s in (0, 1)], what="costs")
    finally:
        executor.close()
    np.testing.assert_array_equal(done[0][0], here)
    assert not np.array_equal(done[1][0], here)
    assert {threads for _, threads in done.values()} == {max(1, (os.cpu_count() or 1) // 2)}


def test_a_job_submitted_to_a_broken_pool_is_lost_not_raised():
    """A worker died: a job submitted before its death is seen fails as the lost jobs do, so
    run_jobs restarts the pool instead of the sweep stopping (a race the fork server widened)."""
    executor = LocalExecutor(2)
    try:
        dead = executor.submit(os._exit, 7)
        with pytest.raises(BrokenProcessPool):
            dead.result(timeout=120)
        deadline = time.monotonic() + 60
        while not executor._pool._broken and time.monotonic() < deadline:  # the pool knows
            time.sleep(0.01)
        later = executor.submit(sum, [1])  # does not raise
        with pytest.raises(BrokenProcessPool):
            later.result(timeout=120)
        executor.restart()
        assert executor.submit(sum, [1, 2]).result(timeout=120) == 3
    finally:
        executor.close()


def _square(x: int) -> int:
    return x * x


def test_in_order_keeps_the_jobs_order_and_a_caller_that_stops_starts_no_more():
    assert list(in_order(None, _square, [(2,), (3,)])) == [4, 9]
    pool = LocalExecutor(2)
    submitted = []

    def jobs():
        for i in range(100):
            submitted.append(i)
            yield (i,)

    try:
        assert list(in_order(pool, _square, [(i,) for i in range(6)])) == [i * i for i in range(6)]
        for result in in_order(pool, _square, jobs()):
            if result >= 4:  # the third
                break
        # three taken, and at most one ahead of them for the second worker
        assert submitted == [0, 1, 2, 3]
    finally:
        pool.close()


def _sleep_with_pid(pid_file: str) -> None:
    # Atomically: the test reads the file as soon as it exists.
    write_json(pid_file, {"pid": os.getpid()})
    time.sleep(600)


def _ended(pid: int) -> bool:
    """The process is gone or a zombie (its parent, the fork server, has not reaped it yet)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(")")[-1].split()[0] == "Z"
    except FileNotFoundError:
        return True


@pytest.mark.skipif(not Path("/proc").is_dir(), reason="reads process states from /proc")
def test_a_terminated_command_ends_its_running_workers(tmp_path):
    """SIGTERM to a command (a bench, a sweep) exits it with 143 and ends the jobs its workers
    are running, instead of leaving them to run on without it."""
    from argparse import Namespace

    from rompla.cli import _executor, _sigterm_exits

    pid_file = tmp_path / "pid"
    before = signal.getsignal(signal.SIGTERM)  # not the default once Ray has run here
    with pytest.raises(SystemExit) as exited:
        with _sigterm_exits(), _executor(Namespace(workers=2, ray=None)) as executor:
            executor.submit(_sleep_with_pid, str(pid_file))
            deadline = time.monotonic() + 120
            while not pid_file.is_file() and time.monotonic() < deadline:
                time.sleep(0.01)
            os.kill(os.getpid(), signal.SIGTERM)
            time.sleep(60)  # interrupted by the signal
    assert exited.value.code == 128 + signal.SIGTERM
    worker = json.loads(pid_file.read_text())["pid"]
    deadline = time.monotonic() + 30
    while not _ended(worker) and time.monotonic() < deadline:
        time.sleep(0.05)
    assert _ended(worker)
    assert signal.getsignal(signal.SIGTERM) is before  # the command's handler was its own


def test_a_failed_job_is_retried_once():
    calls = []

    def flaky(key):
        calls.append(key)
        if key == "b" or calls.count(key) == 1:
            raise ValueError(f"{key} failed")
        return key.upper()

    done = {}
    jobs = [(k, flaky, (k,)) for k in "ab"]
    run_jobs(LocalExecutor(1), jobs, on_done=lambda k, r: done.__setitem__(k, r))
    assert done["a"] == "A" and calls.count("a") == 2  # failed once, then done
    assert isinstance(done["b"], JobError) and "b failed" in str(done["b"])
    assert calls.count("b") == 2  # one retry, then reported


def test_a_sweep_run_again_makes_only_what_is_missing(sweep_file, tmp_path):
    spec = load_sweep(sweep_file)
    first = run_sweep(spec, tmp_path, executor=LocalExecutor(1))
    # "killed" after three runs: the fourth's result is missing, its checkpoint is there
    last = spec.runs[-1].name
    (tmp_path / last / "result.json").unlink()
    made = []

    def recording(run, run_dir):
        made.append(run.name)
        return learn_run(run, run_dir)

    again = run_sweep(spec, tmp_path, executor=LocalExecutor(1), job=recording)
    assert made == [last]
    assert _figures(again) == _figures(first)  # resumed from its checkpoint, same figures


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('tasks = ["mountain-car"]\nseeds = [0]\nbogus = 1\n', r"unknown field\(s\) \['bogus'\]"),
        ('tasks = ["mountain-car"]\nseeds = [0, 0]\n', "seeds must be a list of distinct"),
        ("tasks = []\nseeds = [0]\n", "tasks must be a non-empty list"),
        ('tasks = ["no-such-task"]\nseeds = [0]\n', "unknown task"),
        ('tasks = ["mountain-car"]\nseeds = [0]\nphase = "3"\n', "phase must be one of"),
        (
            'tasks = ["mountain-car"]\nseeds = [0]\n[grid]\n"kipla.bogus" = [1]\n',
            r"unknown field\(s\) \['bogus'\] in settings.kipla",
        ),
        ('tasks = ["mountain-car"]\nseeds = [0]\n[grid]\n"kipla.replay_passes" = 1\n', "list"),
        (
            'tasks = ["mountain-car"]\nseeds = [0]\n[evaluation]\nepisodes = -1\n',
            "episodes must be an integer >= 0",
        ),
        ("tasks = [", "not a TOML sweep file"),
    ],
)
def test_a_malformed_sweep_file_is_named(tmp_path, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ValueError, match=message):
        load_sweep(path)


def test_missing_files_are_named(tmp_path):
    with pytest.raises(FileNotFoundError, match="sweep file not found"):
        load_sweep(tmp_path / "none.toml")
    path = tmp_path / "sweep.toml"
    path.write_text('tasks = [{mjcf = "robot.xml", task = "task.toml"}]\nseeds = [0]\n')
    with pytest.raises(FileNotFoundError, match="mjcf file not found"):
        load_sweep(path)


def test_the_command_line_sweep(sweep_file, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["sweep", str(sweep_file), "--out", str(out), "--workers", "2", "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "| mountain-car kipla.replay_passes=1 |" in printed
    assert (out / "sweep.md").is_file() and (out / "spread.png").is_file()


def test_bench_kipla_gives_the_same_seeds_in_a_pool():
    from rompla.bench import kipla

    def runs(workers):
        result = kipla.run(
            task="mountain-car", seeds=2, max_iterations=1, executor=LocalExecutor(workers)
        )
        assert result["workers"] == workers
        return [
            {k: v for k, v in r.items() if k not in TIMING}
            for r in result["variants"]["derived"]["runs"]
        ]

    alone, pooled = runs(1), runs(2)
    assert pooled == alone and [r["seed"] for r in alone] == [0, 1]


KILLABLE = """
import time
from rompla.sweeps.executor import LocalExecutor
from rompla.sweeps.runner import learn_run, run_sweep
from rompla.sweeps.spec import load_sweep

def job(run, run_dir):
    result = learn_run(run, run_dir)
    if run.seed == 1:
        time.sleep(600)  # killed here: the run is learned, checkpointed and not recorded
    return result

run_sweep(load_sweep({sweep!r}), {out!r}, executor=LocalExecutor(1), job=job)
"""


def test_a_killed_sweep_resumes_without_redoing_finished_runs(sweep_file, tmp_path):
    """A sweep's process is killed (SIGKILL) after its first run, in its second; the command
    then makes the rest, the second from its checkpoint, and leaves the first as it was."""
    out = tmp_path / "out"
    spec = load_sweep(sweep_file)
    first, second = (out / r.name / "result.json" for r in spec.runs[:2])
    script = KILLABLE.format(sweep=str(sweep_file), out=str(out))
    process = subprocess.Popen([sys.executable, "-c", script])
    deadline = time.monotonic() + 300
    while not (second.parent / "phase1.json").is_file() and time.monotonic() < deadline:
        assert process.poll() is None
        time.sleep(0.05)
    process.send_signal(signal.SIGKILL)
    process.wait()
    assert first.is_file() and not second.is_file()
    text, stamp = first.read_text(), first.stat().st_mtime_ns
    command = ["sweep", str(sweep_file), "--out", str(out), "--workers", "1", "--quiet"]
    assert main(command) == 0
    assert first.read_text() == text and first.stat().st_mtime_ns == stamp
    resumed = json.loads(second.read_text())
    alone = run_sweep(spec, tmp_path / "whole", executor=LocalExecutor(1))
    assert {k: v for k, v in resumed.items() if k not in TIMING} == {
        k: v for k, v in alone["runs"][1].items() if k not in (*TIMING, "run", "cell", "seed")
    }
