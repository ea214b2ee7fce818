"""Small helpers shared across rompla: random generators, input checks, angle wrapping."""

from __future__ import annotations

import numpy as np

__all__ = ["as_rng", "check_finite", "uniform", "wrap_angles"]


def as_rng(rng: np.random.Generator | int | None) -> np.random.Generator:
    """A ``numpy.random.Generator`` from a seed, a generator (returned as is) or None."""
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None or isinstance(rng, (int, np.integer)):
        return np.random.default_rng(rng)
    raise ValueError(
        f"rng must be a numpy Generator, an int seed or None, got {type(rng).__name__}"
    )


def uniform(
    rng: np.random.Generator,
    low: np.ndarray | float,
    high: np.ndarray | float,
    size: int | tuple[int, ...] | None = None,
) -> np.ndarray:
    """``rng.uniform(low, high, size)``, the same doubles from the same generator state, without
    NumPy's path for array bounds, which costs ten times the draw on the planner's small
    batches (NumPy's own arithmetic: ``low + (high - low) * random()``)."""
    low, high = np.asarray(low, dtype=float), np.asarray(high, dtype=float)
    if size is None:
        size = np.broadcast_shapes(low.shape, high.shape)
    return low + (high - low) * rng.random(size)


def check_finite(array: np.ndarray, what: str) -> None:
    """Raise ``ValueError`` naming ``what`` if ``array`` holds NaN or inf."""
    if not np.all(np.isfinite(array)):
        raise ValueError(
            f"{what} must be finite, got NaN or inf in {np.asarray(array).tolist()!r:.200}"
        )


def wrap_angles(states: np.ndarray, periodic: np.ndarray) -> np.ndarray:
    """Copy of ``states`` (..., n) with the ``periodic`` dimensions wrapped into [-pi, pi)."""
    out = np.array(states, dtype=float, copy=True)
    if np.any(periodic):
        out[..., periodic] = (out[..., periodic] + np.pi) % (2 * np.pi) - np.pi
    return out
