"""The generality bench's draws, systems and bookkeeping (its learning is the pipeline's)."""

import json
import time
from dataclasses import replace
from functools import partial

import numpy as np
import pytest

from rompla.bench.generality import GRAVITY, draw, feasible, run, system, why
from rompla.phases.pipeline import learn
from rompla.phases.settings import derive_settings
from rompla.sweeps.executor import LocalExecutor


def test_draws_lie_in_the_issues_ranges():
    rng = np.random.default_rng(0)
    for _ in range(200):
        c = draw("cartpole", rng)
        assert 0.3 <= c["cart_mass"] <= 3 and 0.05 <= c["pole_mass"] <= 1
        assert 0.3 <= c["pole_length"] <= 1.5 and 5 <= c["force_limit"] <= 20
        assert 1.5 <= c["rail"] <= 3 and abs(c["start_fraction"]) <= 0.8
        p = draw("pendulum", rng)
        ratio = p["torque_limit"] / (p["mass"] * GRAVITY * p["length"] / 2)
        assert 0.3 <= ratio <= 0.7  # a swing-up needs pumping


@pytest.mark.parametrize("kind", ["cartpole", "pendulum"])
def test_a_drawn_systems_task_is_in_the_plants_own_state_order(kind):
    params = draw(kind, np.random.default_rng(1))
    plant, task, noise = system(kind, params)
    assert task.state_names == plant.state_names
    hinge = plant.state_names.index("hinge")
    assert abs(task.start[hinge]) == pytest.approx(np.pi) and task.goal[hinge] == 0
    np.testing.assert_array_equal(task.periodic, plant.periodic)
    limit = params["force_limit"] if kind == "cartpole" else params["torque_limit"]
    assert noise == pytest.approx(0.1 * limit)
    assert plant.action_high[0] == pytest.approx(limit)
    if kind == "cartpole":
        slider = plant.state_names.index("slider")
        assert task.start[slider] == pytest.approx(params["start_fraction"] * params["rail"])


def _fake_job(infeasible, kind, index, params, episodes):
    """Marks the draws in ``infeasible`` so and "learns" the rest instantly (a partial of it is
    the job: it must pickle to reach the worker processes)."""
    row = {"kind": kind, "draw": index, "params": params, "infeasible": False}
    if (kind, index) in infeasible:
        return row | {"infeasible": True}
    return row | {
        "solved": index % 2 == 0,
        "phase1_s": float(index),
        "phase2_s": 1.0,
        "wall_s": 2.0,
        "eval_success": 0.95,
    }


def _job(infeasible=frozenset()):
    return partial(_fake_job, frozenset(infeasible))


def test_infeasible_draws_are_replaced_by_the_next_in_order(tmp_path):
    infeasible = {("cartpole", 1), ("cartpole", 3), ("pendulum", 0)}
    result = run(seed=5, per_kind=3, episodes=2, executor=LocalExecutor(2), job=_job(infeasible))
    draws = [(r["kind"], r["draw"]) for r in result["rows"]]
    assert draws == [("cartpole", d) for d in (0, 2, 4)] + [("pendulum", d) for d in (1, 2, 3)]
    assert result["infeasible_draws"] == {"cartpole": 2, "pendulum": 1}
    assert result["learned"] == 4 and result["learned_and_robust"] == 4  # the even draws
    assert result["median"]["phase1_s"] == pytest.approx(2.0)  # of 0, 2, 4, 1, 2, 3
    # the parameters are the seeded stream's, whatever the order the jobs finished in
    again = run(seed=5, per_kind=3, episodes=2, executor=LocalExecutor(1), job=_job(infeasible))
    assert again == result


