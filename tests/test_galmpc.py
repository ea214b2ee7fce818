"""GAL-MPC: reference selection, eq. 4 with and without active learning, horizon balancing."""

from dataclasses import replace

import numpy as np
import pytest

import rompla
from rompla import ProcessNoise, Task
from rompla.control import galmpc
from rompla.control.galmpc import GALMPC, GALMPCConfig
from rompla.control.genetic import GeneticConfig
from rompla.learning.model import LWPRModel, TrueModel
from rompla.phases.episodes import run_episode
from rompla.plants.base import Bounds
from rompla.tasks.task import Hold


class PointModel:
    """A point on a line, ``(x, v)``: next = (x + dt v', v') with v' = u_0 (+ u_1 when nu=2).

    ``std`` is ``wild_std`` in the position dimension where the predicted x > ``wild_from``.
    """

    state_dim = 2
    dt = 0.1
    periodic = np.zeros(2, bool)

    def __init__(self, action_dim=1, wild_from=np.inf, wild_std=0.0):
        self.action_dim = action_dim
        self.wild_from, self.wild_std = wild_from, wild_std
        self.calls = 0

    def predict_next(self, states, actions, *, return_std=False):
        self.calls += 1
        v = actions.sum(axis=1)
        nxt = np.stack([states[:, 0] + self.dt * v, v], axis=1)
        std = np.zeros_like(nxt)
        std[nxt[:, 0] > self.wild_from, 0] = self.wild_std
        return (nxt, std) if return_std else nxt

    def update(self, states, actions, next_states):
        return self


def point_task(goal=(0.0, 0.0), tolerance=(0.05, 0.5)):
    return Task(
        name="point",
        state_names=("x", "v"),
        start=[0.0, 0.0],
        goal=goal,
        tolerance=tolerance,
        weights=[1.0, 0.1],
        sample_low=[-5.0, -5.0],
        sample_high=[5.0, 5.0],
    )


def point_controller(
    model=None, task=None, ref=None, *, generations=None, horizon_generations=None, **config
):
    model = PointModel() if model is None else model
    task = point_task(goal=(10.0, 0.0)) if task is None else task
    if ref is None:
        x = np.linspace(0.0, 2.0, 21)
        ref = np.stack([x, np.full_like(x, 1.0)], axis=1)
    config.setdefault("mode", "one_step")
    defaults = GALMPCConfig()
    if generations is not None:
        config["one_step_ga"] = replace(defaults.one_step_ga, max_generations=generations)
    if horizon_generations is not None:
        config["horizon_ga"] = replace(defaults.horizon_ga, max_generations=horizon_generations)
    return GALMPC(
        model,
        task,
        model.dt * np.arange(len(ref)),
        ref,
        bounds=Bounds(
            -2 * np.ones(model.action_dim),
            2 * np.ones(model.action_dim),
            [-5.0, -np.inf],
            [5.0, np.inf],
        ),
        config=GALMPCConfig(**config),
        rng=0,
    )


# -- reference selection -----------------------------------------------------------------------
def test_reference_index_never_moves_back_and_reaches_the_end():
    ctl = point_controller(generations=2)
    # a state that follows the reference with a lag and noise, then jumps back to the start
    rng = np.random.default_rng(0)
    indices = []
    for k in range(30):
        x = min(0.1 * max(k - 2, 0), 2.0) + rng.normal(0, 0.02)
        ctl.act(np.array([x, 1.0]))
        indices.append(ctl.reference.index)
    assert indices[-1] == 20
    ctl.act(np.array([0.0, 0.0]))
    indices.append(ctl.reference.index)
    assert np.all(np.diff(indices) >= 0) and indices[-1] == 20
    np.testing.assert_array_equal(ctl.reference.point, [2.0, 1.0])
    ctl.reset()
    assert ctl.reference.index == 0


def test_selection_does_not_stall_short_of_a_reference_the_state_follows():
    # The reference slows down at its end; the state stops between its last points.
    x = np.concatenate([np.linspace(0.0, 1.9, 15), [1.92, 1.94, 1.96, 1.98, 2.0]])
    ref = np.stack([x, np.zeros(20)], axis=1)
    stalled = point_controller(ref=ref, generations=1, advance_tolerance=0.0)
    follows = point_controller(ref=ref, generations=1)  # default: the goal tolerance's size
    for ctl in (stalled, follows):
        for _ in range(40):
            ctl.act(np.array([1.93, 0.0]))
    assert stalled.reference.index in (15, 16)  # nearest-point selection alone stalls
    assert follows.reference.index == 19
    # and in the goal region the reference counts as done
    in_goal = point_controller(task=point_task(goal=(1.0, 0.0), tolerance=(0.5, 1.0)), ref=ref)
    in_goal.act(np.array([0.9, 0.0]))
    assert in_goal.reference.index == 19


