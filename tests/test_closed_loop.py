"""Phase 2 and the whole pipeline: controllers, closed-loop learning, resume, evaluation."""

import copy
import json
from dataclasses import asdict, replace

import numpy as np
import pytest

import rompla
from rompla.cli import main
from rompla.control.controller import Controller, load_controller
from rompla.control.galmpc import GALMPCConfig
from rompla.control.replanning import Reference
from rompla.control.smoothing import make_reference
from rompla.control.tracking import GoalRegulator
from rompla.learning.data import TransitionBuffer
from rompla.learning.model import LWPRModel, TrueModel
from rompla.phases.closed_loop import ClosedLoopLearner, EpisodeSummary, Phase2Config
from rompla.phases.episodes import EpisodeRecord, evaluate, hold_spread, seeded_copy
from rompla.phases.evidence import success_interval
from rompla.phases.pipeline import learn, load_model
from rompla.phases.settings import derive_settings
from rompla.plants.base import ProcessNoise
from rompla.plants.model_plant import ModelPlant
from rompla.sweeps.executor import LocalExecutor

TIMING = ("wall_s", "act_ms")


@pytest.fixture
def mountain_car_run(mountain_car_learned):
    """The whole pipeline on the mountain car, from scratch: its folder and summary."""
    out = mountain_car_learned
    return out, json.loads((out / "summary.json").read_text())


def _mc_reference_controller(seed=0):
    """A mountain-car controller with a model learned from random pushes and a goal reference."""
    plant, task = rompla.make("mountain-car")
    rng = np.random.default_rng(seed)
    states = task.sample(rng, 1500)
    actions = rng.uniform(-1, 1, (1500, 1))
    model = LWPRModel.for_task(plant, task, init_D=25.0)
    model.update(states, actions, plant.transition(states, actions))
    times = np.arange(3.0)
    reference = np.linspace(task.start, task.goal, 3)
    config = replace(derive_settings(plant, task).phase2.mpc, horizon_blocks=4)
    return (
        plant,
        task,
        Controller.for_plant(model, plant, task, times, reference, config=config, rng=seed),
    )


def test_pipeline_learns_the_mountain_car(mountain_car_run):
    out, summary = mountain_car_run
    assert summary["success"]
    for key in ("real_interaction_s", "wall_s", "phase1_iterations", "phase2_episodes"):
        assert summary[key] > 0
    assert summary["real_interaction_s"] == pytest.approx(
        summary["phase1_real_interaction_s"] + summary["phase2_real_interaction_s"]
    )
    # the learned controller, reloaded, drives the real car to the flag (the task asks nothing
    # after it: the episode is decided there)
    controller = load_controller(out)
    plant, task = rompla.make("mountain-car")
    record = rompla.run_episode(controller, plant, task, seconds=200.0, until_decided=True)
    assert record.success and task.is_goal(record.states[record.states.shape[0] - 1])


def test_reference_is_the_smoothed_phase1_run(mountain_car_run):
    out, _ = mountain_car_run
    executed = np.load(out / "phase1_last.npz")["executed_states"]
    ref = load_controller(out).reference_states
    np.testing.assert_array_equal(ref[[0, -1]], executed[[0, -1]])
    assert ref.shape == executed.shape


def test_reloaded_controller_acts_identically(tmp_path):
    plant, task, controller = _mc_reference_controller()
    controller.save(tmp_path / "c")
    reloaded = Controller.load(tmp_path / "c")
    a = rompla.run_episode(controller, plant, task, seconds=30.0)
    b = rompla.run_episode(reloaded, rompla.make("mountain-car")[0], task, seconds=30.0)
    np.testing.assert_array_equal(a.actions, b.actions)
    assert reloaded.task.to_dict() == task.to_dict()


def test_controller_file_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"controller\.json"):
        Controller.load(tmp_path)
    (tmp_path / "controller.json").write_text('{"kind": "other"}')
    with pytest.raises(ValueError, match="not a rompla controller"):
        Controller.load(tmp_path)
    plant, task = rompla.make("mountain-car")
    true = Controller.for_plant(
        TrueModel.of_plant(plant), plant, task, np.zeros(1), task.goal[None], config=GALMPCConfig()
    )
    with pytest.raises(ValueError, match="LWPRModel"):
        true.save(tmp_path / "true")
    with pytest.raises(FileNotFoundError):
        load_model(tmp_path / "nothing")


def _untimed(history):
    return [{k: v for k, v in asdict(e).items() if k not in TIMING} for e in history]


def test_phase2_resume_equals_uninterrupted(tmp_path):
    config = Phase2Config(
        max_episodes=3,
        stable_episodes=3,
        episode_seconds=40.0,
        learning_noise=0.1,
        mpc=_mc_reference_controller()[2].config,
    )
    plant, task, controller = _mc_reference_controller(seed=5)
    full = ClosedLoopLearner(plant, task, controller, config=config, rng=7)
    full.run()

    plant, task, controller = _mc_reference_controller(seed=5)
    first = ClosedLoopLearner(
        plant, task, controller, config=config, rng=7, checkpoint_dir=tmp_path
    )
    first.episode()
    plant2, task2 = rompla.make("mountain-car")
    resumed = ClosedLoopLearner.resume(tmp_path, plant2, task2, config=config)
    assert len(resumed.history) == 1
    resumed.run()
    assert _untimed(resumed.history) == _untimed(full.history)
    states = task.sample(0, 20)
    actions = np.zeros((20, 1))
    np.testing.assert_array_equal(
        resumed.model.predict_next(states, actions), full.model.predict_next(states, actions)
    )


