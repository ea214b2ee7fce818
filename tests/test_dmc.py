"""dm_control suite tasks as plants: the adapter against the suite's own stepping and reward."""

from __future__ import annotations

import json
from dataclasses import replace
from typing import ClassVar

import numpy as np
import pytest

from rompla import make
from rompla.control.controller import Controller
from rompla.learning.model import TrueModel
from rompla.phases.closed_loop import ClosedLoopLearner
from rompla.phases.episodes import draw_start, evaluate
from rompla.phases.kipla import KiPLA
from rompla.phases.pipeline import new_model
from rompla.phases.settings import derive_settings
from rompla.plants.dmc import (
    DmControlPlant,
    load_environment,
    load_suite_task,
    make_suite,
    suite_score,
)
from rompla.utils import wrap_angles


@pytest.fixture(scope="module")
def cartpole() -> tuple:
    return make("dmc:cartpole-swingup")


def _env_at(state: np.ndarray, seed: int = 3):
    """A fresh suite environment put into ``state`` (slider, hinge, their velocities)."""
    env = load_environment("cartpole", "swingup", seed=seed)
    env.reset()
    with env.physics.reset_context():
        env.physics.data.qpos[:] = state[:2]
        env.physics.data.qvel[:] = state[2:]
    return env


def test_state_round_trips_through_the_environments_physics(cartpole) -> None:
    plant, _ = cartpole
    state = np.array([0.4, -2.5, 0.3, -1.2])
    assert np.array_equal(plant.reset(state), state)
    np.testing.assert_array_equal(plant.state, state)
    # The plant steps the environment's own simulator: one state, not a copy.
    np.testing.assert_array_equal(plant.env.physics.data.qpos, state[:2])
    np.testing.assert_array_equal(plant.env.physics.data.qvel, state[2:])
    np.testing.assert_array_equal(plant.state_of(plant.env.physics), state)


def test_bounds_and_period_come_from_the_environment(cartpole) -> None:
    plant, _ = cartpole
    spec = plant.env.action_spec()
    np.testing.assert_array_equal(plant.action_low, spec.minimum)
    np.testing.assert_array_equal(plant.action_high, spec.maximum)
    assert plant.dt == pytest.approx(plant.env.control_timestep())
    assert plant.state_names == ("slider", "hinge_1", "slider_dot", "hinge_1_dot")
    np.testing.assert_array_equal(plant.periodic, [False, True, False, False])
    np.testing.assert_array_equal(plant.state_high[:1], plant.env.physics.model.jnt_range[0, 1:])


def test_step_and_rollout_match_the_suites_own_step(cartpole) -> None:
    plant, _ = cartpole
    start = np.array([0.3, 2.0, -0.5, 1.0])
    actions = np.linspace(0.9, -0.9, 12)[:, None]
    env = _env_at(start)
    plant.reset(start)
    for action in actions:
        state, valid = plant.step(action)
        env.step(action)
        np.testing.assert_allclose(state, plant.state_of(env.physics), rtol=0, atol=1e-12)
        assert valid
    trajectory, valid = plant.rollout(start, actions)
    np.testing.assert_allclose(trajectory[0, -1], state, rtol=0, atol=1e-12)
    assert valid.all()


def test_actions_are_clipped_to_the_action_spec(cartpole) -> None:
    plant, _ = cartpole
    start = np.array([0.0, 3.0, 0.0, 0.0])
    plant.reset(start)
    beyond, _ = plant.step(np.array([7.0]))
    plant.reset(start)
    at_bound, _ = plant.step(plant.action_high)
    np.testing.assert_array_equal(beyond, at_bound)
    with pytest.raises(ValueError, match="action"):
        plant.step(np.array([np.nan]))


def test_start_is_the_environments_initial_state(cartpole) -> None:
    _, task = cartpole
    # The suite hangs the pole at pi + 0.01 N(0, 1) with the cart at 0.01 N(0, 1).
    assert abs(abs(task.start[1]) - np.pi) < 0.05
    assert abs(task.start[0]) < 0.05 and np.all(np.abs(task.start[2:]) < 0.05)
    again = DmControlPlant("cartpole", "swingup", seed=0).initial_state()
    np.testing.assert_array_equal(again, task.start)
    assert not np.array_equal(DmControlPlant("cartpole", "swingup", seed=1).initial_state(), again)


def test_bad_names_raise_clear_errors() -> None:
    with pytest.raises(ValueError, match="no task"):
        make("dmc:cartpole-fly")
    with pytest.raises(ValueError, match="dmc:<domain>-<task>"):
        make_suite("dmc:cartpole")
    with pytest.raises(ValueError, match="knows no goal"):
        make("dmc:cartpole-balance")


