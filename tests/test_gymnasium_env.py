"""GymnasiumPlant against the environments' own simulators and documented equations."""

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

import rompla  # noqa: E402
from rompla import KiPLAConfig, Plant, ProcessNoise, Task, learn_phase1  # noqa: E402
from rompla.phases.episodes import draw_start, run_episode  # noqa: E402
from rompla.phases.kipla import execute_open_loop  # noqa: E402
from rompla.phases.settings import Settings  # noqa: E402
from rompla.plants.gymnasium_env import GymnasiumPlant  # noqa: E402
from rompla.plants.mountain_car import MountainCarPlant  # noqa: E402

PENDULUM = {"g": 10.0, "m": 1.0, "l": 1.0, "dt": 0.05, "max_speed": 8.0}  # gymnasium's docs
# Pendulum keeps its state in float64, but the plant hands it float32 actions (the Box's dtype)
# and NumPy then computes the torque term 3u/(ml^2) in float32: u and 3u are each rounded by up
# to 6 * 2**-24 = 3.6e-7, which dt = 0.05 turns into < 4e-8 in theta_dot and less in theta.
PENDULUM_ATOL = 1e-7


def pendulum_step(state, u):
    """Pendulum-v1's documented update, angle wrapped into [-pi, pi)."""
    g, m, length, dt = PENDULUM["g"], PENDULUM["m"], PENDULUM["l"], PENDULUM["dt"]
    th, thdot = state
    thdot = thdot + (3 * g / (2 * length) * np.sin(th) + 3.0 / (m * length**2) * u) * dt
    thdot = np.clip(thdot, -PENDULUM["max_speed"], PENDULUM["max_speed"])
    th = th + thdot * dt
    return np.array([(th + np.pi) % (2 * np.pi) - np.pi, thdot])


@pytest.fixture
def inverted():
    return GymnasiumPlant("InvertedPendulum-v5")


@pytest.fixture
def pendulum():
    return GymnasiumPlant("Pendulum-v1", periodic=[True, False])


# -- MuJoCo envs ---------------------------------------------------------------------------------
def test_mujoco_env_shares_its_simulator(inverted):
    assert isinstance(inverted, Plant) and inverted.state_source == "mujoco"
    assert inverted.state_names == ("slider", "hinge", "slider_dot", "hinge_dot")
    state = np.array([0.1, -0.05, 0.2, -0.3])
    np.testing.assert_array_equal(inverted.reset(state), state)
    np.testing.assert_array_equal(inverted.state, state)
    data = inverted.env.unwrapped.data
    assert data.joint("slider").qpos[0] == 0.1 and data.joint("hinge").qpos[0] == -0.05
    assert data.joint("slider").qvel[0] == 0.2 and data.joint("hinge").qvel[0] == -0.3


def test_mujoco_limits_and_period_are_the_envs(inverted):
    space = inverted.env.action_space
    np.testing.assert_array_equal(inverted.action_low, space.low)
    np.testing.assert_array_equal(inverted.action_high, space.high)
    assert inverted.dt == inverted.env.unwrapped.dt
    hinge = inverted.env.unwrapped.model.joint("hinge")
    np.testing.assert_array_equal([inverted.state_low[1], inverted.state_high[1]], hinge.range)


def test_mujoco_step_equals_the_envs_own_step(inverted, rng):
    env = inverted.env.unwrapped
    for _ in range(5):
        start = np.array([*rng.uniform(-0.1, 0.1, 2), *rng.uniform(-0.5, 0.5, 2)])
        action = rng.uniform(-3, 3, 1)
        inverted.reset(start)
        mine, valid = inverted.step(action)
        inverted.reset(start)
        env.step(action)
        assert valid
        np.testing.assert_allclose(mine, env.state_vector(), rtol=0, atol=1e-12)


def test_mujoco_rollout_equals_stepping(inverted, rng):
    starts = rng.uniform(-0.1, 0.1, (3, 4))
    actions = rng.uniform(-3, 3, (3, 15, 1))
    batched, valid = inverted.rollout(starts, actions)
    assert valid.shape == (3, 16)
    for start, seq, rolled in zip(starts, actions, batched):
        inverted.reset(start)
        stepped = [inverted.state] + [inverted.step(a)[0] for a in seq]
        np.testing.assert_allclose(rolled, stepped, rtol=0, atol=1e-12)


def test_mujoco_reset_draws_the_envs_own_start():
    plant = GymnasiumPlant("InvertedPendulum-v5")
    fresh = gymnasium.make("InvertedPendulum-v5").unwrapped
    fresh.reset(seed=5)
    np.testing.assert_array_equal(plant.reset(seed=5), fresh.state_vector())


def _inverted_pendulum_task(plant, start, **options):
    """The README's task for InvertedPendulum-v5: upright, the cart at the centre."""
    high = np.array([1.0, 0.5, 2.0, 5.0])
    return Task(
        name="inverted-pendulum",
        state_names=plant.state_names,
        start=start,
        goal=np.zeros(4),
        tolerance=[0.2, 0.05, 0.5, 0.5],
        weights=1.0 / high,
        sample_low=-high,
        sample_high=high,
        periodic=plant.periodic,
        horizon=2.0,
        **options,
    )