def test_phase2_learns_from_every_episode():
    plant, task, controller = _mc_reference_controller(seed=2)
    learner = ClosedLoopLearner(
        plant, task, controller, config=Phase2Config(max_episodes=2, episode_seconds=20.0)
    )
    seen = controller.model.n_samples_seen
    learner.run()
    steps = sum(e.steps for e in learner.history)
    assert controller.model.n_samples_seen == seen + steps
    assert learner.real_interaction_s == pytest.approx(steps * plant.dt)


class _Idle:
    """A controller that pushes with ``force`` (none by default), with a model to teach."""

    def __init__(self, model, force=0.0):
        self.model, self.force = model, force
        # what a checkpoint keeps of a controller: a reference and the GA's generator
        self.library = [Reference(np.arange(2.0), np.zeros((2, 4)))]
        self.rng = np.random.default_rng(0)

    def reset(self, state):
        pass

    def act(self, state):
        return np.array([self.force])


def _near_upright():
    """The cart-pole task started just off upright, and the step its uncontrolled pole falls."""
    plant, task = rompla.make("cartpole-swingup")
    task = replace(task, start=np.array([0.01, 0.0, 0.0, 0.0]))  # in the goal
    full = rompla.run_episode(_Idle(None), plant, task, seconds=3.0)
    fall = int(np.argmax(~task.holds(full.states)))
    assert 20 < fall < len(full.actions)
    return plant, task, full, fall


def _idle_config(plant, fall, **options):
    """Phase 2 for the idle pole of :func:`_near_upright`: episodes that end before it falls
    (the task's hold, to the end, is kept), successes held 10 steps less."""
    return Phase2Config(
        episode_seconds=(fall - 5) * plant.dt,
        until_decided=True,
        success_hold=(fall - 10) * plant.dt,
        **options,
    )


def test_a_success_hold_ends_learning_episodes_once_the_goal_has_held_that_long():
    """Oracle: an uncontrolled pole started just off upright holds until it falls at a step
    found from a whole run; a success hold shorter than that ends the episode at its end, a
    success, and everything counts what was run."""
    plant, task, full, fall = _near_upright()
    hold_steps = fall - 10

    def one_episode(**config):
        model = LWPRModel.for_task(plant, task)
        learner = ClosedLoopLearner(
            plant, task, _Idle(model), config=Phase2Config(episode_seconds=3.0, **config), rng=0
        )
        return learner.episode(), model, learner

    held, model, learner = one_episode(until_decided=True, success_hold=hold_steps * plant.dt)
    assert held.success and held.steps == hold_steps
    assert model.n_samples_seen == hold_steps
    assert learner.real_interaction_s == pytest.approx(hold_steps * plant.dt)
    np.testing.assert_array_equal(learner.last_record.states, full.states[: hold_steps + 1])
    assert learner.task is task  # the task itself is not changed: evaluation judges its hold
    # without it the episode goes on to the fall, which fails the task's hold to the end
    fell, _, _ = one_episode(until_decided=True)
    assert not fell.success and fell.steps == fall
    # a success hold longer than the task's own changes nothing, nor without until_decided
    short = replace(task, hold=replace(task.hold, seconds=hold_steps * plant.dt))
    learner = ClosedLoopLearner(
        plant,
        short,
        _Idle(LWPRModel.for_task(plant, task)),
        config=Phase2Config(until_decided=True, success_hold=2.0),
    )
    assert learner.learning_task is short
    whole, _, _ = one_episode(success_hold=hold_steps * plant.dt)
    assert not whole.success and whole.steps == len(full.actions)


def test_a_stop_is_decided_on_the_tasks_own_hold():
    """With a success hold, the episode after two successes in a row (of three) is judged on
    the task's hold, to the episode's end; the stop rule wants its last success judged so."""
    plant, task, _, fall = _near_upright()
    task = task.with_start_box(task.start, task.start)  # its stop rule: no divergence
    config = _idle_config(plant, fall, stable_episodes=3)
    model = LWPRModel.for_task(plant, task)
    learner = ClosedLoopLearner(plant, task, _Idle(model), config=config, rng=0)
    learner.run()
    assert learner.solved and [e.steps for e in learner.history] == [fall - 10] * 2 + [fall - 5]
    assert [e.full_hold for e in learner.history] == [False, False, True]
    assert model.n_samples_seen == 3 * (fall - 10) + 5  # every success learned at once
    learner.history[-1].full_hold = False
    assert not learner.solved


def test_without_full_hold_stop_the_short_successes_stop_and_the_dreams_judge_the_whole_hold():
    """Oracle: the idle pole of :func:`_near_upright` holds for the success hold and falls
    before the episode's end.  Without ``full_hold_stop`` a real success of the short hold
    is the stop rule's; its dreams, in the true model, run the task's hold to the end, see the
    fall, and refuse it."""
    plant, task, _, fall = _near_upright()
    task = task.with_start_box(task.start, task.start)  # its stop rule: no divergence
    short = _idle_config(plant, fall, stable_episodes=1, full_hold_stop=False)
    learner = ClosedLoopLearner(plant, task, _Idle(LWPRModel.for_task(plant, task)), config=short)
    learner.run()
    assert learner.solved and [e.steps for e in learner.history] == [fall - 10]
    assert not learner.history[0].full_hold
    # the rule of the task's own hold judges the same first episode on it, to the end
    whole = ClosedLoopLearner(
        plant,
        task,
        _Idle(LWPRModel.for_task(plant, task)),
        config=replace(short, full_hold_stop=True),
    )
    whole.run()
    assert whole.solved and [e.steps for e in whole.history] == [fall - 5]
    dreamt = replace(short, episode_seconds=3.0, imagined_episodes=2, max_episodes=2)
    model = TrueModel.of_plant(plant)
    learner = ClosedLoopLearner(plant, task, _Idle(model), config=dreamt, rng=0)
    learner.run()
    assert [e.success for e in learner.history] == [True, True]
    assert [e.imagined_wins for e in learner.history] == [0, 0] and not learner.solved


