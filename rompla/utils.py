"""Small helpers shared across rompla: random generators, input checks, angle wrapping."""

from __future__ import annotations

import numpy as np

__all__ = ["as_rng", "check_finite", "wrap_angles"]


def as_rng(rng: np.random.Generator | int | None) -> np.random.Generator:
    """A ``numpy.random.Generator`` from a seed, a generator (returned as is) or None."""
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None or isinstance(rng, (int, np.integer)):
        return np.random.default_rng(rng)
    raise ValueError(
        f"rng must be a numpy Generator, an int seed or None, got {type(rng).__name__}"
    )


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
