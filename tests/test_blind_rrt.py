"""Blind-RRT: the farthest-branch rule, the nearest-neighbour index, goals, validity, inputs."""

from __future__ import annotations

import numpy as np
import pytest

import rompla
from rompla.learning.model import TrueModel
from rompla.planning import BlindRRT, BlindRRTConfig, NearestIndex
from rompla.planning.blind_rrt import ATTEMPTS_PER_NODE
from rompla.plants.base import Bounds
from rompla.tasks.task import Task


def _integrator(dt: float = 0.1) -> TrueModel:
    """``x' = x + u dt`` in 2-D: every branch end is computable by hand."""
    return TrueModel(
        lambda x, u: x + u * dt, state_dim=2, action_dim=2, dt=dt, periodic=np.zeros(2, bool)
    )


def _plane_task(*, goal=(9.0, 9.0), tolerance=0.1, low=-10.0, high=10.0) -> Task:
    return Task(
        name="plane",
        state_names=("a", "b"),
        start=[0.0, 0.0],
        goal=goal,
        tolerance=tolerance,
        weights=[1.0, 1.0],
        sample_low=[low, low],
        sample_high=[high, high],
    )


_UNIT_SQUARE = Bounds(-np.ones(2), np.ones(2), -np.ones(2), np.ones(2))


def _plane_planner(config: BlindRRTConfig, *, task: Task | None = None, rng=0) -> BlindRRT:
    return BlindRRT(
        _integrator(),
        task or _plane_task(),
        bounds=_UNIT_SQUARE,
        config=config,
        rng=rng,
    )


def _brute_nearest(points, queries, weights, periodic):
    diff = queries[:, None, :] - points[None, :, :]
    diff[..., periodic] = (diff[..., periodic] + np.pi) % (2 * np.pi) - np.pi
    d = np.linalg.norm(diff * weights, axis=-1)
    return d.min(axis=1), d.argmin(axis=1)


# -- the farthest-branch rule ---------------------------------------------------------------------
class _Recording(TrueModel):
    """The integrator, remembering every batch it was asked to predict."""

    def __init__(self, dt: float) -> None:
        super().__init__(
            lambda x, u: x + u * dt, state_dim=2, action_dim=2, dt=dt, periodic=np.zeros(2, bool)
        )
        self.calls: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    def predict_next(self, states, actions, *, return_std=False):
        nxt = super().predict_next(states, actions)
        self.calls.append((np.array(states), np.array(actions), nxt))
        return nxt


class _RecordingTask(Task):
    """A task that remembers the random states it drew for the planner."""

    def sample(self, rng, n=None):
        out = super().sample(rng, n)
        _DRAWN.append(np.array(out))
        return out


_DRAWN: list[np.ndarray] = []


def test_every_expansion_keeps_the_branch_farthest_from_the_tree():
    """Replay each expansion by hand: the kept branch's end is the argmax over the candidates of
    the distance to the nearest tree node, which is not the candidate closest to the random
    state."""
    dt, hold, c = 0.1, 3, 6
    model = _Recording(dt)
    task = _RecordingTask(
        name="plane",
        state_names=("a", "b"),
        start=[0.0, 0.0],
        goal=[5.0, 5.0],
        tolerance=0.1,
        weights=[1.0, 1.0],
        sample_low=[-2.0, -2.0],
        sample_high=[2.0, 2.0],
    )
    _DRAWN.clear()
    planner = BlindRRT(
        model,
        task,
        bounds=_UNIT_SQUARE,
        config=BlindRRTConfig(n_candidates=c, hold_steps=hold, max_nodes=60, goal_bias=0.0),
        rng=7,
    )
    result = planner.plan()
    tree = result.tree
    assert len(_DRAWN) == result.iterations and len(model.calls) == hold * result.iterations
    n, disagreements, overshoots = 1, 0, 0
    for e, target in enumerate(_DRAWN):
        (parent_states, actions, _), *_, (_, _, ends) = model.calls[hold * e : hold * (e + 1)]
        target = target[0]
        # The node expanded is the one nearest the random state.
        d_target = np.linalg.norm(tree.states[:n] - target, axis=1)
        np.testing.assert_array_equal(
            parent_states, np.repeat(tree.states[[d_target.argmin()]], c, 0)
        )
        # Hand-computed ends of the held actions: x + u dt hold.
        np.testing.assert_allclose(ends, parent_states + actions * dt * hold, atol=1e-12)
        valid = np.all(np.abs(ends) <= 1.0, axis=1)  # straight lines: the end decides validity
        if not valid.any():
            continue
        gap = np.linalg.norm(ends[:, None] - tree.states[None, :n], axis=2).min(axis=1)
        overshoots += int(not valid[gap.argmax()])
        gap[~valid] = -np.inf
        farthest = gap.argmax()
        np.testing.assert_array_equal(tree.states[n], ends[farthest])
        np.testing.assert_array_equal(tree.actions[n], actions[farthest])
        assert tree.parents[n] == d_target.argmin()
        closest = np.where(valid, np.linalg.norm(ends - target, axis=1), np.inf).argmin()
        disagreements += int(closest != farthest)
        n += 1
    assert n == len(tree) == 60
    assert disagreements > 10, "the rules must differ often for this test to discriminate"
    assert overshoots > 0, "the farthest candidate must sometimes be invalid, and dropped"