def test_hold_spread_is_the_rms_of_the_held_distance_over_its_bound_from_the_goals_entry():
    """Oracle by hand: the cart-pole's pole angle enters the goal at the third state and then
    sits at known angles; the spread is the RMS of those over 1.5 tolerances, cut after
    ``seconds``; NaN without an entry or a held dimension."""
    _, task = rompla.make("cartpole-swingup")
    theta = task.state_names.index("theta")
    bound = task.hold.scale * task.tolerance[theta]
    angles = np.array([3.0, 1.0, 0.1, -0.2, 0.28, 0.05])  # held (< 0.3) after the entry
    states = np.zeros((len(angles), task.state_dim))
    states[:, theta] = angles
    steps = len(angles) - 1
    record = EpisodeRecord(
        times=0.1 * np.arange(len(angles)),
        states=states,
        actions=np.zeros((steps, 1)),
        reference_indices=np.full(steps, -1),
        reference_states=np.full((steps, task.state_dim), np.nan),
        tracking_mse=np.nan,
        reached_goal=True,
        balanced=True,
        valid=True,
        success=True,
    )
    assert task.is_goal(states)[:3].tolist() == [False, False, True]
    expected = np.sqrt(np.mean((angles[2:] / bound) ** 2))
    assert hold_spread(record, task) == pytest.approx(expected, rel=1e-12)
    assert hold_spread(record, task, 0.1) == pytest.approx(
        np.sqrt(np.mean((angles[2:4] / bound) ** 2))
    )
    assert hold_spread(record, task, 99.0) == pytest.approx(expected, rel=1e-12)
    assert np.isnan(hold_spread(replace(record, states=states[:2]), task))
    assert np.isnan(hold_spread(record, replace(task, hold=rompla.Hold(()))))
    with pytest.raises(ValueError, match="seconds"):
        hold_spread(record, task, 0.0)


def _paced(model, rate):
    """``model`` with every state moving at ``rate`` times its speed."""
    return TrueModel(
        lambda s, a: s + rate * (model.transition(s, a) - s),
        state_dim=model.state_dim,
        action_dim=model.action_dim,
        dt=model.dt,
        periodic=model.periodic,
    )


def test_the_calibrated_stop_wants_the_model_to_hold_no_tighter_than_the_real_success():
    """Oracle: the idle pole of :func:`_near_upright` leans off upright in its true model as
    it does for real, so a dream's hold spreads as the real success's did.  In a model where it
    moves a little faster it leans further: the first calibration episode holds wider and the
    rule stops.  In one where it moves at half the rate it leans less: every dream succeeds,
    and only the calibration refuses the stop, after running all its episodes."""
    plant, task, _, fall = _near_upright()
    task = task.with_start_box(task.start, task.start)  # its stop rule: no divergence
    config = _idle_config(
        plant, fall, stable_episodes=1, full_hold_stop=False, imagined_episodes=3,
        imagined_success=1.0, max_episodes=1,
    )  # fmt: skip

    def stopped(model, **options):
        learner = ClosedLoopLearner(
            plant, task, _Idle(model), config=replace(config, **options), rng=0
        )
        (summary,) = learner.run()
        assert summary.success and summary.imagined_wins == 3
        return learner, summary

    true = TrueModel.of_plant(plant)
    learner, summary = stopped(true, imagined_calibration=True)
    window = (fall - 10) * plant.dt
    assert summary.hold_spread == pytest.approx(
        hold_spread(learner.last_record, task, window), rel=1e-12
    )
    assert 0 < summary.hold_spread < 1
    assert summary.calibration_spread == pytest.approx(summary.hold_spread, rel=1e-6)
    learner, summary = stopped(_paced(true, 1.02), imagined_calibration=True)
    assert summary.calibration_spread > summary.hold_spread
    assert (summary.calibration_run, summary.calibration_wins) == (1, 1) and learner.solved
    calibration = learner.evidence()["calibration"]
    assert calibration["real_hold_spread"] == summary.hold_spread
    assert calibration["widest_hold_spread"] == summary.calibration_spread
    learner, summary = stopped(_paced(true, 0.5), imagined_calibration=True)
    assert summary.calibration_spread < 0.9 * summary.hold_spread
    assert (summary.calibration_run, summary.calibration_wins) == (3, 3)
    assert not learner.solved and learner.verdict == "not verified"
    learner, summary = stopped(_paced(true, 0.5))
    assert learner.solved and summary.calibration_run == 0  # the uncalibrated rule vouches


def test_the_calibration_dreams_in_the_model_that_ran_the_success():
    """The imagined episodes judge the model learning would stop with (it learned the
    success); the calibration's judge the one that ran the success, as it ran it."""
    plant, task, _, fall = _near_upright()
    task = task.with_start_box(task.start, task.start)  # its stop rule: no divergence
    config = _idle_config(
        plant, fall, stable_episodes=1, full_hold_stop=False, imagined_episodes=1,
        imagined_success=1.0, max_episodes=1, imagined_calibration=True,
    )  # fmt: skip
    model = LWPRModel.for_task(plant, task)
    learner = ClosedLoopLearner(plant, task, _Idle(model), config=config, rng=0)
    seen = []
    imagine = learner.imagine

    def counted(n, **kw):
        dreamer = kw.get("controller") or learner.controller
        seen.append((kw.get("until_wider") is not None, dreamer.model.n_samples_seen))
        return imagine(n, **kw)

    learner.imagine = counted
    summary = learner.episode()
    assert summary.success and summary.imagined_wins == 1 and summary.calibration_run >= 1
    assert seen == [(False, model.n_samples_seen), (True, 0)]  # it ran untaught


