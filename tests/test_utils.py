import numpy as np
import pytest

from rompla.utils import uniform


@pytest.mark.parametrize(
    ("low", "high", "size"),
    [
        (np.array([-1.0, 0.0, 2.0]), np.array([1.0, 5.0, 2.5]), (7, 3)),
        (np.array([-1.0, 0.0]), np.array([1.0, 5.0]), None),
        (-2.0, 3.0, (4, 5)),
        (np.array([[-1.0], [0.0]]), 1.0, (3, 2, 4)),
        (0.0, 1.0, None),
    ],
)
def test_uniform_draws_numpys_doubles_from_the_same_state(low, high, size):
    """Oracle: ``Generator.uniform`` itself, bit for bit; the generator left in the same state."""
    a, b = np.random.default_rng(5), np.random.default_rng(5)
    for _ in range(3):
        mine, numpys = uniform(a, low, high, size), b.uniform(low, high, size)
        assert np.shape(mine) == np.shape(numpys)
        np.testing.assert_array_equal(mine, numpys)
    assert a.random() == b.random()