@pytest.mark.parametrize("goal_region", [False, True])
def test_goal_bias_selects_near_the_goal(goal_region):
    """With goal bias 1, the goal (or, with ``goal_region``, a point of the goal box) picks the
    node expanded: always the node nearest the goal centre, or varying nodes near the box."""
    model = _Recording(0.1)
    task = _plane_task(goal=(4.0, 4.0), tolerance=2.5)  # the box [1.5, 6.5]^2: out of reach
    planner = BlindRRT(
        model,
        task,
        bounds=_UNIT_SQUARE,
        config=BlindRRTConfig(max_nodes=80, hold_steps=1, goal_bias=1.0, goal_region=goal_region),
        rng=5,
    )
    tree = planner.plan().tree
    n, picks = 1, []
    for parents, _, ends in model.calls:
        nearest_centre = np.linalg.norm(tree.states[:n] - task.goal, axis=1).argmin()
        picks.append(int(np.array_equal(parents[0], tree.states[nearest_centre])))
        n += int(np.any(np.all(np.abs(ends) <= 1.0, axis=1)))
    if goal_region:
        assert 0 < sum(picks) < len(picks)
    else:
        assert all(picks)


# -- the nearest-neighbour index ------------------------------------------------------------------
@pytest.mark.parametrize("leaf_size", [1, 3, 16])
@pytest.mark.parametrize(
    "periodic", [[True, False, False], [True, True, False], [False, False, False]]
)
def test_nearest_index_matches_brute_force_as_it_grows(periodic, leaf_size):
    rng = np.random.default_rng(1)
    periodic = np.array(periodic)
    weights = np.array([0.7, 2.0, 0.0])  # a zero weight: that dimension must be ignored
    index = NearestIndex(weights, periodic, capacity=8, leaf_size=leaf_size)
    points = np.empty((0, 3))
    for _ in range(12):  # batches of uneven size, so leaves split inside and between them
        batch = rng.uniform(-np.pi, np.pi, (int(rng.integers(1, 60)), 3))
        index.add(batch)
        points = np.vstack([points, batch])
        # Queries include angles at and past the seam, and outside [-pi, pi).
        queries = rng.uniform(-np.pi, np.pi, (50, 3))
        queries[:10, 0] = np.pi - rng.uniform(0, 0.01, 10)
        queries[10:20, 0] = -np.pi + rng.uniform(0, 0.01, 10)
        queries[20:25, 0] += 4 * np.pi
        d, i = index.query(queries)
        d_ref, i_ref = _brute_nearest(points, queries, weights, periodic)
        np.testing.assert_allclose(d, d_ref, rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(i, i_ref)
    assert len(index) == points.shape[0]
    assert index.depth >= 3  # it did split, so the search crossed leaves


def test_nearest_index_ties_go_to_the_earliest_point():
    """An untrained model piles branches onto their parents: equal points must not change the
    answer, nor grow the tree without bound."""
    rng = np.random.default_rng(2)
    index = NearestIndex(np.ones(2), np.array([True, False]), leaf_size=4)
    copies = []
    for _ in range(30):
        others = rng.uniform(-3, 3, (int(rng.integers(0, 5)), 2))
        index.add(others)
        copies.append(len(index))
        index.add(np.array([[0.5, 0.5], [0.5, 0.5], [0.5, 0.5]]))
    d, i = index.query(np.array([[0.5, 0.5], [0.5 + 2 * np.pi, 0.5]]))
    np.testing.assert_array_equal(i, [copies[0], copies[0]])
    np.testing.assert_allclose(d, 0.0, atol=1e-12)
    # Copies beyond a leaf's size are not stored, so they do not deepen the tree.
    assert index.depth <= 2 * np.log2(len(index))


def test_nearest_index_wraps_the_seam():
    index = NearestIndex(np.array([1.0, 1.0]), np.array([True, False]))
    index.add(np.array([[np.pi - 0.01, 0.0], [0.5, 0.0]]))
    d, i = index.query(np.array([[-np.pi + 0.01, 0.0]]))
    assert i[0] == 0
    np.testing.assert_allclose(d[0], 0.02, atol=1e-12)


def test_nearest_index_rejects_bad_input():
    with pytest.raises(ValueError, match="empty"):
        NearestIndex(np.ones(2), np.zeros(2, bool)).query(np.zeros((1, 2)))
    with pytest.raises(ValueError, match="weights"):
        NearestIndex(np.array([1.0, -1.0]), np.zeros(2, bool))
    index = NearestIndex(np.ones(2), np.zeros(2, bool))
    index.add(np.zeros(2))
    with pytest.raises(ValueError, match="shape"):
        index.query(np.zeros((1, 3)))
    with pytest.raises(ValueError, match="shape"):
        index.add(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="finite"):
        index.add(np.array([[np.nan, 0.0]]))
    with pytest.raises(ValueError, match="finite"):
        index.query(np.array([[0.0, np.inf]]))
    with pytest.raises(ValueError, match="leaf_size"):
        NearestIndex(np.ones(2), np.zeros(2, bool), leaf_size=0)


# -- goals, validity, the path ---------------------------------------------------------------------
@pytest.fixture(scope="module")
def mountain_car_plan():
    plant, task = rompla.make("mountain-car")
    planner = BlindRRT.for_plant(
        TrueModel.of_plant(plant), plant, task, config=BlindRRTConfig(max_nodes=3000), rng=0
    )
    return plant, task, planner.plan()


def test_mountain_car_reaches_goal_and_replays_on_the_plant(mountain_car_plan):
    plant, task, result = mountain_car_plan
    assert result.reached_goal
    assert task.is_goal(result.states[-1])
    assert not np.any(task.is_goal(result.states[:-1])), "the branch is cut at the first goal"
    k = result.actions.shape[0]
    assert result.states.shape == (k + 1, 2) and result.duration_s == k * plant.dt
    np.testing.assert_array_equal(result.states[0], task.start)
    np.testing.assert_allclose(result.final_distance, task.distance(result.states[-1]))
    plant.reset(task.start)
    replay = [plant.state]
    for action in result.actions:
        replay.append(plant.step(action)[0])
    replay = np.array(replay)
    np.testing.assert_allclose(replay, result.states, rtol=0, atol=1e-9)
    assert task.is_goal(replay[-1])


def test_tree_edges_chain_into_the_path(mountain_car_plan):
    _, _, result = mountain_car_plan
    tree = result.tree
    assert tree.parents[0] == -1 and np.all(tree.parents[1:] < np.arange(1, len(tree)))
    path = tree.path_to(len(tree) - 1)
    states = np.vstack([tree.states[:1]] + [tree.edge(i)[1:] for i in path[1:]])
    np.testing.assert_array_equal(states, result.states)


def test_branches_leaving_the_valid_region_are_dropped():
    """A 1-D integrator on [-1, 1] sampled in [-10, 10]: most branches run off the edge."""
    config = BlindRRTConfig(n_candidates=4, hold_steps=4, max_nodes=300, goal_bias=0.0)
    result = _plane_planner(config, task=_plane_task(goal=(9.0, 9.0)), rng=2).plan()
    assert not result.reached_goal  # the goal lies outside the valid region
    tree = result.tree
    inside = np.all(np.abs(tree.states) <= 1.0, axis=1)
    assert inside.all()
    for i in range(1, len(tree)):
        assert np.all(np.abs(tree.edge(i)) <= 1.0)
    # The tree pushed against the boundary, so branches were tried and dropped there.
    assert result.iterations > result.n_nodes - 1
    assert np.abs(tree.states).max() > 0.9
    # Without a goal, the path ends at the node nearest it.
    nearest = np.argmin(np.linalg.norm(tree.states - [9.0, 9.0], axis=1))
    np.testing.assert_array_equal(result.states[-1], tree.states[nearest])


def test_a_tree_that_cannot_grow_stops():
    """A model whose every prediction is invalid (NaN): no branch leaves the start, and the
    tree gives up after ``ATTEMPTS_PER_NODE`` expansions per node of its budget instead of
    trying for ever."""
    broken = TrueModel(
        lambda x, u: np.full_like(x, np.nan),
        state_dim=2,
        action_dim=2,
        dt=0.1,
        periodic=np.zeros(2, bool),
    )
    config = BlindRRTConfig(n_candidates=2, max_nodes=20, batch_size=4)
    plan = BlindRRT(broken, _plane_task(), bounds=_UNIT_SQUARE, config=config, rng=0).plan()
    assert plan.n_nodes == 1 and plan.actions.shape == (0, 2) and not plan.reached_goal
    assert plan.iterations == ATTEMPTS_PER_NODE * 20


def test_cartpole_nodes_stay_on_the_rail():
    plant, task = rompla.make("cartpole-swingup")
    planner = BlindRRT.for_plant(
        TrueModel.cartpole(plant),
        plant,
        task,
        config=BlindRRTConfig(max_nodes=300, batch_size=8),
        rng=0,
    )
    tree = planner.plan().tree
    assert plant.is_valid(tree.states).all()
    assert all(plant.is_valid(tree.edge(i)).all() for i in range(1, len(tree)))
    assert np.all(np.abs(tree.states[:, 0]) <= np.pi)


def test_start_in_goal_is_an_empty_plan():
    task = _plane_task(goal=(0.0, 0.0))
    result = _plane_planner(BlindRRTConfig(), task=task).plan()
    assert result.reached_goal and result.actions.shape == (0, 2) and result.n_nodes == 1


def test_same_seed_same_plan_and_callback():
    config = BlindRRTConfig(max_nodes=400, hold_steps=(2, 5), batch_size=4, callback_every=50)
    calls = []
    a = _plane_planner(config, rng=11).plan(
        callback=lambda i, p: calls.append((i, p.n_nodes, p.best_distance))
    )
    b = _plane_planner(config, rng=11).plan()
    c = _plane_planner(config, rng=12).plan()
    np.testing.assert_array_equal(a.tree.states, b.tree.states)
    np.testing.assert_array_equal(a.actions, b.actions)
    assert a.iterations == b.iterations
    assert not np.array_equal(a.tree.states[: len(c.tree)], c.tree.states[: len(a.tree)])
    # Batches of 4 iterations: one call at the first batch end at or past each multiple of 50,
    # telling the distance of the node then nearest the goal.
    expected = [-(-50 * k // 4) * 4 for k in range(1, a.iterations // 50 + 1)]
    assert [i for i, _, _ in calls] == [e for e in expected if e <= a.iterations]
    for _, n, best in calls:
        assert best == pytest.approx(np.min(_plane_task().distance(a.tree.states[:n])))


def test_time_limit_stops_planning():
    config = BlindRRTConfig(max_nodes=10**6, max_time_s=0.2)
    result = _plane_planner(config).plan()
    assert not result.reached_goal and result.wall_s < 1.0 and result.n_nodes < 10**6


# -- bad input ------------------------------------------------------------------------------------
@pytest.mark.parametrize(
    "start", [np.zeros(3), np.array([np.nan, 0.0]), np.array([0.0, 2.0]), np.zeros((1, 2))]
)
def test_bad_start_raises(start):
    with pytest.raises(ValueError, match="start"):
        _plane_planner(BlindRRTConfig()).plan(start)


@pytest.mark.parametrize(
    "options",
    [
        {"n_candidates": 0},
        {"hold_steps": 0},
        {"hold_steps": ()},
        {"hold_steps": 2.5},
        {"max_nodes": 1},
        {"goal_bias": 1.5},
        {"goal_bias": -0.1},
        {"max_time_s": 0.0},
        {"batch_size": 0},
        {"callback_every": 0},
    ],
)
def test_bad_config_raises(options):
    with pytest.raises(ValueError, match=r"BlindRRTConfig|hold_steps"):
        BlindRRTConfig(**options)


def test_bad_bounds_raise():
    ok = {
        "action_low": -np.ones(2),
        "action_high": np.ones(2),
        "state_low": -np.ones(2),
        "state_high": np.ones(2),
    }
    for key, value, match in [
        ("action_low", -np.ones(3), "one shape"),
        ("action_high", -2 * np.ones(2), "action_low must not exceed action_high"),
        ("action_high", [1.0, np.inf], "action bounds must be finite"),
        ("state_low", np.array([np.nan, 0.0]), "must not be NaN"),
        ("state_high", -2 * np.ones(2), "state_low must not exceed state_high"),
    ]:
        with pytest.raises(ValueError, match=match):
            Bounds(**{**ok, key: value})
    model, task = _integrator(), _plane_task()
    one_action = Bounds(-np.ones(1), np.ones(1), -np.ones(2), np.ones(2))
    with pytest.raises(ValueError, match="for 2 states and 1 actions, expected 2 and 2"):
        BlindRRT(model, task, bounds=one_action)
    with pytest.raises(ValueError, match="state dimensions"):
        BlindRRT(TrueModel.of_plant(rompla.make("cartpole-swingup")[0]), task, bounds=_UNIT_SQUARE)


# -- the benchmark's plumbing ---------------------------------------------------------------------
def test_planner_bench_runs_without_ompl_and_formats():
    from rompla.bench import planner as bench

    result = bench.run(trials=1, time_limit=0.3, starts_x=(0.0,), planners=())
    row = result["results"]["x0=0"]["Blind-RRT"]["summary"]
    assert row["trials"] == 1 and 0 <= row["successes"] <= 1
    assert result["ompl"] == "not requested"
    assert "Blind-RRT" in bench.format_table(result)
    rates = bench.expansion_rates(sizes=(300,), measure=300)
    assert rates["expansions_per_s"][300] > 0
    assert "expansions/s" in bench.format_table(rates)


def test_a_growing_tree_keeps_its_time_slices_and_equals_plan():
    """A tree grown slice by slice is the tree ``plan`` grows (same seed); a slice starts no
    batch that would not fit before its end by the longest batch so far (a slow model)."""
    import time

    plant, task = rompla.make("mountain-car")
    true = TrueModel.of_plant(plant)
    config = BlindRRTConfig(hold_steps=4, max_nodes=3000, batch_size=4, goal_bias=0.2)
    planned = BlindRRT.for_plant(true, plant, task, config=config, rng=5).plan()
    growth = BlindRRT.for_plant(true, plant, task, config=config, rng=5).growth(task.start)
    while not growth.done:
        growth.grow()
    assert planned.reached_goal
    np.testing.assert_array_equal(growth.result().states, planned.states)

    class Slow:
        def __init__(self, model):
            self.model = model
            self.state_dim, self.action_dim, self.dt = 2, 1, 1.0
            self.periodic = model.periodic

        def predict_held(self, states, actions, steps):
            time.sleep(0.005)
            return self.model.predict_held(states, actions, steps)

    growth = BlindRRT.for_plant(Slow(true), plant, task, config=config, rng=5).growth(task.start)
    growth.grow(until=time.perf_counter() - 1.0)  # no time: no batch
    assert growth.iterations == 0
    growth.grow()  # one batch, >= 5 ms
    assert growth.iterations == 4
    start = time.perf_counter()
    growth.grow(until=start + 0.05)
    assert 4 < growth.iterations <= 4 + 4 * 10  # at most 10 batches of >= 5 ms in 50 ms
    # the last batch began at least the longest batch before the end: it ends by then plus
    # whatever it took beyond the longest before it
    assert time.perf_counter() <= start + 0.05 + growth._longest