# -- one-step mode (eq. 4) -------------------------------------------------------------------------
@pytest.fixture(scope="module")
def cartpole_true():
    plant, task = rompla.make("cartpole-swingup")
    return plant, task, TrueModel.cartpole(plant)


@pytest.mark.parametrize("u_star", [3.7, -9.2])
def test_one_step_matches_a_brute_force_grid(cartpole_true, u_star):
    plant, task, model = cartpole_true
    state = np.array([2.5, 3.0, -1.0, 0.4])
    target = model.predict_next(state[None], np.array([[u_star]]))[0]
    ctl = GALMPC.for_plant(
        model,
        plant,
        task,
        [0.0, plant.dt],
        np.stack([state, target]),
        config=GALMPCConfig(mode="one_step", K=0.0),
        rng=1,
    )
    u = ctl.act(state)
    grid = np.linspace(-10.0, 10.0, 4001)[:, None]
    grid_costs = ctl.cost.stage(
        model.predict_next(np.repeat(state[None], len(grid), 0), grid), 0.0, target
    )
    assert ctl.last_cost <= grid_costs.min() + 1e-4
    assert u[0] == pytest.approx(grid[np.argmin(grid_costs), 0], abs=0.05)
    assert u[0] == pytest.approx(u_star, abs=0.05)
    np.testing.assert_allclose(ctl.target_state, task.difference(target, 0.0))


def test_one_step_evaluates_a_generation_in_one_batched_call():
    model = PointModel()
    ctl = point_controller(model=model, generations=7)
    ctl.act(np.zeros(2))
    assert model.calls == 7


def test_multi_dimensional_actions():
    model = PointModel(action_dim=2)
    ref = np.array([[0.0, 0.0], [0.25, 2.5]])  # needs u_0 + u_1 = 2.5
    ctl = point_controller(model=model, ref=ref, generations=15)
    u = ctl.act(np.zeros(2))
    assert u.shape == (2,) and np.all(np.abs(u) <= 2.0)
    assert u.sum() == pytest.approx(2.5, abs=0.02)


def test_active_learning_pulls_towards_uncertainty_only_when_k_is_positive():
    # Reference: stay at x = 0.  The model is unsure (std 0.5 in x) beyond x = 0.05.
    ref = np.zeros((5, 2))
    task = point_task(goal=(0.0, 0.0))
    chosen = {}
    for k in (0.0, 2.0):
        model = PointModel(wild_from=0.05, wild_std=0.5)
        ctl = point_controller(model=model, task=task, ref=ref, K=k, d=(0.5, 25.0), generations=15)
        ctl.act(np.zeros(2))
        chosen[k] = ctl.last_prediction[0]
    assert abs(chosen[0.0]) < 0.01  # pure tracking: stay
    assert chosen[2.0] > 0.05  # exploring: into the uncertain region ...
    assert chosen[2.0] < 0.2  # ... but D keeps it near the reference


# -- horizon mode ----------------------------------------------------------------------------------
def test_horizon_mode_balances_the_cartpole_under_force_noise():
    plant, task = rompla.make("cartpole-swingup", noise=ProcessNoise(force_std=1.0), rng=3)
    ctl = GALMPC.for_plant(
        TrueModel.cartpole(plant), plant, task, config=GALMPCConfig(mode="horizon"), rng=0
    )
    record = run_episode(ctl, plant, task, seconds=5.0, start=[0.15, 0.0, 0.0, 0.0])
    assert record.valid and record.success
    assert len(record.actions) == 250
    assert task.is_goal(record.states[-1])
    assert np.max(np.abs(record.states[:, 0])) < 0.3
    assert ctl.last_mode == "horizon"


def test_horizon_mode_one_call_per_period_and_deterministic():
    actions = []
    for _ in range(2):
        model = PointModel()
        ctl = point_controller(
            model=model, mode="horizon", horizon_blocks=3, block_steps=2, horizon_generations=2
        )
        actions.append([ctl.act(np.array([0.1 * k, 1.0])) for k in range(8)])
        assert model.calls == 8 * 2 * 6
    np.testing.assert_array_equal(actions[0], actions[1])