def test_suite_score_sums_the_suites_reward_over_its_episodes(cartpole) -> None:
    plant, _ = cartpole

    class Push:
        """Pushes right: a controller with no state of its own."""

        def reset(self, state: np.ndarray) -> None:
            assert state.shape == (4,)

        def act(self, state: np.ndarray) -> np.ndarray:
            assert state.shape == (4,)
            return np.array([0.5])

    score = suite_score(Push(), plant, episodes=2, seed=5)
    assert score["episode_steps"] == [1000, 1000]
    for i, got in enumerate(score["returns"]):
        env = load_environment("cartpole", "swingup", seed=5 + i)
        step, total = env.reset(), 0.0
        while not step.last():
            step = env.step([0.5])
            total += step.reward
        assert got == pytest.approx(total, rel=1e-12)
    assert score["mean_return"] == pytest.approx(np.mean(score["returns"]))


def test_kipla_plans_through_the_plant_what_the_suites_simulator_then_does() -> None:
    """One KiPLA iteration on the suite's swing-up with the plant's own dynamics as the model:
    the plan, over a second of Blind-RRT's branches, executes exactly as planned, and its
    actions do the same in a fresh environment of the suite.  (Learning it from scratch is the
    pipeline's, measured by ``rompla learn dmc:cartpole-swingup``: its 40 iterations are too
    slow for the suite.)"""
    plant, task = make("dmc:cartpole-swingup")
    config = derive_settings(plant, task).kipla
    config = replace(config, max_iterations=1, plans_per_iteration=1)
    kipla = KiPLA(plant, task, TrueModel.of_plant(plant), config=config, rng=0)
    kipla.run()
    (record,) = kipla.history
    execution = kipla.last_execution
    assert record.executed_steps == record.plan_steps > 100 and execution.valid
    np.testing.assert_allclose(
        task.difference(kipla.last_plan.states[-1], execution.states[-1]), 0.0, atol=1e-9
    )
    # The plant is judged on the suite's own simulator: replay the actions in a fresh one.
    env = _env_at(task.start)
    for action in execution.actions:
        env.step(action)
    final = plant.wrap(plant.state_of(env.physics))
    np.testing.assert_allclose(task.difference(final, execution.states[-1]), 0.0, atol=1e-9)


def _suite_draw(seed: int) -> np.ndarray:
    """The initial state a fresh suite environment seeded ``seed`` draws (the oracle)."""
    env = load_environment("cartpole", "swingup", seed=seed)
    env.reset()
    return np.concatenate([env.physics.data.qpos, env.physics.data.qvel])


def test_a_suite_task_starts_in_the_suites_own_draw(cartpole) -> None:
    plant, task = cartpole
    assert task.plant_start and not task.has_start_box
    for seed in (0, 7):
        drawn = plant.reset(None, seed=seed)
        np.testing.assert_allclose(drawn, wrap_angles(_suite_draw(seed), plant.periodic), atol=0)
        np.testing.assert_array_equal(plant.state, drawn)
    rng = np.random.default_rng(3)
    first = draw_start(task, plant, 3)
    np.testing.assert_array_equal(first, plant.reset(None, seed=int(rng.integers(2**31))))
    np.testing.assert_array_equal(draw_start(task, plant, 3), first)  # reproducible
    assert not np.array_equal(draw_start(task, plant, 4), first)
    # a start box replaces the plant's draw, and the two together are refused
    boxed = task.with_start_box(task.start - 0.1, task.start + 0.1)
    assert not boxed.plant_start
    with pytest.raises(ValueError, match="plant_start"):
        replace(boxed, plant_start=True)
    assert type(task).from_dict(task.to_dict()).plant_start


class _Recorder:
    """A controller that pushes nothing and records the states it is reset in (its copies
    too: the record is the class's)."""

    starts: ClassVar[list[np.ndarray]] = []

    def reset(self, state: np.ndarray) -> None:
        self.starts.append(np.array(state))

    def act(self, state: np.ndarray) -> np.ndarray:
        return np.zeros(1)


def test_evaluate_and_phase2_draw_starts_as_the_suite_does(cartpole) -> None:
    plant, task = cartpole
    recorder = _Recorder()
    recorder.starts.clear()
    evaluate(recorder, lambda seed: plant, task, episodes=3, seconds=0.05, rng=5)
    seeds = np.random.default_rng(5).integers(2**31, size=(3, 3))  # plant, start, controller
    assert len(recorder.starts) == 3
    for got, (_, start_seed, _) in zip(recorder.starts, seeds, strict=True):
        expected = _suite_draw(int(np.random.default_rng(start_seed).integers(2**31)))
        np.testing.assert_allclose(got, wrap_angles(expected, plant.periodic), atol=0)
    # phase 2 practises from the suite's draws, not from the one start phase 1 planned from
    controller = Controller.for_plant(new_model(plant, task), plant, task, rng=0)
    config = replace(derive_settings(plant, task).phase2, episode_seconds=0.05, replay_passes=0)
    learner = ClosedLoopLearner(plant, task, controller, config=config, rng=1)
    firsts = [learner.episode() and learner.last_record.states[0] for _ in range(2)]
    rng = np.random.default_rng(1)
    for got in firsts:
        rng.integers(2**31)  # the noise's seed
        expected = _suite_draw(int(rng.integers(2**31)))
        np.testing.assert_allclose(got, wrap_angles(expected, plant.periodic), atol=0)
    assert not np.allclose(firsts[0], task.start)


