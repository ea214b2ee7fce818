"""KiPLA: learning the mountain car from scratch, records, checkpoints and resume."""

import json
from dataclasses import asdict, replace

import numpy as np
import pytest

import rompla
from rompla.learning.model import LWPRModel, TrueModel
from rompla.phases.kipla import KiPLA, KiPLAConfig, execute_open_loop
from rompla.phases.pipeline import learn_phase1
from rompla.phases.settings import derive_settings
from rompla.planning.blind_rrt import BlindRRTConfig
from rompla.plants.mountain_car import MountainCarParams, MountainCarPlant

TIMING = ("planning_s", "learning_s")


def _settings():
    return derive_settings(*rompla.make("mountain-car"))


def _config(**kwargs):
    return replace(_settings().kipla, **kwargs)


def _new(seed=0, **kwargs):
    plant, task = rompla.make("mountain-car")
    model = LWPRModel.for_task(plant, task, **_settings().lwpr)
    return KiPLA(plant, task, model, config=_config(**kwargs), rng=seed)


def _untimed(history):
    return [{k: v for k, v in asdict(r).items() if k not in TIMING} for r in history]


def test_learns_the_mountain_car_from_scratch():
    kipla = _new(seed=0, max_iterations=40)
    history = kipla.run()
    assert kipla.solved, [(r.final_error, r.divergence) for r in history]
    assert history[0].explored_randomly  # an untrained model plans nothing
    last = history[-1]
    assert last.plan_reached_goal and last.executed_in_goal
    assert last.divergence <= kipla.config.match_tolerance
    # the solved plan, replayed open loop on a fresh plant, reaches the flag
    plant, task = rompla.make("mountain-car")
    replay = execute_open_loop(plant, task.start, kipla.last_plan.actions)
    assert task.is_goal(replay.states[-1])
    np.testing.assert_allclose(replay.states, kipla.last_execution.states)
    # interaction is counted: every executed control period of every iteration
    steps = sum(r.executed_steps for r in history)
    assert last.real_interaction_s == pytest.approx(steps * plant.dt)
    assert len(kipla.data) <= steps and kipla.model.n_samples_seen >= len(kipla.data)


def test_with_the_true_model_the_first_plan_succeeds():
    plant, task = rompla.make("mountain-car")
    kipla = KiPLA(plant, task, TrueModel.of_plant(plant), config=_config(max_iterations=3), rng=1)
    kipla.run()
    assert kipla.solved and len(kipla.history) == 1
    assert kipla.history[0].divergence < 1e-9


def test_a_plan_that_execution_does_not_follow_is_no_success():
    """A model of a stronger car plans to the flag; the real, weaker car cannot follow."""
    plant, task = rompla.make("mountain-car")
    strong = MountainCarPlant(MountainCarParams(power=0.003))
    model = TrueModel.of_plant(strong)
    kipla = KiPLA(plant, task, model, config=_config(max_iterations=2), rng=2)
    record = kipla.iteration()
    assert record.plan_reached_goal
    assert not record.success and record.divergence > kipla.config.match_tolerance


def test_an_execution_stops_once_it_has_diverged_beyond_matching():
    """The weaker car cannot follow the stronger car's plan: with ``stop_diverged`` the run
    stops at the first state beyond the bound, the run before it within, and the model
    learns exactly what ran."""
    plant, task = rompla.make("mountain-car")
    model = TrueModel.of_plant(MountainCarPlant(MountainCarParams(power=0.003)))
    whole = KiPLA(plant, task, model, config=_config(max_iterations=1), rng=2).iteration()
    kipla = KiPLA(plant, task, model, config=_config(max_iterations=1, stop_diverged=1.0), rng=2)
    record = kipla.iteration()
    plan, run = kipla.last_plan, kipla.last_execution
    assert record.plan_steps == whole.plan_steps  # the same plan, by the same seed
    assert record.executed_steps < record.plan_steps
    gaps = task.distance(run.states, plan.states[: len(run.states)])
    bound = kipla.config.match_tolerance
    assert gaps[-1] > bound and np.all(gaps[:-1] <= bound)
    assert record.divergence == pytest.approx(gaps[-1]) and not record.success
    assert record.real_interaction_s == pytest.approx(record.executed_steps * plant.dt)
    assert len(kipla.data) == record.executed_steps
    with pytest.raises(ValueError, match="stop_diverged"):
        KiPLAConfig(stop_diverged=0.5)