def test_phase2_replays_what_the_model_learned_before(tmp_path):
    """The transitions a model learned before phase 2 are replayed with phase 2's: after one
    episode the model has seen them once, the episode's once, then both ``replay_passes``
    more times; a resumed learner replays them too."""
    plant, task, full, fall = _near_upright()
    known = TransitionBuffer.empty(4, 1)
    known.extend(full.states[:-1], full.actions, full.states[1:])
    config = replace(_idle_config(plant, fall), replay_passes=2)

    def episode_seen(learned):
        model = LWPRModel.for_task(plant, task).update(
            known.states, known.actions, known.next_states
        )
        learner = ClosedLoopLearner(
            plant, task, _Idle(model), config=config, rng=0, learned=learned,
            checkpoint_dir=tmp_path,
        )  # fmt: skip
        steps = learner.episode().steps
        return model.n_samples_seen - len(known), steps, learner

    seen, steps, learner = episode_seen(known)
    assert seen == steps + 2 * (len(known) + steps)
    np.testing.assert_array_equal(learner.data.states[: len(known)], known.states)
    resumed = ClosedLoopLearner.resume(tmp_path, plant, task, config=config)
    assert len(resumed.data) == len(known) + steps
    alone, steps, _ = episode_seen(None)
    assert alone == steps + 2 * steps


def test_verify_frozen_learns_successes_only_when_the_streak_breaks(tmp_path):
    """Oracle: the model after a streak of successes and a failure equals a fresh model taught
    the three episodes' transitions in order; during the streak it learns nothing, so the
    controller the stop rule passes is the one the streak ran."""
    plant, task, full, fall = _near_upright()
    # a box of one start: its stop rule asks for successes that did not diverge, not for
    # stable tracking errors (an idle controller tracks nothing)
    task = task.with_start_box(task.start, task.start)
    config = _idle_config(plant, fall, stable_episodes=3, verify_frozen=True)
    known = (full.states[:-1], full.actions, full.states[1:])

    def model():  # one that knows something, so that a checkpoint holds it
        return LWPRModel.for_task(plant, task).update(*known)

    controller = _Idle(model())
    records = []
    learner = ClosedLoopLearner(
        plant,
        task,
        controller,
        config=config,
        rng=0,
        callback=lambda _l, _s, record: records.append(record),
        checkpoint_dir=tmp_path,
    )
    for _ in range(2):
        assert learner.episode().success
    assert controller.model.n_samples_seen == len(full.actions) and len(learner.data) == 0
    assert len(learner.pending) == learner.history[-1].pending_steps == 2 * (fall - 10)
    resumed = ClosedLoopLearner.resume(tmp_path, plant, task, config=config)
    np.testing.assert_array_equal(resumed.pending.states, learner.pending.states)
    controller.force = 10.0  # knocks the pole over: a failure
    assert not learner.episode().success
    oracle = model()
    for record in records:
        oracle.update(record.states[:-1], record.actions, record.states[1:])
    states, actions = task.sample(0, 20), np.zeros((20, 1))
    np.testing.assert_array_equal(
        controller.model.predict_next(states, actions), oracle.predict_next(states, actions)
    )
    assert len(learner.pending) == 0 and len(learner.data) == sum(len(r.actions) for r in records)
    # a new streak that passes the stop rule leaves the model as its first success found it;
    # its last episode is judged on the task's hold, to the episode's end
    controller.force = 0.0
    seen = controller.model.n_samples_seen
    for _ in range(3):
        assert not learner.solved
        learner.episode()
    assert learner.solved and controller.model.n_samples_seen == seen
    assert [e.steps for e in learner.history[-3:]] == [fall - 10, fall - 10, fall - 5]


def test_verify_frozen_learns_a_full_window_that_does_not_pass():
    """Without a start box the stop rule asks for stable tracking errors, which an idle
    controller (no reference, MSE NaN) never has: a window of one success learns at once.
    The window's one episode is judged on the task's hold: on a run that the pole falls in,
    it fails."""
    plant, task, _, fall = _near_upright()
    config = _idle_config(plant, fall, stable_episodes=1, verify_frozen=True)
    controller = _Idle(LWPRModel.for_task(plant, task))
    learner = ClosedLoopLearner(plant, task, controller, config=config, rng=0)
    assert learner.episode().success and not learner.solved
    assert controller.model.n_samples_seen == fall - 5 and len(learner.pending) == 0
    longer = ClosedLoopLearner(
        plant,
        task,
        _Idle(LWPRModel.for_task(plant, task)),
        config=replace(config, episode_seconds=3.0),
    )
    assert not longer.episode().success and longer.history[-1].steps == fall


def _cut_reference_episode(learned, fraction, lag):
    """One learning episode of the learned mountain-car controller given the first
    ``fraction`` of its reference, under the goal-lag bound ``lag``."""
    cut = int(len(learned.reference_times) * fraction)
    plant, task = rompla.make("mountain-car")
    controller = Controller(
        copy.deepcopy(learned.model),  # each episode learns into its own copy
        task,
        learned.reference_times[:cut],
        learned.reference_states[:cut],
        config=learned.config,
        rng=0,
        bounds=learned.bounds,
    )
    config = Phase2Config(max_episodes=1, episode_seconds=200.0, max_goal_lag=lag)
    learner = ClosedLoopLearner(plant, task, controller, config=config, rng=0)
    return learner.episode(), learner.last_record, learned.reference_times[cut - 1]


def test_a_late_goal_is_no_success_under_a_lag_bound(mountain_car_run):
    out, _ = mountain_car_run
    learned = load_controller(out)
    # A cut reference: the controller then reaches the flag after it ends.  How much of it
    # a controller needs to get there at all depends on how well it learned.
    for fraction in (0.5, 0.625, 0.75, 0.875):
        episode, record, end = _cut_reference_episode(learned, fraction, None)
        if record.success:
            break
    assert episode.success and record.success
    assert record.goal_time > end
    bound, ample = (_cut_reference_episode(learned, fraction, lag) for lag in (0.0, 1e6))
    assert bound[1].goal_time == record.goal_time  # the same episode, seed for seed
    assert not bound[0].success
    assert ample[0].success