GOAL_FILE = """
horizon = 5.0
goal = {slider = 0.0, hinge_1 = 0.0, slider_dot = 0.0, hinge_1_dot = 0.0}
tolerance = {slider = 0.25, hinge_1 = 0.1, slider_dot = 0.5, hinge_1_dot = 0.5}
sample_low = {slider = -1.8, hinge_1 = -3.14159, slider_dot = -4.0, hinge_1_dot = -8.0}
sample_high = {slider = 1.8, hinge_1 = 3.14159, slider_dot = 4.0, hinge_1_dot = 8.0}
[settings]
kipla = {max_iterations = 7}
"""


def test_a_task_file_gives_any_suite_task_its_goal(tmp_path) -> None:
    path = tmp_path / "goal.toml"
    path.write_text(GOAL_FILE)
    plant, task, settings = load_suite_task("dmc:cartpole-balance", path, seed=3)
    assert isinstance(plant, DmControlPlant) and task.name == "dmc:cartpole-balance"
    assert (
        task.state_names == plant.state_names == ("slider", "hinge_1", "slider_dot", "hinge_1_dot")
    )
    np.testing.assert_array_equal(task.tolerance, [0.25, 0.1, 0.5, 0.5])
    assert task.horizon == 5.0 and settings == {"kipla": {"max_iterations": 7}}
    # it starts where the suite's own draw puts it, and its episodes start in that draw
    np.testing.assert_array_equal(
        task.start, DmControlPlant("cartpole", "balance", seed=3).initial_state()
    )
    assert task.plant_start and task.periodic.tolist() == [False, True, False, False]
    # the suite gives the start and the name: a file that sets them is refused
    for extra in ("start = [0.0, 0.0, 0.0, 0.0]\n", 'name = "mine"\n'):
        path.write_text(extra + GOAL_FILE)
        with pytest.raises(ValueError, match="must not set them"):
            load_suite_task("dmc:cartpole-balance", path)
    path.write_text(GOAL_FILE.replace("horizon = 5.0", ""))
    with pytest.raises(ValueError, match=r"missing field.*horizon"):
        load_suite_task("dmc:cartpole-balance", path)


@pytest.mark.parametrize("name", ["dmc:acrobot-swingup", "dmc:cartpole-two_poles"])
def test_built_in_suite_goals_are_where_the_suites_reward_peaks(name) -> None:
    """The oracle is the suite's own reward: the most it gives, at the goal, and little at the
    start."""
    plant, task = make(name)
    env = load_environment(plant.domain, plant.task_name, seed=0)
    env.reset()

    def reward(state: np.ndarray) -> float:
        plant.reset(state)
        physics = env.physics
        physics.data.qpos[:] = plant.data.qpos
        physics.data.qvel[:] = plant.data.qvel
        physics.forward()
        return float(env.task.get_reward(physics))

    assert reward(task.goal) == pytest.approx(1.0, abs=1e-6)
    assert reward(task.start) < 0.5
    corner = task.goal + task.tolerance * np.where(plant.periodic, 1.0, 0.0)
    assert reward(corner) > 0.2  # the goal box is near the peak, not elsewhere


def test_an_unknown_suite_goal_tells_the_cli_user_what_to_write(tmp_path, capsys) -> None:
    from rompla.cli import main

    assert main(["learn", "dmc:cartpole-balance", "--out", str(tmp_path / "run")]) == 2
    err = capsys.readouterr().err
    assert "--task goal.toml" in err and "goal = {slider = ..., hinge_1 = ..." in err
    assert "horizon" in err and "dmc:acrobot-swingup" in err  # what it does know


def test_the_cli_learns_a_suite_task_with_the_goal_of_its_file(tmp_path) -> None:
    from rompla.cli import main

    path = tmp_path / "goal.toml"
    path.write_text(GOAL_FILE)
    out = tmp_path / "run"
    args = ["learn", "dmc:cartpole-balance", "--task", str(path), "--out", str(out)]
    status = main([*args, "--phase", "1", "--max-iterations", "1", "--quiet"])
    assert status in (0, 3)
    settings = json.loads((out / "settings.json").read_text())
    assert settings["kipla"]["max_iterations"] == 1  # the command line over the file's 7
