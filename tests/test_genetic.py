"""The genetic optimizer: ask/tell over a bounded box of any shape."""

import numpy as np
import pytest

from rompla.control.genetic import GeneticConfig, GeneticOptimizer


def sphere(center):
    center = np.asarray(center, float)

    def cost(x):
        return np.sum((x - center) ** 2, axis=tuple(range(1, x.ndim)))

    return cost


@pytest.mark.parametrize(
    "shape, crossover", [((1,), "blend"), ((3,), "blend"), ((4, 2), "blend"), ((3,), "uniform")]
)
def test_minimises_a_shifted_quadratic(shape, crossover):
    center = np.linspace(-0.8, 1.7, int(np.prod(shape))).reshape(shape)
    config = GeneticConfig(crossover=crossover, mutation_decay=0.95, max_generations=150)
    opt = GeneticOptimizer(-5.0, 5.0, shape=shape, config=config, rng=0)
    result = opt.optimize(sphere(center)).result
    assert result.x_best.shape == shape
    np.testing.assert_allclose(result.x_best, center, atol=0.05)
    assert result.f_best == pytest.approx(sphere(center)(result.x_best[None])[0])
    assert result.generations == 150 and result.evaluations == 150 * 24
    assert opt.stop() == {"maxiter": 150}


def test_sphere_minimum_at_zero_with_array_bounds():
    lower, upper = np.array([-1.0, -2.0, -3.0]), np.array([2.0, 1.0, 0.5])
    opt = GeneticOptimizer(lower, upper, config=GeneticConfig(mutation_decay=0.9), rng=1)
    result = opt.optimize(sphere(np.zeros(3)), generations=80).result
    assert result.f_best < 1e-4


def test_stays_in_bounds_and_finds_a_minimum_on_the_boundary():
    lower, upper = np.array([-1.0, 0.0]), np.array([1.0, 0.5])
    opt = GeneticOptimizer(
        lower, upper, config=GeneticConfig(mutation_scale=0.5, population=16), rng=2
    )
    for _ in range(60):
        x = opt.ask()
        assert x.shape == (16, 2)
        assert np.all((x >= lower) & (x <= upper))
        opt.tell(x, x @ np.array([1.0, -1.0]))  # minimum at the corner (-1, 0.5)
    np.testing.assert_allclose(opt.result.x_best, [-1.0, 0.5], atol=0.02)


def test_elitism_makes_the_generation_best_non_increasing():
    rng = np.random.default_rng(3)
    weights = rng.uniform(0.5, 2.0, 6)

    def rastrigin(x):
        return np.sum(weights * (x**2 - np.cos(2 * np.pi * x)), axis=1)

    opt = GeneticOptimizer(
        -3.0, 3.0, shape=(6,), config=GeneticConfig(elite=1, mutation_scale=0.2), rng=4
    )
    best = []
    for _ in range(40):
        x = opt.ask()
        costs = rastrigin(x)
        opt.tell(x, costs)
        best.append(costs.min())
    assert np.all(np.diff(best) <= 0)
    assert best[-1] < best[0]
    assert opt.result.f_best == best[-1]


def test_deterministic_for_a_seed():
    def run(seed):
        opt = GeneticOptimizer(-1.0, 1.0, shape=(2, 3), rng=seed)
        opt.optimize(sphere(np.full((2, 3), 0.3)), generations=5)
        return opt.ask(), opt.result

    (xa, ra), (xb, rb), (xc, _) = run(7), run(7), run(8)
    np.testing.assert_array_equal(xa, xb)
    np.testing.assert_array_equal(ra.x_best, rb.x_best)
    assert not np.array_equal(xa, xc)


def test_warm_starts():
    opt = GeneticOptimizer(
        [-2.0, -2.0], [2.0, 2.0], config=GeneticConfig(population=10, elite=2), rng=5
    )
    # a mean opens the first generation, the others around it
    x = opt.reset(mean=[1.0, -1.0]).ask()
    np.testing.assert_array_equal(x[0], [1.0, -1.0])
    assert np.all(np.abs(x - [1.0, -1.0]) < 2.0)
    # an evaluated population (e.g. shifted from the last control step): its best survive
    previous = np.linspace(-1.5, 1.5, 20).reshape(10, 2)
    costs = np.arange(10.0)[::-1]
    x = opt.reset(candidates=previous, costs=costs).ask()
    np.testing.assert_array_equal(x[:2], previous[[9, 8]])
    assert opt.result.x_best is None and opt.result.generations == 0
    # candidates without costs (e.g. the last action) close the first generation, clipped
    x = opt.reset(candidates=np.array([[0.25, 0.75], [3.0, -1.0]])).ask()
    np.testing.assert_array_equal(x[-2:], [[0.25, 0.75], [2.0, -1.0]])
    assert np.all((x >= -2.0) & (x <= 2.0))
    opt.tell(x, np.zeros(10))
    assert opt.stop() == {"tolfun": 1e-12}
    gen_x, gen_c = opt.last_generation
    np.testing.assert_array_equal(gen_x, x)
    np.testing.assert_array_equal(gen_c, np.zeros(10))


