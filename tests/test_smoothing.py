"""Trajectory smoothing: constrained least-squares polynomial fits (section V-B-1)."""

import numpy as np
import pytest

from rompla.control.smoothing import default_order, polynomial_basis, smooth


def _roughness(states: np.ndarray) -> np.ndarray:
    """Total variation of the second differences, per dimension."""
    return np.abs(np.diff(states, n=2, axis=0)).sum(axis=0)


@pytest.mark.parametrize("n_points, order", [(11, 5), (51, 40), (201, 180)])
def test_polynomials_up_to_the_order_are_reproduced(n_points, order):
    rng = np.random.default_rng(0)
    times = np.sort(rng.uniform(0.0, 3.0, n_points))
    times[0], times[-1] = 0.0, 3.0
    s = (times - 1.5) / 1.5
    coefficient = np.arange(order + 1)
    # order-`order` polynomials in a well-scaled form (Chebyshev-like, values O(1) on [0, 3])
    exact = np.stack(
        [
            np.polynomial.chebyshev.chebval(s, rng.normal(size=order + 1) / (1.0 + coefficient)),
            1.0 - 2.0 * times + 0.25 * times**3,
        ],
        axis=1,
    )
    np.testing.assert_allclose(smooth(times, exact, order=order), exact, rtol=0, atol=1e-9)


def test_basis_is_orthonormal_even_at_orders_near_the_number_of_points():
    q = polynomial_basis(np.linspace(0.0, 2.0, 101), 90)
    np.testing.assert_allclose(q.T @ q, np.eye(91), atol=1e-12)


def test_end_points_are_kept_exactly_and_noise_is_smoothed():
    rng = np.random.default_rng(1)
    times = np.linspace(0.0, 2.0, 101)
    clean = np.stack([np.sin(3 * times), np.cos(times), times**2], axis=1)
    noisy = clean + rng.normal(0.0, 0.05, clean.shape)
    out = smooth(times, noisy)
    np.testing.assert_array_equal(out[0], noisy[0])
    np.testing.assert_array_equal(out[-1], noisy[-1])
    # the default order (80 % of K) already removes part of the roughness; a low order most of it
    assert np.all(_roughness(out) < 0.8 * _roughness(noisy))
    low = smooth(times, noisy, order=10)
    assert np.all(_roughness(low) < 0.1 * _roughness(noisy))
    # and a smooth fit is closer to the clean signal than the data, away from the pinned ends
    inner = slice(5, -5)
    assert np.sqrt(np.mean((low[inner] - clean[inner]) ** 2)) < 0.6 * 0.05


def test_the_fit_is_the_constrained_least_squares_optimum():
    """Oracle: the KKT system of min ||V a - y||^2 s.t. V[ends] a = y[ends] in monomials."""
    rng = np.random.default_rng(2)
    times = np.linspace(0.0, 1.0, 15)
    y = rng.normal(size=(15, 1))
    order = 4
    v = np.vander(times, order + 1, increasing=True)
    c = v[[0, -1]]
    kkt = np.block([[2 * v.T @ v, c.T], [c, np.zeros((2, 2))]])
    rhs = np.concatenate([2 * v.T @ y[:, 0], y[[0, -1], 0]])
    a = np.linalg.solve(kkt, rhs)[: order + 1]
    np.testing.assert_allclose(smooth(times, y, order=order)[:, 0], v @ a, atol=1e-10)


def test_angles_crossing_pi_are_smoothed_without_a_jump():
    rng = np.random.default_rng(3)
    times = np.linspace(0.0, 1.0, 61)
    unwrapped = np.pi - 0.6 + 1.2 * times + rng.normal(0.0, 0.02, times.size)
    wrapped = (unwrapped + np.pi) % (2 * np.pi) - np.pi
    states = np.stack([wrapped, times], axis=1)
    out = smooth(times, states, order=8, periodic=np.array([True, False]))
    assert np.all((out[:, 0] >= -np.pi) & (out[:, 0] < np.pi))
    step = (np.diff(out[:, 0]) + np.pi) % (2 * np.pi) - np.pi
    assert np.max(np.abs(step)) < 0.1  # smooth through +-pi, no 2 pi jump through zero
    assert np.all(np.abs(out[:, 0]) > 2.0)  # stays on the far side of the circle
    np.testing.assert_array_equal(out[[0, -1]], states[[0, -1]])
    # the same as fitting the unwrapped angle and wrapping the result
    ref = smooth(times, np.stack([np.unwrap(wrapped), times], axis=1), order=8)
    np.testing.assert_allclose(
        (out[1:-1, 0] - ref[1:-1, 0] + np.pi) % (2 * np.pi) - np.pi, 0.0, atol=1e-9
    )


def test_default_order_follows_the_papers_rule():
    assert default_order(101) == 80
    assert default_order(5) == 3
    for n in range(4, 300):
        k = n - 1
        assert 2 <= default_order(n) <= k - 1


@pytest.mark.parametrize("n", [1, 2, 3])
def test_tiny_trajectories_are_returned_as_is(n):
    times = np.arange(n, dtype=float)
    states = np.arange(2 * n, dtype=float).reshape(n, 2) ** 2
    out = smooth(times, states)
    np.testing.assert_array_equal(out, states)
    assert out is not states


def test_bad_input():
    t = np.linspace(0, 1, 10)
    x = np.zeros((10, 2))
    with pytest.raises(ValueError, match="states must have shape"):
        smooth(t, np.zeros((9, 2)))
    with pytest.raises(ValueError, match="times must have shape"):
        smooth(t[:, None], x)
    with pytest.raises(ValueError, match="strictly increasing"):
        smooth(t[::-1], x)
    with pytest.raises(ValueError, match="finite"):
        smooth(t, np.where(np.eye(10, 2) > 0, np.nan, 0.0))
    with pytest.raises(ValueError, match="order"):
        smooth(t, x, order=10)
    with pytest.raises(ValueError, match="order"):
        smooth(t, x, order=0)
    with pytest.raises(ValueError, match="order"):
        smooth(t, x, order=2.5)
    with pytest.raises(ValueError, match="periodic"):
        smooth(t, x, periodic=[True])