def test_a_plant_start_task_starts_episodes_in_the_envs_own_draw():
    plant = GymnasiumPlant("InvertedPendulum-v5")
    task = _inverted_pendulum_task(plant, plant.reset(seed=0), plant_start=True)
    fresh = gymnasium.make("InvertedPendulum-v5").unwrapped
    fresh.reset(seed=int(np.random.default_rng(2).integers(2**31)))
    np.testing.assert_array_equal(draw_start(task, plant, 2), fresh.state_vector())
    assert not np.array_equal(draw_start(task, plant, 3), fresh.state_vector())


def test_action_space_must_be_the_ctrlrange():
    env = gymnasium.make("InvertedPendulum-v5")
    env.unwrapped.action_space = gymnasium.spaces.Box(-1.0, 1.0, (1,), np.float32)
    with pytest.raises(ValueError, match="ctrlrange"):
        GymnasiumPlant(env)


def test_free_joints_need_observation_mode():
    with pytest.raises(ValueError, match="state='observation'"):
        GymnasiumPlant("Ant-v5")


# -- simulator state (classic control) -----------------------------------------------------------
def test_pendulum_state_round_trip_wraps_the_angle(pendulum):
    assert pendulum.state_source == "env.state" and pendulum.dt == PENDULUM["dt"]
    state = pendulum.reset([4.0, 1.0])
    np.testing.assert_allclose(state, [4.0 - 2 * np.pi, 1.0], rtol=0, atol=1e-15)
    np.testing.assert_array_equal(pendulum.state, state)
    np.testing.assert_array_equal(pendulum.env.unwrapped.state, state)
    np.testing.assert_array_equal(pendulum.state_low, [-np.pi, -np.inf])


def test_pendulum_step_follows_its_documented_equations(pendulum, rng):
    for _ in range(10):
        start = np.array([rng.uniform(-3.0, 3.0), rng.uniform(-6.0, 6.0)])
        u = rng.uniform(-2, 2)
        pendulum.reset(start)
        state, valid = pendulum.step([u])
        assert valid
        np.testing.assert_allclose(state, pendulum_step(start, u), rtol=0, atol=PENDULUM_ATOL)


def test_actions_beyond_the_box_are_clipped(pendulum):
    start = np.array([0.5, -1.0])
    pendulum.reset(start)
    clipped, _ = pendulum.step([7.0])
    np.testing.assert_allclose(clipped, pendulum_step(start, 2.0), rtol=0, atol=PENDULUM_ATOL)


@pytest.mark.parametrize("action", [[1.0, 0.0], [[1.0]], [np.nan]])
def test_bad_actions_raise(pendulum, action):
    with pytest.raises(ValueError, match="action"):
        pendulum.step(action)


def test_rollout_equals_stepping_and_keeps_the_state(pendulum, rng):
    pendulum.reset([1.0, 0.5])
    starts = np.column_stack([rng.uniform(-3, 3, 4), rng.uniform(-2, 2, 4)])
    actions = rng.uniform(-2, 2, (20, 1))
    batched, valid = pendulum.rollout(starts, actions)
    np.testing.assert_array_equal(pendulum.state, [1.0, 0.5])
    assert valid.all()
    for start, rolled in zip(starts, batched):
        pendulum.reset(start)
        np.testing.assert_array_equal(rolled, [start] + [pendulum.step(a)[0] for a in actions])


def test_termination_ends_the_run_and_later_steps_are_invalid():
    plant = GymnasiumPlant("MountainCarContinuous-v0", dt=1.0)
    reference = MountainCarPlant()
    start = np.array([0.44, 0.05])  # one full-throttle step from the goal at 0.45
    plant.reset(start)
    state, valid = plant.step([1.0])
    # MountainCarContinuous stores its state in float32.
    np.testing.assert_allclose(state, reference.transition(start, np.array([1.0])), atol=1e-6)
    assert valid and plant.ended  # the terminating transition is real
    assert not plant.step([0.0])[1]
    plant.reset([-0.5, 0.0])
    assert not plant.ended and plant.step([0.0])[1]
    _, alive = plant.rollout(start, np.ones((3, 1)))
    np.testing.assert_array_equal(alive, [[True, True, False, False]])


def test_an_env_that_terminates_at_its_goal_reaches_it():
    """An open-loop execution and an episode stop at the termination, valid and in the goal."""
    plant = GymnasiumPlant("MountainCarContinuous-v0", dt=1.0)
    _, task = rompla.make("mountain-car")  # goal: position in [0.45, 0.6]
    start = np.array([0.40, 0.04])
    execution = execute_open_loop(plant, start, np.ones((10, 1)))
    assert execution.valid and execution.n_steps < 10
    assert task.is_goal(execution.states[-1]) and not task.is_goal(execution.states[-2])

    class FullThrottle:
        def act(self, state):
            return np.ones(1)

    record = run_episode(FullThrottle(), plant, task, seconds=10.0, start=start)
    assert record.reached_goal and record.valid and record.success
    assert len(record.actions) == execution.n_steps