def test_a_matched_execution_that_stops_short_of_the_goal_is_finished_from_where_it_ended():
    """A model of a slightly stronger car plans to the flag; the real car follows the plan
    closely but stops short of it.  Finishing plans on from there, and the plant goes on."""
    model_plant = MountainCarPlant(MountainCarParams(power=0.00153))
    records = {}
    for finishes in (0, 2):
        plant, task = rompla.make("mountain-car")
        kipla = KiPLA(
            plant,
            task,
            TrueModel.of_plant(model_plant),
            config=_config(max_iterations=1, finishes=finishes),
            rng=0,
        )
        records[finishes] = kipla.iteration()
    short, finished = records[0], records[2]
    assert short.plan_reached_goal and short.divergence <= kipla.config.match_tolerance
    assert not short.executed_in_goal and not short.success and short.finishes == 0
    assert finished.success and 1 <= finished.finishes <= 2
    assert finished.executed_steps > short.executed_steps
    assert finished.real_interaction_s == pytest.approx(finished.executed_steps * plant.dt)
    # one continuous run from the start: the joined actions, replayed open loop on a fresh
    # plant, give the joined states and reach the flag
    fresh, _ = rompla.make("mountain-car")
    replay = execute_open_loop(fresh, task.start, kipla.last_plan.actions)
    np.testing.assert_allclose(replay.states, kipla.last_execution.states, atol=1e-12)
    assert task.is_goal(replay.states[-1])
    assert len(kipla.last_plan.states) == len(kipla.last_execution.states)
    assert len(kipla.data) == finished.executed_steps


def test_several_plans_per_iteration_execute_the_shortest():
    plant, task = rompla.make("mountain-car")
    model = TrueModel.of_plant(plant)
    kipla = KiPLA(plant, task, model, config=_config(plans_per_iteration=4), rng=3)
    kipla.iteration()
    # The same four trees, grown from the same generator, one after the other.
    planner = rompla.BlindRRT.for_plant(model, plant, task, config=kipla.config.planner, rng=3)
    plans = [planner.plan(task.start) for _ in range(4)]
    assert all(p.reached_goal for p in plans)
    durations = sorted(p.duration_s for p in plans)
    assert durations[0] < durations[-1]  # the trees differ, so choosing matters
    assert kipla.last_plan.duration_s == durations[0]
    assert kipla.history[-1].executed_steps == round(durations[0] / plant.dt)


class _Doubting(TrueModel):
    """The true mountain car, claiming doubt that grows with the distance from the valley's
    floor (x = -0.5)."""

    def predict_next(self, states, actions, *, return_std=False):
        nxt = super().predict_next(states, actions)
        if not return_std:
            return nxt
        return nxt, np.abs(states[:, :1] + 0.5) * np.array([[1.0, 1.0]])


def test_several_plans_per_iteration_can_execute_the_most_confident():
    plant, task = rompla.make("mountain-car")
    model = _Doubting(
        TrueModel.of_plant(plant).transition,
        state_dim=2,
        action_dim=1,
        dt=plant.dt,
        periodic=plant.periodic,
    )
    # A planner of its own, on a seed where the shortest and the most confident plans differ.
    planner = BlindRRTConfig(n_candidates=10, hold_steps=10, max_nodes=1000, goal_bias=0.05)
    config = _config(plans_per_iteration=4, plan_selection="confident", planner=planner)
    kipla = KiPLA(plant, task, model, config=config, rng=6)
    kipla.iteration()
    planner = rompla.BlindRRT.for_plant(model, plant, task, config=config.planner, rng=6)
    plans = [planner.plan(task.start) for _ in range(4)]
    assert all(p.reached_goal for p in plans)
    # The oracle: the summed distance from the floor along each plan (weighted, as the task's
    # metric weighs the doubt's two equal components).
    weight = np.linalg.norm(task.weights)
    doubt = [weight * np.abs(p.states[:-1, 0] + 0.5).sum() for p in plans]
    assert np.argmin(doubt) != np.argmin([p.duration_s for p in plans])  # the rules disagree
    np.testing.assert_array_equal(kipla.last_plan.actions, plans[int(np.argmin(doubt))].actions)


def test_same_seed_same_run():
    a, b = _new(seed=3, max_iterations=4), _new(seed=3, max_iterations=4)
    assert _untimed(a.run()) == _untimed(b.run())
    states = a.task.sample(0, 50)
    actions = np.zeros((50, 1))
    np.testing.assert_array_equal(
        a.model.predict_next(states, actions), b.model.predict_next(states, actions)
    )