def test_a_run_given_its_rows_file_goes_on_where_it_stopped(tmp_path):
    rows = tmp_path / "rows.jsonl"
    full = run(
        seed=5, per_kind=2, episodes=2, executor=LocalExecutor(1), job=_job(), rows_path=rows
    )
    lines = rows.read_text().splitlines()
    assert json.loads(lines[0]) == {"bench": "generality", "seed": 5, "episodes": 2}
    assert len(lines) == 1 + 4
    rows.write_text("\n".join(lines[:3]) + "\n")  # "interrupted" after two rows
    seen = []
    resumed = run(
        seed=5,
        per_kind=2,
        episodes=2,
        executor=LocalExecutor(1),
        job=_job(),
        rows_path=rows,
        on_row=seen.append,
    )
    assert resumed == full
    assert len(rows.read_text().splitlines()) == 1 + 4  # only the two missing rows appended
    assert rows.read_text().splitlines()[:3] == lines[:3]
    assert len(seen) == 4  # the two read back and the two learned
    with pytest.raises(ValueError, match="another bench run"):
        run(seed=6, per_kind=2, episodes=2, executor=LocalExecutor(1), job=_job(), rows_path=rows)


def test_a_failure_says_why():
    plant, task, _ = system("pendulum", draw("pendulum", np.random.default_rng(2)))
    settings = derive_settings(plant, task)
    settings = replace(settings, kipla=replace(settings.kipla, max_iterations=1))
    result = learn(plant, task, settings=settings, seed=0)
    assert not result.summary["phase1_success"]
    assert why(result, None).startswith("phase 1: ")
    assert "of 1 plans reached the goal in the model" in why(result, None)
    # A plan that reached the goal and was executed as planned, but whose execution did not end
    # in the goal: said so, not only its (small) divergence.
    record = replace(result.kipla.history[0], plan_reached_goal=True, divergence=0.1)
    result.kipla.history[0] = record
    assert why(result, None).endswith(
        "diverged by 0.10 (a match is <= 0.15); 1 matched, but ended outside the goal or left "
        "the valid region"
    )


def test_a_phase2_failure_says_why():
    """Phase 1 learned, phase 2 cut short before it could be stable (one episode, two needed)."""
    plant, task, _ = system("pendulum", draw("pendulum", np.random.default_rng(2)))
    settings = derive_settings(plant, task)
    phase2 = replace(settings.phase2, max_episodes=1, stable_episodes=2)
    result = learn(plant, task, settings=replace(settings, phase2=phase2), seed=0)
    assert result.summary["phase1_success"] and not result.summary["phase2_success"]
    assert why(result, None) == (
        f"phase 2: {int(result.closed_loop.history[0].success)} of 1 episodes succeeded, "
        "never 2 stable in a row"
    )
    # stable, but not robust in the model: the noisy episodes imagined there say so
    learner = result.closed_loop
    learner.history[0].imagined_success = 0.5
    assert why(result, None).endswith(
        "in the model at most 50 % of the noisy episodes did (a stop needs 95 %)"
    )
    # robust in the model, but the model held tighter than the real success did
    learner.history[0].hold_spread, learner.history[0].calibration_spread = 0.5, 0.25
    learner.history[0].calibration_run = learner.history[0].calibration_wins = 20
    assert why(result, None).endswith(
        "after 1 of them the noisy episodes in the model passed, but the model held tighter than "
        "the real system: none of its episodes held as wide as the real success (last 0.25 "
        "against 0.50)"
    )


def test_feasibility_is_decided_by_the_node_budget_not_the_clock(monkeypatch):
    """A pendulum that can lift itself is feasible however slow the machine: with a clock
    that jumps an hour per reading a time limit stops the planner at once, the default does
    not."""
    params = {"mass": 0.5, "length": 0.4, "torque_limit": 1.5 * 0.5 * GRAVITY * 0.4 / 2}
    plant, task, _ = system("pendulum", params)
    clock = iter(range(0, 10**9, 3600))
    # the planner reads its deadline from time.perf_counter: the whole process's clock
    monkeypatch.setattr(time, "perf_counter", lambda: float(next(clock)))
    assert feasible(plant, task, seed=0)
    assert not feasible(plant, task, seed=0, max_time_s=60.0)
