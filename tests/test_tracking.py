"""Feedback around a plan: the linearisation, the Riccati gains, and tracking a chaotic system."""

import mujoco
import numpy as np
import pytest
import scipy.linalg

import rompla
from rompla.control.tracking import (
    GoalRegulator,
    PlanTracker,
    TrackingConfig,
    linearise,
    lqr_gains,
)
from rompla.learning.model import TrueModel
from rompla.phases.kipla import KiPLAConfig, execute_open_loop, execute_tracked
from rompla.plants.base import ProcessNoise
from rompla.plants.builder import cart_double_pole_mjcf, two_link_mjcf

A = np.array([[1.0, 0.1, 0.0], [0.0, 1.0, 0.1], [0.05, 0.0, 0.98]])
B = np.array([[0.0, 0.5], [0.1, 0.0], [1.0, 0.2]])


def _linear_model(periodic=(False, False, False)):
    return TrueModel(
        lambda x, u: x @ A.T + u @ B.T, state_dim=3, action_dim=2, dt=0.1, periodic=periodic
    )


def test_linearise_recovers_a_linear_model_and_wraps_angles():
    rng = np.random.default_rng(0)
    states, actions = rng.normal(size=(7, 3)), rng.normal(size=(7, 2))
    a, b = linearise(
        _linear_model(), states, actions, state_step=np.full(3, 1e-3), action_step=np.full(2, 1e-3)
    )
    np.testing.assert_allclose(a, np.broadcast_to(A, (7, 3, 3)), atol=1e-9)
    np.testing.assert_allclose(b, np.broadcast_to(B, (7, 3, 2)), atol=1e-9)
    # an angle next to its wrap point: the difference across +-pi is the small one
    near_wrap = np.array([[np.pi - 1e-4, 0.0, 0.0]])
    a, _ = linearise(
        _linear_model((True, False, False)),
        near_wrap,
        np.zeros((1, 2)),
        state_step=np.full(3, 1e-3),
        action_step=np.full(2, 1e-3),
    )
    np.testing.assert_allclose(a[0], A, atol=1e-9)


def test_long_horizon_gain_is_the_infinite_horizon_lqr():
    Q, R = np.diag([1.0, 2.0, 0.5]), np.diag([0.3, 0.1])
    gains = lqr_gains(np.broadcast_to(A, (300, 3, 3)), np.broadcast_to(B, (300, 3, 2)), Q, R)
    P = scipy.linalg.solve_discrete_are(A, B, Q, R)
    K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
    np.testing.assert_allclose(gains[0], K, rtol=1e-8)


def _random_plan(plant, start, seconds, seed):
    """Random pushes, each held for ten periods."""
    rng = np.random.default_rng(seed)
    blocks = round(seconds / plant.dt / 10)
    pushes = rng.uniform(plant.action_low, plant.action_high, (blocks, plant.action_dim))
    actions = np.repeat(pushes, 10, axis=0)
    states, valid = plant.rollout(start, actions)
    assert valid.all()
    return states[0], actions


def _divergence(plant, weights, executed, planned):
    error = rompla.utils.wrap_angles(executed - planned[: len(executed)], plant.periodic)
    return float(np.max(np.linalg.norm(error * weights, axis=1)))


@pytest.mark.parametrize(
    "text",
    [cart_double_pole_mjcf(rail=20.0), two_link_mjcf(torque_limits=(6.0, 3.0))],
    ids=["cdp", "arm"],
)
def test_feedback_on_the_true_model_matches_where_open_loop_does_not(text):
    # the noise is seeded: on some draws a 2 s open-loop run of the cart-double-pole stays
    # inside the tolerance, so an unseeded plant made this test pass or fail by chance
    plant = rompla.MujocoPlant(mujoco.MjModel.from_xml_string(text), rng=0)
    start = np.zeros(plant.state_dim)
    start[1 if plant.state_dim == 6 else 0] = np.pi - 0.01  # hanging
    weights = 1 / np.where(plant.periodic, np.pi, 10.0)
    open_loop, tracked = [], []
    for seed in range(3):
        states, actions = _random_plan(plant, start, 2.0, seed)
        tracker = PlanTracker(
            TrueModel.of_plant(plant),
            states,
            actions,
            weights=weights,
            action_low=plant.action_low,
            action_high=plant.action_high,
        )
        plant.set_noise(ProcessNoise(force_std=0.02 * plant.action_high[0]))
        run = execute_open_loop(plant, start, actions)
        open_loop.append(_divergence(plant, weights, run.states, states))
        run = execute_tracked(plant, start, tracker)
        tracked.append(_divergence(plant, weights, run.states, states))
        assert run.actions.shape == actions.shape
        assert np.all(run.actions >= plant.action_low) and np.all(run.actions <= plant.action_high)
        plant.set_noise(None)
    match = KiPLAConfig().match_tolerance
    assert max(tracked) < match / 2, tracked
    assert max(open_loop) > match, open_loop