def _cartpole_population(K: float):
    """GAL-MPC with horizon 4 x 3 on an LWPR model of the cart-pole's equations, a state near
    the rail, 24 random plans and their targets."""
    plant, task = rompla.make("cartpole-swingup")
    rng = np.random.default_rng(4)
    states = task.sample(rng, 2000)
    actions = rng.uniform(-10, 10, (2000, 1))
    model = LWPRModel.for_task(plant, task).update(
        states, actions, TrueModel.cartpole(plant).predict_next(states, actions)
    )
    ref = np.linspace(task.start, task.goal, 30)
    config = GALMPCConfig(mode="horizon", K=K, horizon_blocks=4, block_steps=3)
    ctl = GALMPC.for_plant(model, plant, task, 0.02 * np.arange(30), ref, config=config, rng=0)
    state = np.zeros(4)
    state[plant.state_names.index("theta")] = -2.5
    state[plant.state_names.index("x_dot")] = 3.0
    state[plant.state_names.index("x")] = 2.2  # near the rail: some plans leave it
    plans = rng.uniform(-10, 10, (24, 4, 1))
    targets = ctl.reference.targets(ctl.reference.select(state))
    return ctl, state, plans, targets


@pytest.mark.parametrize("K", [0.0, 0.5])
def test_the_populations_compiled_cost_is_what_each_plan_stepped_alone_costs(K):
    """Oracle: each candidate plan stepped through ``predict_next`` on its own, period by period,
    its eq.-4 stage costs (with and without the active-learning bonus) and rail penalties
    summed; the one-step cost (no rail) likewise."""
    ctl, state, plans, targets = _cartpole_population(K)
    model, config = ctl.model, ctl.config
    costs, first = ctl.population_cost(state, plans, targets)
    one_costs, one_first = ctl.population_cost(state, plans[:, :1], targets[:1], rail=False)
    rail_hits = 0
    for p, plan in enumerate(plans):
        x, total = state[None], 0.0
        for k in range(config.horizon_steps):
            x, std = model.predict_next(x, plan[k // 3][None], return_std=True)
            if k == 0:
                np.testing.assert_allclose(first[p], x[0], rtol=1e-9, atol=1e-9)
                np.testing.assert_allclose(one_first[p], x[0], rtol=1e-9, atol=1e-9)
                one = ctl.cost.stage(x, std, targets[0])[0]
                assert one_costs[p] == pytest.approx(one, rel=1e-9, abs=1e-9)
            rail_hits += ctl.cost.rail(x)[0] > 0
            total += ctl.cost.stage(x, std, targets[k])[0] + ctl.cost.rail(x)[0]
        assert costs[p] == pytest.approx(total, rel=1e-9, abs=1e-9)
    assert rail_hits > 0  # the rail penalty was exercised


def test_the_populations_cost_is_the_same_on_any_number_of_threads(on_one_and_all_threads):
    """Each plan's cost is computed alone, whichever thread computes it: bit for bit."""
    ctl, state, plans, targets = _cartpole_population(0.5)
    one, many = on_one_and_all_threads(lambda: ctl.population_cost(state, plans, targets))
    for a, b in zip(one, many):
        np.testing.assert_array_equal(a, b)


def test_horizon_mode_tracks_the_reference_ahead():
    ctl = point_controller(
        task=point_task(goal=(2.0, 0.0)),
        mode="horizon",
        horizon_blocks=4,
        block_steps=2,
        horizon_generations=3,
    )
    state = np.zeros(2)
    model = ctl.model
    for _ in range(20):
        state = model.predict_next(state[None], ctl.act(state)[None])[0]
    # the reference moves at 1 m/s: after 2 s the point is near its end, x = 2
    assert ctl.reference.index == 19  # the state before the last step
    assert state[0] == pytest.approx(2.0, abs=0.15)


def test_hybrid_switches_to_horizon_at_the_end_of_the_reference():
    ctl = point_controller(mode="hybrid", horizon_blocks=2, block_steps=2)
    ctl.act(np.zeros(2))
    assert ctl.last_mode == "one_step"
    for k in range(1, 21):
        ctl.act(np.array([0.1 * k, 1.0]))
        assert ctl.reference.index == k
        assert ctl.last_mode == ("horizon" if k == 20 else "one_step")


# -- episodes and inputs ---------------------------------------------------------------------------
class Push:
    def __init__(self, force):
        self.force = force

    def reset(self, state=None):
        pass

    def act(self, state):
        return np.array([self.force])


def test_run_episode_stops_at_the_rail():
    plant, task = rompla.make("cartpole-swingup")
    record = run_episode(Push(10.0), plant, task, seconds=5.0)
    assert not record.valid and not record.success
    assert len(record.actions) < 250 and record.states.shape == (len(record.actions) + 1, 4)
    assert np.isnan(record.tracking_mse) and not record.reached_goal


def test_run_episode_holds_the_task_s_hold():
    plant, task = rompla.make("cartpole-swingup")
    upright = [0.0, 0.0, 0.0, 0.0]
    # no control: the pole falls from upright (slowly), leaving |theta| < 0.3
    record = run_episode(Push(0.0), plant, task, seconds=3.0, start=[0.01, 0, 0, 0])
    assert record.reached_goal and record.goal_time == 0.0
    assert not record.balanced and not record.success
    fall = np.argmax(np.abs(record.states[:, 0]) >= 1.5 * task.tolerance[0]) * plant.dt
    short = replace(task, hold=Hold(("theta",), seconds=fall - 0.1))
    loose = run_episode(Push(0.0), plant, short, seconds=3.0, start=[0.01, 0, 0, 0])
    assert loose.balanced and loose.success  # it fell after the hold's time
    late = replace(task, hold=Hold(("theta",), seconds=fall + 0.1))
    assert not run_episode(Push(0.0), plant, late, seconds=3.0, start=[0.01, 0, 0, 0]).balanced
    free = replace(task, hold=Hold(()))
    assert run_episode(Push(0.0), plant, free, seconds=3.0, start=[0.01, 0, 0, 0]).success
    assert run_episode(Push(0.0), plant, task, seconds=0.1, start=upright).success


def test_an_episode_until_decided_ends_when_its_outcome_is():
    plant, task = rompla.make("cartpole-swingup")
    start = [0.01, 0, 0, 0]  # in the goal; uncontrolled, the pole falls slowly
    full = run_episode(Push(0.0), plant, task, seconds=3.0, start=start)
    fall = int(np.argmax(~task.holds(full.states)))  # the first state outside the hold
    assert 0 < fall < len(full.actions) and not full.success
    # the fall decides a failure: the episode ends there, the same failure
    fell = run_episode(Push(0.0), plant, task, seconds=3.0, start=start, until_decided=True)
    assert len(fell.actions) == fall and not fell.success and fell.reached_goal
    np.testing.assert_array_equal(fell.states, full.states[: fall + 1])
    # a hold of its own length decides a success once it has passed
    short = replace(task, hold=Hold(("theta",), seconds=(fall - 10) * plant.dt))
    held = run_episode(Push(0.0), plant, short, seconds=3.0, start=start, until_decided=True)
    assert len(held.actions) == fall - 10 and held.success and held.balanced
    assert run_episode(Push(0.0), plant, short, seconds=3.0, start=start).success  # the same
    # a hold to the end is decided at the end: a success runs its full length
    upright = run_episode(
        Push(0.0), plant, task, seconds=0.2, start=np.zeros(4), until_decided=True
    )
    assert upright.success and len(upright.actions) == round(0.2 / plant.dt)
    # a task that holds nothing is decided at the goal's first entry: the mountain car's flag
    car_plant, car = rompla.make("mountain-car")
    climb = run_episode(Push(1.0), car_plant, car, seconds=20.0, start=[0.3, 0.04])
    entry = int(np.argmax(car.is_goal(climb.states)))
    assert climb.success and 0 < entry < len(climb.actions)
    flag = run_episode(
        Push(1.0), car_plant, car, seconds=20.0, start=[0.3, 0.04], until_decided=True
    )
    assert len(flag.actions) == entry and flag.success


def test_hold_is_by_name_whatever_the_state_order():
    """The cart-pole with the cart first: the pole (second) must stay up, not the cart."""
    order = [("x", "slider", "pos"), ("theta", "hinge", "pos")]
    order += [("x_dot", "slider", "vel"), ("theta_dot", "hinge", "vel")]
    plant = rompla.MujocoPlant(
        rompla.model_path("cartpole.xml"), state=[rompla.StateVariable(*v) for v in order]
    )
    task = Task(
        name="cart-first",
        state_names=plant.state_names,
        start=[0.0, 0.01, 0.0, 0.0],
        goal=np.zeros(4),
        tolerance=[0.2, 0.2, 1.0, 1.0],
        weights=np.ones(4),
        sample_low=-np.ones(4),
        sample_high=np.ones(4),
        periodic=plant.periodic,
    )
    assert task.hold.names == ("theta",)  # the default: the angles
    falls = run_episode(Push(0.0), plant, task, seconds=3.0)
    assert falls.reached_goal and np.all(np.abs(falls.states[:, 0]) < 0.3)  # the cart stays put
    assert not falls.balanced and not falls.success  # ... but the pole falls
    # the oracle: |theta - 0| < 1.5 * 0.2 decides, the cart's position and speeds do not
    states = np.array([[5.0, 0.29, 9.0, 9.0], [0.0, 0.31, 0.0, 0.0], [0.0, -0.29, 0.0, 0.0]])
    np.testing.assert_array_equal(task.holds(states), [True, False, True])
    car = rompla.make("mountain-car")[1]
    assert car.hold.names == () and car.holds(np.zeros((3, 2))).all()
    with pytest.raises(ValueError, match="not state names"):
        replace(task, hold=Hold(("pole",)))
    with pytest.raises(ValueError, match="scale"):
        Hold(("theta",), scale=0.0)


def test_bad_inputs():
    model, task = PointModel(), point_task()
    ref = np.zeros((3, 2))
    free = ([-np.inf, -np.inf], [np.inf, np.inf])
    kwargs = dict(bounds=Bounds([-1.0], [1.0], *free))
    with pytest.raises(ValueError, match="reference_states"):
        GALMPC(model, task, [0.0, 0.1, 0.2], np.zeros((3, 3)), **kwargs)
    with pytest.raises(ValueError, match="increasing"):
        GALMPC(model, task, [0.0, 0.2, 0.1], ref, **kwargs)
    with pytest.raises(ValueError, match="action_low must be below action_high"):
        GALMPC(model, task, [0.0, 0.1, 0.2], ref, bounds=Bounds([1.0], [1.0], *free))
    with pytest.raises(ValueError, match="bounds are for 2 states and 2 actions"):
        GALMPC(model, task, [0.0, 0.1, 0.2], ref, bounds=Bounds([-1.0, 0.0], [1.0, 1.0], *free))
    with pytest.raises(ValueError, match="finite"):
        GALMPC(model, task, [0.0, 0.1, 0.2], ref + np.nan, **kwargs)
    with pytest.raises(ValueError, match="mode"):
        GALMPCConfig(mode="two_step")
    with pytest.raises(ValueError, match="max_generations"):
        GALMPCConfig(horizon_ga=GeneticConfig())
    with pytest.raises(ValueError, match="K"):
        GALMPCConfig(K=-1.0)
    ctl = GALMPC(model, task, [0.0, 0.1, 0.2], ref, **kwargs)
    with pytest.raises(ValueError, match="state must have shape"):
        ctl.act(np.zeros(3))
    with pytest.raises(ValueError, match="seconds"):
        run_episode(ctl, rompla.make("cartpole-swingup")[0], task, seconds=0.0)


class _SlowModel(PointModel):
    """The point model, taking ``seconds`` of ``clock`` per prediction."""

    def __init__(self, seconds, clock):
        super().__init__()
        self.seconds, self.clock = seconds, clock

    def predict_next(self, states, actions, *, return_std=False):
        self.clock.now += self.seconds
        return super().predict_next(states, actions, return_std=return_std)


class _FakeClock:
    now = 0.0

    def __call__(self):
        return self.now


def test_the_latency_budget_cuts_the_generations_short(monkeypatch):
    clock = _FakeClock()
    monkeypatch.setattr(galmpc, "_clock", clock)
    # 10 generations of 5 ms would take 50 ms; the budget of 18 ms fits three
    ctl = point_controller(model=_SlowModel(0.005, clock), generations=10, latency_s=0.018)
    for k in range(5):
        ctl.act(np.array([0.1 * k, 1.0]))
        assert ctl.last_generations == 3
    assert ctl.budget_cuts == 5 and ctl.late_steps == 0
    # a budget below one generation: one runs, and the step is reported late
    tight = point_controller(model=_SlowModel(0.005, clock), generations=10, latency_s=0.001)
    tight.act(np.zeros(2))
    assert tight.last_generations == 1 and tight.late_steps == 1
    # no budget: all generations, and the same seed gives the same actions
    free = [point_controller(model=_SlowModel(0.005, clock), generations=10) for _ in range(2)]
    actions = [[c.act(np.array([0.1 * k, 1.0])) for k in range(5)] for c in free]
    assert free[0].last_generations == 10 and free[0].budget_cuts == 0
    np.testing.assert_array_equal(actions[0], actions[1])
    with pytest.raises(ValueError, match="latency_s"):
        GALMPCConfig(latency_s=0.0)


def test_a_two_motor_arm_holds_a_pose_against_gravity_with_the_true_model():
    """The multi-action path: both motors' blocks in the GA, a steady torque that gravity
    needs (about 4.3 of the shoulder's 6 N m here), the derived settings' budget."""
    import mujoco

    from rompla.phases.settings import derive_settings
    from rompla.plants.builder import two_link_mjcf

    model = mujoco.MjModel.from_xml_string(two_link_mjcf(torque_limits=(6.0, 3.0)))
    plant = rompla.MujocoPlant(model, noise=ProcessNoise(force_std=(0.3, 0.15)), rng=0)
    pose = np.array([0.8, -1.2, 0.0, 0.0])
    task = Task(
        name="arm-hold",
        state_names=plant.state_names,
        start=pose,
        goal=pose,
        tolerance=np.array([0.2, 0.2, 1.0, 1.0]),
        weights=2 / np.array([2 * np.pi, 2 * np.pi, 20.0, 30.0]),
        sample_low=np.array([-np.pi, -np.pi, -10.0, -15.0]),
        sample_high=np.array([np.pi, np.pi, 10.0, 15.0]),
        periodic=plant.periodic,
        horizon=5.0,
    )
    config = derive_settings(plant, task).phase2.mpc
    # one seed: each control step costs twelve generations of the true model's rollouts
    controller = GALMPC.for_plant(None, plant, task, config=config, rng=0)
    record = run_episode(controller, plant, task, seconds=1.0)
    assert np.all(task.holds(record.states))
    mean = record.actions.mean(axis=0)
    # the shoulder carries the arm: its mean torque is gravity's, about -4.3 N m
    assert -5.5 < mean[0] < -3.0 and abs(mean[1]) < 2.0, mean


def _leaning_pendulum(dt=0.05):
    """An inverted pendulum, ``w' = w + dt (10 sin q + 5 u)``: holding it leant at ``q`` takes
    the steady action ``-2 sin q``."""

    def step(x, u):
        w = x[:, 1] + dt * (10 * np.sin(x[:, 0]) + 5 * u[:, 0])
        return np.stack([x[:, 0] + dt * w, w], axis=1)

    return TrueModel(step, state_dim=2, action_dim=1, dt=dt, periodic=np.array([True, False]))


def _lean_task(goal):
    """Hold the leaning pendulum at ``goal``; its task and its bounds (an action of +-2)."""
    task = Task(
        name="lean",
        state_names=("q", "w"),
        start=goal,
        goal=goal,
        tolerance=[0.1, 1.0],
        weights=[1.0, 0.1],
        sample_low=[-np.pi, -10.0],
        sample_high=[np.pi, 10.0],
        periodic=[True, False],
    )
    return task, Bounds([-2.0], [2.0], [-np.inf, -10.0], [np.inf, 10.0])


def _held(
    goal: np.ndarray,
    config: GALMPCConfig,
    *,
    model: TrueModel | None = None,
    steps: int = 30,
    push: float = 0.05,
) -> tuple[GALMPC, np.ndarray, np.ndarray]:
    """A controller of ``model`` (default the true one) holding the leaning pendulum at
    ``goal`` for ``steps`` periods, a noise of std ``push`` on its rate: the controller, its
    actions and the angles."""
    truth = _leaning_pendulum()
    task, bounds = _lean_task(goal)
    controller = GALMPC(
        model or truth, task, np.zeros(1), goal[None], bounds=bounds, config=config, rng=0
    )
    noise = np.random.default_rng(1)
    x, actions, angles = goal.copy(), [], []
    for _ in range(steps):
        u = controller.act(x)
        x = truth.predict_next(x[None], u[None])[0] + [0.0, noise.normal(0.0, push)]
        actions.append(u[0])
        angles.append(x[0])
    return controller, np.array(actions), np.array(angles)


def test_goal_feedback_holds_an_unstable_pose_on_a_budget_the_search_alone_cannot():
    goal = np.array([0.6, 0.0])
    errors, means = [], []
    for feedback in (False, True):
        # one generation a step, the default horizon GA's budget
        _, actions, angles = _held(goal, GALMPCConfig(goal_feedback=feedback), steps=200)
        errors.append(np.abs(angles - goal[0]).max())
        means.append(np.mean(actions))
    assert errors[0] > 1.0  # the search alone lets it fall
    assert errors[1] < 0.25, errors
    assert means[1] == pytest.approx(-2 * np.sin(0.6), abs=0.1)


@pytest.mark.parametrize("lean", [0.0, 0.6])
def test_goal_feedback_is_offered_only_where_the_goal_needs_a_steady_action(lean):
    """Upright the pendulum needs no steady action, leant at 0.6 rad 56 % of the half-range
    (-2 sin 0.6 of 2): with ``goal_feedback_steady`` 0.25 the controller acts as without the
    feedback plan upright, and as with it leant."""
    goal = np.array([lean, 0.0])
    _, ruled, _ = _held(goal, GALMPCConfig(goal_feedback=True, goal_feedback_steady=0.25))
    _, offered, _ = _held(goal, GALMPCConfig(goal_feedback=True))
    _, searched, _ = _held(goal, GALMPCConfig(goal_feedback=False))
    assert not np.array_equal(offered, searched)  # the plan changes the actions either way
    np.testing.assert_array_equal(ruled, offered if lean else searched)


def _weak_leaning_pendulum(dt=0.05):
    """The leaning pendulum as a model that underrates gravity (8 for 10): it says holding
    it at ``q`` takes ``-1.6 sin q``, and a model input offset by ``0.4 sin q`` is exact."""

    def step(x, u):
        w = x[:, 1] + dt * (8 * np.sin(x[:, 0]) + 5 * u[:, 0])
        return np.stack([x[:, 0] + dt * w, w], axis=1)

    return TrueModel(step, state_dim=2, action_dim=1, dt=dt, periodic=np.array([True, False]))


def _held_with_a_weak_model(goal: np.ndarray, config: GALMPCConfig) -> tuple[GALMPC, np.ndarray]:
    """A controller of the weak model holding the true leaning pendulum at ``goal`` for 300
    periods without noise: it and the angles."""
    controller, _, angles = _held(goal, config, model=_weak_leaning_pendulum(), steps=300, push=0.0)
    return controller, angles


def test_goal_offset_holds_the_goal_with_a_model_wrong_about_the_steady_action():
    """Integral action: without the offset the weak model holds the pendulum off its goal;
    with it the offset converges to the model's error there and the angle to the goal."""
    goal = np.array([0.6, 0.0])
    options = {"goal_feedback": True, "goal_feedback_steady": 0.25}
    _, off = _held_with_a_weak_model(goal, GALMPCConfig(**options))
    controller, on = _held_with_a_weak_model(goal, GALMPCConfig(**options, goal_offset=True))
    assert np.mean(off[-100:] - goal[0]) > 0.05  # it sags towards the fall
    assert np.abs(on[-100:] - goal[0]).max() < 0.01
    assert controller.offset[0] == pytest.approx(0.4 * np.sin(0.6), abs=0.01)


def test_goal_offset_is_estimated_only_where_the_goal_needs_a_steady_action():
    """Upright, the pendulum needs no steady action: the controller acts as without the
    option and estimates nothing; a reset forgets the estimate."""
    upright = np.array([0.0, 0.0])
    options = {"goal_feedback": True, "goal_feedback_steady": 0.25}
    _, plain, _ = _held(upright, GALMPCConfig(**options))
    _, ruled, _ = _held(upright, GALMPCConfig(**options, goal_offset=True))
    np.testing.assert_array_equal(ruled, plain)
    controller, _ = _held_with_a_weak_model(
        np.array([0.6, 0.0]), GALMPCConfig(goal_feedback_steady=0.25, goal_offset=True)
    )
    assert controller.offset[0] > 0.1  # without the feedback plan too
    np.testing.assert_array_equal(controller.reset().offset, [0.0])


_HOLDING = {"goal_feedback": True, "goal_feedback_steady": 0.25, "goal_offset": True}


def test_goal_hold_acts_on_the_feedback_alone_inside_the_goal_region():
    """Leant at 0.6 rad: inside the goal region the action is the regulator's less the
    offset, with no generation run, and the hold is stiller than the search's (smaller
    action steps and angle errors, once a horizon has passed); outside the region the GA
    searches again."""
    goal = np.array([0.6, 0.0])
    after = GALMPCConfig().horizon_steps + 10
    _, searched, searched_angles = _held(goal, GALMPCConfig(**_HOLDING), steps=200)
    controller, held, held_angles = _held(goal, GALMPCConfig(**_HOLDING, goal_hold=True), steps=200)
    assert np.std(np.diff(held[after:])) < 0.6 * np.std(np.diff(searched[after:]))
    errors = [np.abs(q[after:] - goal[0]).max() for q in (held_angles, searched_angles)]
    assert errors[0] < 0.5 * errors[1], errors
    inside = goal + np.array([0.03, 0.1])
    action = controller.act(inside)
    feedback = controller.goal_regulator().action(inside) - controller.offset
    np.testing.assert_allclose(action, np.clip(feedback, -2.0, 2.0), rtol=0, atol=1e-12)
    assert controller.last_generations == 0
    controller.act(goal + np.array([0.3, 0.0]))  # outside the goal's 0.1 rad
    assert controller.last_generations == GALMPCConfig().horizon_ga.max_generations


def _biased_upright_pendulum(dt=0.05):
    """The leaning pendulum as a model with a bias on its rate: it says holding it upright
    takes -1.2 (60 % of the half-range), where the truth needs nothing."""

    def step(x, u):
        w = x[:, 1] + dt * (10 * np.sin(x[:, 0]) + 5 * u[:, 0] + 6.0)
        return np.stack([x[:, 0] + dt * w, w], axis=1)

    return TrueModel(step, state_dim=2, action_dim=1, dt=dt, periodic=np.array([True, False]))


def test_goal_hold_changes_nothing_where_the_plant_needs_no_steady_action():
    """Upright the pendulum needs no steady action: with the true model the rule never holds
    by feedback, acting as without the option."""
    upright = np.array([0.0, 0.0])
    _, plain, _ = _held(upright, GALMPCConfig(**_HOLDING), steps=100)
    _, ruled, _ = _held(upright, GALMPCConfig(**_HOLDING, goal_hold=True), steps=100)
    np.testing.assert_array_equal(ruled, plain)


def test_goal_hold_hands_back_to_the_search_once_the_offset_corrects_the_model():
    """A model that says holding the upright pendulum takes 60 % of the half-range: the
    feedback acts from the first step, the offset corrects the model (to -1.2), and the
    search then holds the pendulum inside the goal region."""
    upright, config = np.array([0.0, 0.0]), GALMPCConfig(**_HOLDING, goal_hold=True)
    options = {"model": _biased_upright_pendulum(), "push": 0.0}
    first, _, _ = _held(upright, config, steps=1, **options)
    assert first.goal_regulator().steady_fraction_ == pytest.approx(0.6)
    assert first.last_generations == 0
    controller, _, angles = _held(upright, config, steps=300, **options)
    assert controller.offset[0] == pytest.approx(-1.2, abs=0.01)
    assert controller.last_generations == config.horizon_ga.max_generations
    assert np.abs(angles[-40:]).max() < 0.1


def test_goal_feedback_steady_must_be_a_fraction_of_at_least_zero():
    with pytest.raises(ValueError, match="goal_feedback_steady"):
        GALMPCConfig(goal_feedback_steady=-0.1)


def test_goal_feedback_steps_aside_where_the_model_cannot_say():
    """A model that predicts NaN at the goal gives no regulator: the search acts alone."""
    goal = np.array([0.6, 0.0])
    lean = _leaning_pendulum()

    def step(x, u):
        nxt = lean.predict_next(x, u)
        nxt[np.all(np.abs(x - goal) < 1e-2, axis=1)] = np.nan  # blind at the goal itself
        return nxt

    model = TrueModel(step, state_dim=2, action_dim=1, dt=lean.dt, periodic=lean.periodic)
    task, bounds = _lean_task(goal)
    controller = GALMPC(
        model,
        task,
        np.zeros(1),
        goal[None],
        bounds=bounds,
        config=GALMPCConfig(goal_feedback=True),
        rng=0,
    )
    action = controller.act(np.array([0.65, 0.0]))  # near the goal: the feedback is asked
    assert np.isfinite(action).all() and -2.0 <= action[0] <= 2.0
