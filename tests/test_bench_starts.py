from dataclasses import replace

import numpy as np
import pytest

import rompla
from rompla.bench import starts
from rompla.cli import parse_start_box
from rompla.phases.episodes import evaluate
from rompla.phases.settings import derive_settings
from rompla.sweeps.executor import LocalExecutor


def test_the_benchmarks_start_box_is_the_issues(cartpole):
    _, task = cartpole
    low, high = starts.start_box(task)
    i = {n: task.state_names.index(n) for n in task.state_names}
    assert (low[i["theta"]], high[i["theta"]]) == (-np.pi, np.pi)
    assert (low[i["x"]], high[i["x"]]) == (-1.5, 1.5)
    for v in ("theta_dot", "x_dot"):  # half the sampling half-widths, about zero
        assert high[i[v]] == -low[i[v]] == pytest.approx(task.sample_high[i[v]] / 2)


def _fake(task, seed, mode, episodes):
    return {
        "task": task, "seed": seed, "mode": mode, "learned": True, "phase1_s": 1.0,
        "phase2_s": 2.0, "total_s": 3.0, "phase2_episodes": 1, "wall_s": 1.0, "period_ms": 20.0,
        "score": {"success": 0.5, "start_kinds": {"plan": 1}, "start_s_median": 0.1,
                  "start_s_max": 0.2},
        "step_ms": {"median": 1.0, "p99": 2.0, "max": 3.0, "over_period": 0.0},
    }  # fmt: skip


def test_both_modes_per_seed_and_a_resumed_run(tmp_path):
    rows = tmp_path / "rows.jsonl"
    kwargs = dict(seeds=2, executor=LocalExecutor(1), rows_path=rows)
    result = starts.run(**kwargs, job=_fake)
    keys = [(r["seed"], r["mode"]) for r in result["rows"]]
    assert keys == [(0, "single"), (0, "box"), (1, "single"), (1, "box")]
    table = starts.format_table(result)
    assert table.count("| cartpole-swingup |") == 4 and "plan 1" in table
    lines = rows.read_text().splitlines()
    rows.write_text("\n".join(lines[:3]) + "\n")  # header and two rows: interrupted

    def only_the_missing(task, seed, mode, episodes):
        assert seed == 1, "a finished row was run again"
        return _fake(task, seed, mode, episodes)

    again = starts.run(**kwargs, job=only_the_missing)
    assert again["rows"] == result["rows"]


def test_evaluate_reports_how_episodes_began(mountain_car):
    plant, task = mountain_car
    boxed = task.with_start_box([-0.9, -0.02], [-0.2, 0.02])
    settings = derive_settings(plant, boxed)
    # test time: the GA's old budget (the bookkeeping is checked, not the successes)
    mpc = replace(
        settings.phase2.mpc, horizon_ga=replace(settings.phase2.mpc.horizon_ga, max_generations=3)
    )
    controller = rompla.Controller.for_plant(
        None, plant, boxed, config=mpc, rng=0, replan=settings.phase2.replan
    )
    result = evaluate(
        controller, lambda s: rompla.make("mountain-car")[0], boxed, episodes=4, seconds=150.0
    )
    kinds = result["start_kinds"]
    assert sum(kinds.values()) == 4
    wins = sum(n * result["success_by_kind"][k] for k, n in kinds.items())
    assert wins / 4 == pytest.approx(result["success_rate"])
    assert 0 <= result["start_s_median"] <= result["start_s_max"]


def test_a_start_box_from_the_command_line(cartpole):
    _, task = cartpole
    low, high = parse_start_box(["theta=-3:3", "x=-1.5:1.5"], task)
    assert low.tolist() == [-3.0, 0.0, 0.0, -1.5] and high.tolist() == [3.0, 0.0, 0.0, 1.5]
    with pytest.raises(ValueError, match="not a state"):
        parse_start_box(["phi=0:1"], task)
    with pytest.raises(ValueError, match="NAME=LOW:HIGH"):
        parse_start_box(["x=0"], task)