def test_missing_dt_is_asked_for():
    with pytest.raises(ValueError, match="dt="):
        GymnasiumPlant("MountainCarContinuous-v0")


def test_discrete_actions_are_refused():
    with pytest.raises(ValueError, match="Box"):
        GymnasiumPlant("CartPole-v1")


def test_wrappers_that_change_actions_are_refused():
    env = gymnasium.wrappers.RescaleAction(
        gymnasium.make("Pendulum-v1"), np.float32(-1), np.float32(1)
    )
    with pytest.raises(ValueError, match="wrapper"):
        GymnasiumPlant(env)


def test_periodic_needs_one_flag_per_state():
    with pytest.raises(ValueError, match="periodic"):
        GymnasiumPlant("Pendulum-v1", periodic=[True])


def test_plant_outlives_the_time_limit(pendulum):
    limit = pendulum.env.spec.max_episode_steps
    for _ in range(limit + 10):
        _, valid = pendulum.step([0.0])
    assert valid


# -- observation mode ----------------------------------------------------------------------------
def test_observation_mode_starts_and_steps_like_the_env():
    plant = GymnasiumPlant("Pendulum-v1", state="observation")
    env = gymnasium.make("Pendulum-v1")
    space = env.observation_space
    np.testing.assert_array_equal(plant.state_low, space.low)
    np.testing.assert_array_equal(plant.state_high, space.high)
    observation, _ = env.reset(seed=3)
    np.testing.assert_array_equal(plant.reset(seed=3), observation)
    for u in (0.5, -1.25, 2.0):
        observation, *_ = env.step(np.array([u], np.float32))
        np.testing.assert_array_equal(plant.step([u])[0], observation)


def test_observation_mode_cannot_be_put_into_a_state():
    plant = GymnasiumPlant("Pendulum-v1", state="observation")
    start = plant.reset()
    with pytest.raises(ValueError, match="cannot be put into a given state"):
        plant.reset(start)
    with pytest.raises(ValueError, match="cannot roll out"):
        plant.rollout(start, np.zeros((3, 1)))
    with pytest.raises(ValueError, match="cannot take state noise"):
        plant.set_noise(ProcessNoise(state_std=0.1))


# -- noise and determinism -----------------------------------------------------------------------
def test_same_seed_same_start_and_trajectory(rng):
    noise = ProcessNoise(force_std=0.3, state_std=0.01)
    actions = rng.uniform(-2, 2, (25, 1))
    runs = []
    for _ in range(2):
        plant = GymnasiumPlant("Pendulum-v1", periodic=[True, False], noise=noise)
        runs.append([plant.reset(seed=11)] + [plant.step(a)[0] for a in actions])
    np.testing.assert_array_equal(runs[0], runs[1])
    fresh = gymnasium.make("Pendulum-v1").unwrapped
    fresh.reset(seed=11)
    np.testing.assert_array_equal(runs[0][0], fresh.state)
    other = GymnasiumPlant("Pendulum-v1", periodic=[True, False], noise=noise)
    assert not np.array_equal(other.reset(seed=12), runs[0][0])


def test_force_noise_is_added_to_the_action():
    sigma, seed = 0.3, 99
    noisy = GymnasiumPlant("Pendulum-v1", noise=ProcessNoise(force_std=sigma), rng=seed)
    clean = GymnasiumPlant("Pendulum-v1")
    draws = np.random.default_rng(seed).normal(0.0, sigma, 20)
    noisy.reset([0.3, 0.0])
    clean.reset([0.3, 0.0])
    for push in draws:
        a, _ = noisy.step([0.5])
        b, _ = clean.step([0.5 + push])  # inside the Box, so neither plant clips
        np.testing.assert_array_equal(a, b)


def test_mujoco_force_noise_is_seeded():
    noise = ProcessNoise(force_std=0.5)
    runs = []
    for _ in range(2):
        plant = GymnasiumPlant("InvertedPendulum-v5", noise=noise, rng=4)
        plant.reset(np.zeros(4))
        runs.append([plant.step([0.0])[0] for _ in range(10)])
    np.testing.assert_array_equal(runs[0], runs[1])
    assert np.any(np.asarray(runs[0]) != 0.0)


def test_kipla_learns_the_inverted_pendulum_from_scratch():
    # The README's example: the pole, tilted 0.15 rad, brought upright and the cart stopped.
    plant = GymnasiumPlant("InvertedPendulum-v5")
    task = _inverted_pendulum_task(plant, [0.0, 0.15, 0.0, 0.0])
    settings = Settings(kipla=KiPLAConfig(max_iterations=40))  # LWPR's own defaults
    kipla = learn_phase1(plant, task, settings=settings, seed=0)
    assert kipla.solved
    # Replayed on a fresh environment's own simulator, the learned actions reach the goal.
    env = gymnasium.make("InvertedPendulum-v5").unwrapped
    env.reset(seed=0)
    env.set_state(np.array(task.start[:2]), np.array(task.start[2:]))
    for action in kipla.last_execution.actions:
        env.do_simulation(action, env.frame_skip)
    assert task.is_goal(np.concatenate([env.data.qpos, env.data.qvel]))