def test_solved_needs_stable_successes():
    plant, task, controller = _mc_reference_controller()
    learner = ClosedLoopLearner(plant, task, controller, config=Phase2Config(stable_episodes=2))
    base = dict(
        reached_goal=True,
        balanced=True,
        valid=True,
        steps=1,
        real_interaction_s=1.0,
        wall_s=0.0,
        act_ms=0.0,
        model_rfs=1,
    )
    from rompla.phases.closed_loop import EpisodeSummary

    learner.history = [
        EpisodeSummary(1, True, tracking_mse=0.1, **base),
        EpisodeSummary(2, True, tracking_mse=0.5, **base),
    ]
    assert not learner.solved  # 0.5 is not within 50 % of the mean 0.3
    learner.history.append(EpisodeSummary(3, True, tracking_mse=0.45, **base))
    assert learner.solved
    learner.history.append(EpisodeSummary(4, False, tracking_mse=0.45, **base))
    assert not learner.solved


class _PushRight:
    """A controller that always pushes the car to the right."""

    def act(self, state):
        return np.array([1.0])


def _car_of_seed(seed):
    """A mountain car whose episode under :class:`_PushRight` is decided by ``seed % 3``.

    0: the push drives it left (``power < 0``) into the wall: it never reaches the flag.
    1: a strong motor climbs straight to the flag and stays at the road's end: a success.
    2: the same, but the valid region ends at 0.55 m, past the flag: it reaches the flag, then
       leaves the valid region and the episode ends early: reached, yet no success.
    """
    power = -0.01 if seed % 3 == 0 else 0.01
    plant = rompla.MountainCarPlant(rompla.MountainCarParams(power=power))
    plant.state_high = np.array([0.55 if seed % 3 == 2 else 0.6, plant.state_high[1]])
    return plant


def test_evaluate_counts_successes():
    """Oracle: each episode's outcome follows from the seed evaluate hands to ``make_plant``."""
    _, task = rompla.make("mountain-car")
    seeds = []

    def make_plant(seed):
        seeds.append(seed)
        return _car_of_seed(seed)

    result = evaluate(
        _PushRight(),
        make_plant,
        task,
        episodes=12,
        seconds=60.0,
        start_noise=[0.05, 0.0],
        rng=1,  # a draw of all three outcomes
    )
    outcome = np.array(seeds) % 3
    assert len(set(seeds)) == 12, "one fresh plant per episode"
    assert set(outcome) == {0, 1, 2}, "the draw should exercise every outcome"
    assert result["episodes"] == 12
    assert result["success_rate"] == pytest.approx(np.mean(outcome == 1), abs=1e-12)
    # reported with its Wilson interval
    assert result["success_interval"] == list(success_interval(int(np.sum(outcome == 1)), 12))
    assert result["reached_goal_rate"] == pytest.approx(np.mean(outcome != 0), abs=1e-12)
    assert np.isnan(result["mean_tracking_mse"])  # a controller without a reference


def _noisy_car(seed):
    return rompla.make("mountain-car", noise=ProcessNoise(force_std=0.05), rng=seed)[0]


def test_evaluate_equals_the_mean_of_its_episodes(mountain_car_run):
    """Oracle: the learned controller's episodes run one by one on the plants of the seeds
    evaluate draws, each from a copy of the controller seeded as its episode's; on a pool of
    two processes the same."""
    out, _ = mountain_car_run
    controller = load_controller(out)
    _, task = rompla.make("mountain-car")
    seeds = []

    def make_plant(seed):
        seeds.append(seed)
        return _noisy_car(seed)

    result = evaluate(controller, make_plant, task, episodes=2, seconds=200.0, rng=3)
    drawn = np.random.default_rng(3).integers(2**31, size=(2, 3))  # plant, start, controller
    assert seeds == list(drawn[:, 0])
    records = [
        rompla.run_episode(seeded_copy(controller, c), _noisy_car(p), task, seconds=200.0)
        for p, _, c in drawn
    ]
    mse = np.array([r.tracking_mse for r in records])
    assert result["episodes"] == 2 and np.all(np.isfinite(mse))
    assert result["success_rate"] == pytest.approx(np.mean([r.success for r in records]))
    assert result["reached_goal_rate"] == pytest.approx(np.mean([r.reached_goal for r in records]))
    assert result["mean_tracking_mse"] == pytest.approx(mse.mean(), rel=1e-12)
    pool = LocalExecutor(2)
    try:
        pooled = evaluate(
            controller, _noisy_car, task, episodes=2, seconds=200.0, rng=3, executor=pool
        )
    finally:
        pool.close()
    timing = ("mean_act_ms", "start_s_median", "start_s_max")  # wall clock
    assert {k: v for k, v in pooled.items() if k not in timing} == {
        k: v for k, v in result.items() if k not in timing
    }


def test_bad_phase2_config():
    with pytest.raises(ValueError):
        Phase2Config(max_episodes=0)
    with pytest.raises(ValueError):
        Phase2Config(learning_noise=-1.0)
    with pytest.raises(ValueError, match="max_goal_lag"):
        Phase2Config(max_goal_lag=-1.0)
    with pytest.raises(ValueError, match="success_hold"):
        Phase2Config(success_hold=0.0)


def test_make_reference_keeps_the_ends(cartpole):
    _, task = cartpole
    times = 0.02 * np.arange(50)
    states = np.cumsum(np.random.default_rng(0).normal(0, 0.05, (50, 4)), axis=0)
    ref = make_reference(times, states, task)
    np.testing.assert_array_equal(ref[[0, -1]], states[[0, -1]])