def test_resume_after_interruption_equals_an_uninterrupted_run(tmp_path):
    full = _new(seed=4, max_iterations=6)
    full.run()

    class Interrupt(Exception):
        pass

    plant, task = rompla.make("mountain-car")
    model = LWPRModel.for_task(plant, task, **_settings().lwpr)
    broken = KiPLA(
        plant, task, model, config=_config(max_iterations=6), rng=4, checkpoint_dir=tmp_path
    )
    broken.iteration()
    broken.iteration()
    real_step = plant.step
    calls = {"n": 0}

    def failing_step(action):
        calls["n"] += 1
        if calls["n"] > 10:  # killed in the middle of the third execution
            raise Interrupt
        return real_step(action)

    plant.step = failing_step
    with pytest.raises(Interrupt):
        broken.iteration()
    saved = json.loads((tmp_path / "state.json").read_text())
    assert saved["step"] == 2

    plant2, task2 = rompla.make("mountain-car")
    resumed = KiPLA.resume(
        tmp_path, plant2, task2, LWPRModel.for_task(plant2, task2), config=_config(max_iterations=6)
    )
    assert len(resumed.history) == 2
    resumed.run()
    assert _untimed(resumed.history) == _untimed(full.history)
    np.testing.assert_array_equal(resumed.data.states, full.data.states)
    states = task.sample(1, 100)
    actions = np.random.default_rng(0).uniform(-1, 1, (100, 1))
    np.testing.assert_array_equal(
        resumed.model.predict_next(states, actions), full.model.predict_next(states, actions)
    )


def test_resume_errors(tmp_path):
    plant, task = rompla.make("mountain-car")
    with pytest.raises(FileNotFoundError, match=r"state\.json"):
        KiPLA.resume(tmp_path, plant, task, TrueModel.of_plant(plant))
    (tmp_path / "state.json").write_text("{not json")
    with pytest.raises(ValueError, match="not a kipla checkpoint"):
        KiPLA.resume(tmp_path, plant, task, TrueModel.of_plant(plant))
    cart, cart_task = rompla.make("cartpole-swingup")
    kipla = KiPLA(
        plant,
        task,
        TrueModel.of_plant(plant),
        config=_config(max_iterations=1),
        rng=0,
        checkpoint_dir=tmp_path,
    )
    kipla.run()
    with pytest.raises(ValueError, match="of task 'mountain-car'"):
        KiPLA.resume(tmp_path, cart, cart_task, TrueModel.cartpole(cart))


def test_learn_phase1_writes_phase1_json(tmp_path):
    plant, task = rompla.make("mountain-car")
    settings = replace(_settings(), kipla=_config(max_iterations=40))
    kipla = learn_phase1(plant, task, seed=0, out_dir=tmp_path, settings=settings)
    summary = json.loads((tmp_path / "phase1.json").read_text())
    for key in (
        "success",
        "iterations",
        "real_interaction_s",
        "wall_s",
        "model_rfs",
        "per_iteration",
    ):
        assert key in summary
    assert summary["success"] == kipla.solved
    assert summary["iterations"] == len(summary["per_iteration"]) == len(kipla.history)


def test_model_and_plant_must_agree():
    plant, _ = rompla.make("mountain-car")
    cart, task = rompla.make("cartpole-swingup")
    with pytest.raises(ValueError, match="model is for"):
        KiPLA(cart, task, TrueModel.of_plant(plant))


def test_bad_config():
    with pytest.raises(ValueError, match="max_iterations"):
        KiPLAConfig(max_iterations=0)
    with pytest.raises(ValueError, match="match_tolerance"):
        KiPLAConfig(match_tolerance=0.0)
    with pytest.raises(ValueError, match="plans_per_iteration"):
        KiPLAConfig(plans_per_iteration=0)
    with pytest.raises(ValueError, match="plan_selection"):
        KiPLAConfig(plan_selection="luckiest")
    with pytest.raises(ValueError, match="finishes"):
        KiPLAConfig(finishes=-1)
    with pytest.raises(ValueError):
        BlindRRTConfig(n_candidates=0)


def test_phase_1_plans_on_the_models_local_linear_form(monkeypatch):
    """The trees grow on LWPR's local-linear form (twice as fast); the plan executed is the
    model's prediction to rounding: replayed through the exact model, the same states."""
    kipla = _new(seed=0, max_iterations=3)
    kipla.iteration()  # an untrained model: random pushes, then data
    asked = []
    original = LWPRModel.rollout

    def recorded(self, states, actions, *, return_std=False, local=False):
        asked.append(local)
        return original(self, states, actions, return_std=return_std, local=local)

    monkeypatch.setattr(LWPRModel, "rollout", recorded)
    plan = kipla._plan()
    assert asked and all(asked) and len(plan.actions) > 0  # every rollout of the five trees
    monkeypatch.setattr(LWPRModel, "rollout", original)
    exact = rompla.learning.model.rollout(kipla.model, plan.states[:1], plan.actions[:, None])
    np.testing.assert_allclose(exact[:, 0], plan.states[1:], rtol=0, atol=1e-8)