def test_no_error_means_the_planned_action_and_bad_input_is_named():
    states = np.zeros((4, 3))
    actions = np.full((3, 2), 0.25)
    tracker = PlanTracker(
        _linear_model(),
        states,
        actions,
        weights=np.ones(3),
        action_low=-np.ones(2),
        action_high=np.ones(2),
    )
    np.testing.assert_array_equal(tracker.action(1, states[1]), actions[1])
    assert len(tracker) == 3 and tracker.gains_.shape == (3, 2, 3)
    with pytest.raises(ValueError, match=r"states must have shape \(T \+ 1, 3\)"):
        PlanTracker(
            _linear_model(),
            states[:3],
            actions,
            weights=np.ones(3),
            action_low=-np.ones(2),
            action_high=np.ones(2),
        )
    with pytest.raises(ValueError, match="action_weight"):
        TrackingConfig(action_weight=0.0)
    with pytest.raises(ValueError, match="execution must be one of"):
        KiPLAConfig(execution="closed")


# -- the goal regulator ------------------------------------------------------------------------
def _affine_model(steady, goal):
    """``A x + B u + c``, with ``c`` such that ``steady`` holds ``goal``."""
    c = goal - A @ goal - B @ steady
    return TrueModel(
        lambda x, u: x @ A.T + u @ B.T + c,
        state_dim=3,
        action_dim=2,
        dt=0.1,
        periodic=np.zeros(3, bool),
    )


def test_goal_regulator_finds_the_steady_action_and_the_infinite_horizon_gain():
    goal, steady = np.array([0.3, -0.2, 0.1]), np.array([0.7, -1.1])
    weights = np.array([1.0, 2.0, 0.5])
    low, high = np.array([-2.0, -3.0]), np.array([2.0, 3.0])
    reg = GoalRegulator(
        _affine_model(steady, goal),
        goal,
        weights=weights,
        action_low=low,
        action_high=high,
        periods=300,
    )
    np.testing.assert_allclose(reg.action_star_, steady, atol=1e-8)
    assert reg.steady_fraction_ == pytest.approx(max(0.7 / 2, 1.1 / 3))
    np.testing.assert_allclose(reg.A_, A, atol=1e-8)
    np.testing.assert_allclose(reg.B_, B, atol=1e-8)
    Q = np.diag(weights**2)
    R = np.diag(TrackingConfig().action_weight / (0.5 * (high - low)) ** 2)
    P = scipy.linalg.solve_discrete_are(A, B, Q, R)
    np.testing.assert_allclose(reg.gain_, np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A), rtol=1e-6)
    np.testing.assert_allclose(reg.action(goal), steady, atol=1e-8)
    # the plan is the feedback applied along the (here exact) linear prediction, clipped
    start = goal + np.array([1.5, -0.5, 2.0])
    plan = reg.plan(start, 40)
    x = start.copy()
    model = _affine_model(steady, goal)
    for u in plan:
        np.testing.assert_allclose(u, reg.action(x), atol=1e-8)
        x = model.predict_next(x[None], u[None])[0]
    assert np.all(plan >= low) and np.all(plan <= high)
    assert np.any(plan == high) or np.any(plan == low)  # the start saturates a motor
    assert np.linalg.norm(x - goal) < 1e-2  # and the closed loop settles on the goal


def test_goal_regulator_keeps_the_steady_action_inside_the_bounds_and_checks_its_input():
    goal = np.array([0.3, -0.2, 0.1])
    low, high = np.array([-2.0, -3.0]), np.array([2.0, 3.0])
    model = _affine_model(np.array([5.0, 0.0]), goal)  # the holding push is beyond the first motor
    kwargs = dict(weights=np.ones(3), action_low=low, action_high=high, periods=50)
    reg = GoalRegulator(model, goal, **kwargs)
    assert reg.action_star_[0] == pytest.approx(2.0)
    assert reg.steady_fraction_ == pytest.approx(1.0)  # held at the limit
    with pytest.raises(ValueError, match=r"goal must have shape \(3,\)"):
        GoalRegulator(model, goal[:2], **kwargs)
    with pytest.raises(ValueError, match="periods"):
        GoalRegulator(model, goal, **{**kwargs, "periods": 0})
    blind = TrueModel(
        lambda x, u: np.full_like(x, np.nan),
        state_dim=3,
        action_dim=2,
        dt=0.1,
        periodic=np.zeros(3, bool),
    )
    with pytest.raises(ValueError, match="prediction at the goal"):
        GoalRegulator(blind, goal, **kwargs)