def test_a_learned_model_is_reused(mountain_car_run):
    """Starting from the model of a finished run: it plans to the goal from the first iteration,
    where an empty model can only explore, and goes on learning from there."""
    out, _ = mountain_car_run
    plant, task = rompla.make("mountain-car")
    model = load_model(out)
    seen = model.n_samples_seen
    reused = rompla.learn_phase1(plant, task, model=model, seed=3)
    assert reused.solved
    first = reused.history[0]
    assert not first.explored_randomly and first.plan_reached_goal
    phase1 = json.loads((out / "phase1.json").read_text())
    assert phase1["per_iteration"][0]["explored_randomly"]
    assert reused.model.n_samples_seen > seen


def test_a_second_goal_for_the_cart_pole():
    _, task = rompla.make("cartpole-swingup-right")
    assert task.goal[3] == 1.0 and task.start[3] == 2.0


def test_phase1_alone_then_resume_goes_on_to_phase2(mountain_car_run, tmp_path):
    """``learn --phase 1`` then ``learn --resume``: phase 2 starts from the checkpointed phase 1
    (no crash on its missing in-memory execution) and the run ends as an uninterrupted one."""
    whole, _ = mountain_car_run
    out = str(tmp_path / "run")
    assert main(
        ["learn", "mountain-car", "--seed", "0", "--out", out, "--phase", "1", "--quiet"]
    ) in (0, 3)
    assert not (tmp_path / "run" / "phase2").exists()
    status = main(["learn", "mountain-car", "--seed", "0", "--out", out, "--resume", "--quiet"])
    resumed = json.loads((tmp_path / "run" / "summary.json").read_text())
    uninterrupted = json.loads((whole / "summary.json").read_text())
    assert status == (0 if uninterrupted["success"] else 3)
    for key in ("success", "phase1_iterations", "phase2_episodes", "real_interaction_s"):
        assert resumed[key] == uninterrupted[key], key
    assert resumed["phase2_episodes"] > 0


class _ProtocolOnly:
    """The mountain car behind the plant protocol and nothing else (no noise, no wrap)."""

    def __init__(self):
        self._car = rompla.MountainCarPlant()
        self.steps_taken = 0
        for name in ("state_names", "action_names", "periodic", "dt"):
            setattr(self, name, getattr(self._car, name))
        for name in ("state_low", "state_high", "action_low", "action_high"):
            setattr(self, name, getattr(self._car, name).copy())

    state_dim = property(lambda self: self._car.state_dim)
    action_dim = property(lambda self: self._car.action_dim)
    state = property(lambda self: self._car.state)

    def reset(self, state=None, *, seed=None):
        return self._car.reset(state, seed=seed)

    def step(self, action):
        self.steps_taken += 1  # interaction, counted at the plant
        return self._car.step(action)

    def rollout(self, states, actions):
        raise AssertionError("learning must not run the real plant in a batch")

    def is_valid(self, states):
        return self._car.is_valid(states)


def test_a_plant_of_the_protocol_alone_learns_like_the_built_in_one():
    plant = _ProtocolOnly()
    assert isinstance(plant, rompla.Plant) and not hasattr(plant, "set_noise")
    built_in, task = rompla.make("mountain-car")
    settings = derive_settings(plant, task)
    assert settings.phase2.learning_noise == 0.0  # it cannot be pushed
    assert derive_settings(built_in, task) == replace(
        settings, phase2=replace(settings.phase2, learning_noise=0.1)
    )
    # test time: two episodes, and a GA of one generation (both runs are to be equal, not good)
    mpc = replace(
        settings.phase2.mpc, horizon_ga=replace(settings.phase2.mpc.horizon_ga, max_generations=1)
    )
    short = replace(settings, phase2=replace(settings.phase2, max_episodes=2, mpc=mpc))
    result = learn(plant, task, settings=short, seed=0)
    reference = learn(built_in, task, settings=short, seed=0)
    assert result.summary["phase2_episodes"] == 2
    for key in ("success", "phase1_iterations", "phase2_episodes", "real_interaction_s"):
        assert result.summary[key] == reference.summary[key], key
    # every second of interaction is counted, and nothing else
    assert result.summary["real_interaction_s"] == pytest.approx(plant.steps_taken * plant.dt)
    with pytest.raises(ValueError, match="set_noise"):
        ClosedLoopLearner(
            plant, task, result.controller, config=Phase2Config(learning_noise=0.1), rng=0
        )


def test_learning_noise_is_switched_off_after_each_episode():
    plant, task, controller = _mc_reference_controller()
    own = ProcessNoise(force_std=0.01)
    plant.set_noise(own)
    config = Phase2Config(max_episodes=1, episode_seconds=5.0, learning_noise=0.2)
    during, after = [], []
    act = controller.act

    def watched(state):
        during.append(plant.noise.force_std)
        return act(state)

    controller.act = watched
    learner = ClosedLoopLearner(
        plant, task, controller, config=config, rng=0, callback=lambda *_: after.append(plant.noise)
    )
    learner.run()
    assert len(during) == round(5.0 / plant.dt) and set(during) == {0.2}  # on while learning
    assert after == [own] and plant.noise == own  # ... and the plant's own noise back after


def _replays(plant, record):
    """Whether the plant, noise-free, stepped from the record's start with its actions, goes
    through its states (the record holds the actions the plant got)."""
    states, _ = plant.rollout(record.states[0], record.actions)
    return np.allclose(states[0], record.states, atol=1e-9)