@pytest.mark.parametrize("floor", [None, 0.001])
def test_a_mutation_floor_spreads_each_childs_step_over_the_decades(floor):
    """Copies of one parent, every gene mutated: a child's RMS step over its 2,000 genes is its
    own scale times the width, all at ``mutation_scale`` without a floor, log-uniform between
    floor and scale with one."""
    config = GeneticConfig(
        population=400, elite=0, crossover_rate=0.0, mutation_rate=1.0, mutation_floor=floor
    )
    opt = GeneticOptimizer(-100.0, 100.0, shape=(2000,), config=config, rng=7)
    parent = np.zeros((400, 2000))
    kids = opt.reset(candidates=parent, costs=np.arange(400.0)).ask()
    # steps of 0.2-20 in a box of +-100: a reflection is a 5-sigma event at the largest scale
    scale = np.sqrt(np.mean(kids**2, axis=1)) / 200.0
    if floor is None:
        np.testing.assert_allclose(scale, 0.1, rtol=0.1)
    else:
        decades = np.log10(scale / 0.1) / np.log10(floor / 0.1)  # uniform on [0, 1]
        assert decades.min() > -0.05 and decades.max() < 1.05
        counts = np.histogram(np.clip(decades, 0, 1), bins=4, range=(0, 1))[0]
        assert np.all(np.abs(counts - 100) < 35), counts


def test_non_finite_costs_rank_last():
    opt = GeneticOptimizer(
        -1.0, 1.0, shape=(1,), config=GeneticConfig(population=4, elite=1), rng=6
    )
    x = opt.ask()
    opt.tell(x, np.array([np.nan, 3.0, np.inf, 5.0]))
    assert opt.result.f_best == 3.0
    np.testing.assert_array_equal(opt.ask()[0], x[1])


def test_bad_arguments():
    with pytest.raises(ValueError, match="strictly below"):
        GeneticOptimizer([0.0, 1.0], [1.0, 1.0])
    with pytest.raises(ValueError, match="broadcast"):
        GeneticOptimizer(np.zeros(2), np.ones(3))
    with pytest.raises(ValueError, match="broadcast"):
        GeneticOptimizer(np.zeros(2), np.ones(2), shape=(3,))
    with pytest.raises(ValueError, match="finite"):
        GeneticOptimizer([0.0, -np.inf], [1.0, 1.0])
    with pytest.raises(ValueError, match="population"):
        GeneticConfig(population=1)
    with pytest.raises(ValueError, match="elite"):
        GeneticConfig(population=4, elite=4)
    with pytest.raises(ValueError, match="crossover"):
        GeneticConfig(crossover="one-point")
    with pytest.raises(ValueError, match="mutation_rate"):
        GeneticConfig(mutation_rate=2.0)
    with pytest.raises(ValueError, match="max_generations"):
        GeneticConfig(max_generations=0)
    with pytest.raises(ValueError, match="mutation_floor"):
        GeneticConfig(mutation_floor=0.2)  # above mutation_scale
    with pytest.raises(ValueError, match="GeneticConfig"):
        GeneticOptimizer(0.0, 1.0, config={"population": 4})
    opt = GeneticOptimizer(np.zeros(2), np.ones(2), config=GeneticConfig(population=4))
    with pytest.raises(ValueError, match="population must have shape"):
        opt.tell(np.zeros((4, 3)), np.zeros(4))
    with pytest.raises(ValueError, match="costs must have shape"):
        opt.tell(np.zeros((4, 2)), np.zeros(5))
    with pytest.raises(ValueError, match="candidates must have shape"):
        opt.reset(candidates=np.zeros(3))
    with pytest.raises(ValueError, match="at most population"):
        opt.reset(candidates=np.zeros((5, 2)))
    with pytest.raises(ValueError, match="without candidates"):
        opt.reset(costs=np.zeros(4))
    with pytest.raises(ValueError, match="generations"):
        opt.optimize(lambda x: x.sum(1))
