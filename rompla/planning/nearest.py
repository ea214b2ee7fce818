"""Nearest-neighbour search under a weighted metric with wrapped angles.

The metric is ``d(a, b) = || w * wrap(a - b) ||``, the one :meth:`rompla.task.Task.distance` uses.
Points are stored in weight-scaled coordinates, where the metric is plain Euclidean and each angle
lives on a circle of circumference ``2 pi w``: exactly the torus ``scipy.spatial.cKDTree`` searches
with its ``boxsize`` option.  The points added since the last build are searched by vectorised
brute force, and the k-d tree is rebuilt once they outnumber ``tail_factor * sqrt(n)``: a tail
growing with ``n`` itself (rebuilding at each doubling) would make every query O(n), while a
``sqrt(n)`` tail balances its O(sqrt n) brute-force scan against the O(sqrt(n) log n) amortised
rebuild cost per point.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

__all__ = ["NearestIndex"]


class NearestIndex:
    """A growing set of points with batched nearest-neighbour queries.

    Args:
        weights: metric weights, shape (nx,), each >= 0.
        periodic: bool, shape (nx,): dimensions wrapped with period ``2 pi``.
        capacity: initial storage, in points (grows by doubling).
        min_brute: the recent, unindexed points are searched by brute force until there are more
            than ``max(min_brute, tail_factor * sqrt(n_indexed))`` of them.
        tail_factor: see ``min_brute``.

    Raises:
        ValueError: bad shapes, negative weights or non-positive sizes.
    """

    def __init__(
        self,
        weights: np.ndarray,
        periodic: np.ndarray,
        *,
        capacity: int = 1024,
        min_brute: int = 256,
        tail_factor: float = 4.0,
    ) -> None:
        weights = np.asarray(weights, dtype=float)
        periodic = np.asarray(periodic, dtype=bool)
        if weights.ndim != 1 or periodic.shape != weights.shape:
            raise ValueError(
                f"weights and periodic must have the same shape (nx,), got {weights.shape} "
                f"and {periodic.shape}"
            )
        if not np.all(np.isfinite(weights)) or np.any(weights < 0):
            raise ValueError(f"weights must be finite and >= 0, got {weights.tolist()}")
        if capacity < 1 or min_brute < 1 or not tail_factor > 0:
            raise ValueError(
                "need capacity >= 1, min_brute >= 1 and tail_factor > 0, got "
                f"{capacity}, {min_brute}, {tail_factor}"
            )
        self.weights = weights
        self.periodic = periodic
        self.min_brute = int(min_brute)
        self.tail_factor = float(tail_factor)
        # The torus period of each scaled periodic dimension; 0 means "not periodic" to cKDTree.
        self._box = np.where(periodic, 2 * np.pi * weights, 0.0)
        self._wrapped = periodic & (self._box > 0)
        self._points = np.empty((capacity, weights.size))
        self._n = 0
        self._n_indexed = 0
        self._tree: cKDTree | None = None
        self.n_rebuilds = 0

    def __len__(self) -> int:
        return self._n

    @property
    def dim(self) -> int:
        return self.weights.size

    def _scale(self, states: np.ndarray) -> np.ndarray:
        """States (..., nx) in scaled coordinates, periodic ones in ``[0, box)``."""
        scaled = np.asarray(states, dtype=float) * self.weights
        if np.any(self._wrapped):
            box = self._box[self._wrapped]
            wrapped = np.mod(scaled[..., self._wrapped], box)
            # np.mod can round up to the period itself, which cKDTree rejects.
            scaled[..., self._wrapped] = np.where(wrapped >= box, 0.0, wrapped)
        return scaled

    def add(self, states: np.ndarray) -> None:
        """Append points, shape (m, nx) or (nx,)."""
        scaled = np.atleast_2d(self._scale(states))
        if scaled.shape[1] != self.dim:
            raise ValueError(f"points must have shape (m, {self.dim}), got {np.shape(states)}")
        m = scaled.shape[0]
        if self._n + m > self._points.shape[0]:
            grown = np.empty((max(2 * self._points.shape[0], self._n + m), self.dim))
            grown[: self._n] = self._points[: self._n]
            self._points = grown
        self._points[self._n : self._n + m] = scaled
        self._n += m
        tail = max(self.min_brute, self.tail_factor * np.sqrt(self._n_indexed))
        if self._n - self._n_indexed > tail:
            self._rebuild()

    def _rebuild(self) -> None:
        box = self._box if np.any(self._wrapped) else None
        # copy_data: the preallocated buffer is overwritten when it grows.
        self._tree = cKDTree(self._points[: self._n], boxsize=box, copy_data=True)
        self._n_indexed = self._n
        self.n_rebuilds += 1

    def _brute(self, queries: np.ndarray, start: int) -> tuple[np.ndarray, np.ndarray]:
        diff = queries[:, None, :] - self._points[None, start : self._n, :]
        if np.any(self._wrapped):
            box = self._box[self._wrapped]
            d = np.abs(diff[..., self._wrapped])
            diff[..., self._wrapped] = np.minimum(d, box - d)
        sq = np.einsum("qnd,qnd->qn", diff, diff)
        best = np.argmin(sq, axis=1)
        return np.sqrt(sq[np.arange(queries.shape[0]), best]), best + start

    def query(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Nearest stored point of each query.

        Args:
            states: queries, shape (q, nx).

        Returns:
            ``(distances, indices)``, each shape (q,), indices in insertion order.

        Raises:
            ValueError: the index is empty or the queries have the wrong shape.
        """
        if self._n == 0:
            raise ValueError("query on an empty NearestIndex")
        states = np.asarray(states, dtype=float)
        if states.ndim != 2 or states.shape[1] != self.dim:
            raise ValueError(f"queries must have shape (q, {self.dim}), got {states.shape}")
        queries = self._scale(states)
        if self._tree is None:
            return self._brute(queries, 0)
        dist, idx = self._tree.query(queries)
        if self._n > self._n_indexed:
            recent_dist, recent_idx = self._brute(queries, self._n_indexed)
            closer = recent_dist < dist
            dist = np.where(closer, recent_dist, dist)
            idx = np.where(closer, recent_idx, idx)
        return np.asarray(dist, dtype=float), np.asarray(idx, dtype=np.intp)