def test_a_dither_is_applied_clipped_and_recorded():
    """Oracle: the noise-free plant replays a dithered record from its actions; the dither
    has the std asked for, stays inside the bounds, and repeats with its seed."""
    plant, task = rompla.make("cartpole-swingup")
    high = float(plant.action_high[0])

    def run(force, rng, dither=3.0):
        return rompla.run_episode(
            _Idle(None, force), plant, task, seconds=2.0, dither=dither, rng=rng
        )

    centred = run(0.0, 0)
    assert _replays(plant, centred)
    assert np.std(centred.actions) == pytest.approx(3.0, rel=0.15)
    assert abs(np.mean(centred.actions)) < 3 * 3.0 / np.sqrt(len(centred.actions))
    np.testing.assert_array_equal(run(0.0, 0).actions, centred.actions)
    assert not np.array_equal(run(0.0, 1).actions, centred.actions)
    pushed = run(high - 1.0, 0)  # near the bound: clipped there, as applied
    assert _replays(plant, pushed)
    assert pushed.actions.max() == high and np.mean(pushed.actions == high) > 0.2
    for bad in (-1.0, np.nan, np.ones(2)):
        with pytest.raises(ValueError, match="dither"):
            run(0.0, 0, dither=bad)


@pytest.mark.parametrize("dither", [False, True])
def test_a_learning_dither_teaches_the_actions_the_plant_got(dither):
    """Oracle: the transitions phase 2 learns replay on the noise-free plant with their
    actions under a learning dither, and do not under the hidden push of the same std."""
    plant, task = rompla.make("cartpole-swingup")
    config = Phase2Config(episode_seconds=2.0, learning_noise=2.0, learning_dither=dither)
    learner = ClosedLoopLearner(
        plant, task, _Idle(LWPRModel.for_task(plant, task)), config=config, rng=0
    )
    learner.episode()
    record = learner.last_record
    np.testing.assert_array_equal(learner.data.actions, record.actions)
    assert _replays(plant, record) is dither
    assert bool(np.std(record.actions) > 1.0) is dither  # the idle controller asks for 0


class _IdleAgainst(_Idle):
    """An idle controller whose goal, in its regulator's model ``x' = x + 0.1 (u - steady)``,
    needs the action ``steady`` to hold."""

    def __init__(self, model, steady, bounds):
        super().__init__(model)
        drift = TrueModel(
            lambda x, u: x + 0.1 * (u - steady),
            state_dim=1,
            action_dim=1,
            dt=0.1,
            periodic=np.zeros(1, bool),
        )
        self.regulator = GoalRegulator(
            drift, np.zeros(1), weights=np.ones(1), action_low=bounds[0], action_high=bounds[1],
            periods=10,
        )  # fmt: skip

    def goal_regulator(self):
        return self.regulator


@pytest.mark.parametrize("steady", [0.0, -1.0, 4.0])
def test_the_learning_noise_is_a_dither_where_the_goal_needs_a_steady_action(steady):
    """Oracle: ``dither_steady`` 0.25 of the cart-pole's 10 N half-range dithers the episode
    (its record replays on the noise-free plant) where the goal needs 4 N, and pushes it
    where it needs 0 or 1 N."""
    plant, task = rompla.make("cartpole-swingup")
    bounds = (plant.action_low, plant.action_high)
    controller = _IdleAgainst(LWPRModel.for_task(plant, task), steady, bounds)
    assert controller.regulator.steady_fraction_ == pytest.approx(abs(steady) / 10)
    config = Phase2Config(episode_seconds=1.0, learning_noise=2.0, dither_steady=0.25)
    learner = ClosedLoopLearner(plant, task, controller, config=config, rng=0)
    summary = learner.episode()
    dithered = abs(steady) >= 2.5
    assert summary.dithered is dithered
    assert _replays(plant, learner.last_record) is dithered
    with pytest.raises(ValueError, match="dither_steady"):
        Phase2Config(dither_steady=-0.1)


def test_a_model_plant_steps_as_its_model_does_with_the_plants_noise():
    car = rompla.MountainCarPlant(noise=ProcessNoise(force_std=0.1), rng=5)
    dream = ModelPlant(
        TrueModel.of_plant(rompla.MountainCarPlant()), car, noise=ProcessNoise(0.1), rng=5
    )
    assert dream.state_names == car.state_names and dream.dt == car.dt
    start = np.array([-0.5, 0.0])
    car.reset(start), dream.reset(start)
    # within the bounds, pushed: the true model's own input clipping never bites
    for action in np.random.default_rng(0).uniform(-0.5, 0.5, (50, 1)):
        np.testing.assert_array_equal(dream.step(action)[0], car.step(action)[0])
    with pytest.raises(ValueError, match="the plant has 4 and 1"):
        ModelPlant(TrueModel.of_plant(car), rompla.make("cartpole-swingup")[0])
    slow = rompla.MountainCarPlant()
    slow.dt = 2.0
    with pytest.raises(ValueError, match="dt"):
        ModelPlant(TrueModel.of_plant(car), slow)


def test_imagined_episodes_are_the_controllers_episodes_in_the_model(mountain_car_learned):
    plant, task = rompla.make("mountain-car")
    controller = load_controller(mountain_car_learned)
    config = Phase2Config(episode_seconds=200.0, until_decided=True, imagined_episodes=1)
    learner = ClosedLoopLearner(plant, task, controller, config=config, rng=0)
    seen = controller.model.n_samples_seen
    # a model that learned the car reaches the flag in its dreams as the car does for real
    real = rompla.run_episode(controller, plant, task, seconds=200.0, until_decided=True)
    dreams = learner.imagine(2)
    assert real.success and (dreams.successes, dreams.episodes) == (2, 2)
    assert controller.model.n_samples_seen == seen and not learner.history  # nothing learned
    # a car without a motor never leaves the valley, whatever the controller does
    stalled = rompla.MountainCarPlant(rompla.MountainCarParams(power=0.0))
    controller.model = TrueModel.of_plant(stalled)
    learner.config = replace(config, episode_seconds=20.0)
    dreams = learner.imagine(1)
    assert (dreams.successes, dreams.episodes, dreams.widest_spread) == (0, 1, None)


@pytest.mark.parametrize("verify_frozen", [False, True])
def test_the_imagined_episodes_judge_the_model_that_would_stop(car_phase2, verify_frozen):
    """After a success the model in the dreams is the one learning would end with: the one
    that learned the success, or with verify_frozen (a stop holds its episode back) the
    one it ran."""
    learner = car_phase2(imagined_episodes=1, verify_frozen=verify_frozen)
    controller = learner.controller
    before = controller.model.n_samples_seen
    dreamt_with = []
    imagine = learner.imagine

    def counted(n, **kw):
        dreamt_with.append(controller.model.n_samples_seen)
        return imagine(n, **kw)

    learner.imagine = counted
    summary = learner.episode()
    assert summary.success and summary.imagined_success == 1.0 and learner.solved
    after = controller.model.n_samples_seen
    assert dreamt_with == [after]
    assert (after == before) is verify_frozen  # a frozen stop learned nothing from it


def test_the_stop_rule_waits_for_the_imagined_episodes():
    plant, task, controller = _mc_reference_controller()
    config = Phase2Config(stable_episodes=2, imagined_episodes=4, imagined_success=0.75)
    learner = ClosedLoopLearner(plant, task, controller, config=config)
    from rompla.phases.closed_loop import EpisodeSummary

    def episode(i, imagined):
        return EpisodeSummary(
            i, True, True, True, True, 0.1, 1, 1.0, 0.0, 0.0, 1,
            imagined_success=imagined,
            imagined_run=0 if imagined is None else 4,
            imagined_wins=0 if imagined is None else round(4 * imagined),
        )  # fmt: skip

    learner.history = [episode(1, None), episode(2, None)]
    assert not learner.solved  # stable in reality, not yet judged in the model
    learner.history[-1] = episode(2, 0.5)
    assert not learner.solved
    learner.history[-1] = episode(2, 0.75)
    assert learner.solved


# -- starts drawn from a box -----------------------------------------------------------------
def _box_learner(seed, *, model=None, **config):
    """Phase 2 on the mountain car (default its true model) from starts drawn in a box, stopped
    by real episodes alone unless ``config`` asks for imagined ones."""
    plant, task = rompla.make("mountain-car")
    boxed = task.with_start_box([-0.9, -0.02], [-0.2, 0.02])
    settings = derive_settings(plant, boxed)
    controller = Controller.for_plant(
        model, plant, boxed, config=settings.phase2.mpc, rng=seed, replan=settings.phase2.replan
    )
    config = replace(settings.phase2, **{"replay_passes": 0, "imagined_episodes": 0, **config})
    firsts = []

    def callback(learner, summary, record):
        firsts.append(record.states[0])

    learner = ClosedLoopLearner(
        plant, boxed, controller, config=config, rng=seed, callback=callback
    )
    return learner, boxed, firsts


def test_phase2_practises_from_starts_drawn_in_the_box():
    # MSEs never "stable": with a start box the stop rule does not ask for it
    learner, boxed, firsts = _box_learner(0, max_episodes=5, stable_episodes=2, mse_rtol=1e-12)
    learner.run()
    assert learner.solved and len(learner.history) == 2
    assert all(e.success for e in learner.history)
    starts = np.array(firsts)
    assert np.all((starts >= boxed.start_low) & (starts <= boxed.start_high))
    assert not np.allclose(starts[0], starts[1])
    assert all(e.start_kind in ("reference", "regulate", "plan") for e in learner.history)
    # the same seed draws the same starts
    again, _, firsts_again = _box_learner(0, max_episodes=2, stable_episodes=2, mse_rtol=1e-12)
    again.run()
    np.testing.assert_array_equal(np.array(firsts_again), starts)


def test_a_box_stop_rule_wants_successes_that_never_diverged():
    learner, _, _ = _box_learner(0, stable_episodes=2)
    base = dict(reached_goal=True, balanced=True, valid=True, steps=1, real_interaction_s=1.0)
    more = dict(wall_s=0.0, act_ms=0.0, model_rfs=1, tracking_mse=0.1)

    def episode(i, diverged):
        return EpisodeSummary(i, True, diverged=diverged, **base, **more)

    learner.history = [episode(1, False), episode(2, True)]
    assert not learner.solved  # the second success diverged on the way
    learner.history.append(episode(3, False))
    assert not learner.solved
    learner.history.append(episode(4, False))
    assert learner.solved
    # a task without a box asks for a stable MSE, diverged or not
    plant, task, controller = _mc_reference_controller()
    single = ClosedLoopLearner(plant, task, controller, config=Phase2Config(stable_episodes=2))
    single.history = [episode(1, False), episode(2, True)]
    assert single.solved


def test_a_boxed_phase2_checkpoint_keeps_its_library(tmp_path):
    model = _mc_reference_controller()[2].model  # a learned model: checkpoints hold one
    learner, boxed, _ = _box_learner(1, model=model, max_episodes=2, stable_episodes=5)
    learner.controller.replan = replace(learner.controller.replan, regulate_periods=0)
    learner.checkpoint_dir = tmp_path
    learner.run()
    assert len(learner.controller.library) >= 2  # planned from the drawn starts
    plant, _ = rompla.make("mountain-car")
    resumed = ClosedLoopLearner.resume(tmp_path, plant, boxed, config=learner.config)
    assert len(resumed.controller.library) == len(learner.controller.library)
    for a, b in zip(resumed.controller.library, learner.controller.library, strict=True):
        np.testing.assert_array_equal(a.states, b.states)
