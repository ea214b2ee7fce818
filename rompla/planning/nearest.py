"""Nearest-neighbour search under a weighted metric with wrapped angles.

The metric is ``d(a, b) = || w * wrap(a - b) ||``, the one :meth:`rompla.task.Task.distance` uses.
Points are stored in weight-scaled coordinates, where the metric is plain Euclidean and each angle
lives on a circle of circumference ``2 pi w``: exactly the torus ``scipy.spatial.cKDTree`` searches
with its ``boxsize`` option.  With a single angle (the cart-pole's, a pendulum's) a plain tree is
searched instead, about twice as fast, and a query whose nearest point is farther than its
distance to the seam of the circle is searched once more shifted by one period: across the seam
is the only place a nearer point can be.  The points added since the last build are searched by
compiled brute force, and the k-d tree is rebuilt once they outnumber ``tail_factor * sqrt(n)``:
a tail growing with ``n`` itself (rebuilding at each doubling) would make every query O(n), while
a ``sqrt(n)`` tail balances its O(sqrt n) brute-force scan against the O(sqrt(n) log n) amortised
rebuild cost per point.
"""

from __future__ import annotations

import numpy as np
from numba import njit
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
        min_brute: int = 128,
        tail_factor: float = 2.0,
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
        # With one angle the tree is plain and its seam is searched by hand (``_query_tree``);
        # with more, the tree is a torus.
        angles = np.flatnonzero(self._wrapped)
        self._seam = int(angles[0]) if angles.size == 1 else None
        self._torus = self._box if angles.size > 1 else None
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
        # copy_data: the preallocated buffer is overwritten when it grows.
        self._tree = cKDTree(self._points[: self._n], boxsize=self._torus, copy_data=True)
        self._n_indexed = self._n
        self.n_rebuilds += 1

    def _brute(self, queries: np.ndarray, start: int) -> tuple[np.ndarray, np.ndarray]:
        dist, idx = _brute_nearest(queries, self._points[start : self._n], self._box)
        return dist, idx + start

    def _query_tree(self, queries: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        dist, idx = self._tree.query(queries)
        if self._seam is None:
            return dist, idx  # no angle, or a torus tree
        k = self._seam
        period = self._box[k]
        angle = queries[:, k]
        seam = np.minimum(angle, period - angle)
        again = np.flatnonzero(seam < dist)
        if again.size:
            shifted = queries[again].copy()
            shifted[:, k] += np.where(angle[again] < period / 2, period, -period)
            d2, i2 = self._tree.query(shifted)
            closer = d2 < dist[again]
            dist[again[closer]], idx[again[closer]] = d2[closer], i2[closer]
        return dist, idx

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
        dist, idx = self._query_tree(queries)
        if self._n > self._n_indexed:
            recent_dist, recent_idx = self._brute(queries, self._n_indexed)
            closer = recent_dist < dist
            dist = np.where(closer, recent_dist, dist)
            idx = np.where(closer, recent_idx, idx)
        return np.asarray(dist, dtype=float), np.asarray(idx, dtype=np.intp)


@njit(cache=True)
def _brute_nearest(queries, points, box):
    """Nearest of ``points`` (m, d) to each query (q, d) on the torus ``box`` (0: not periodic).

    Compiled because the planners query a few hundred recent points per call many thousand
    times, where numpy's (q, m, d) temporaries cost more than the arithmetic.
    """
    q, m, d = queries.shape[0], points.shape[0], points.shape[1]
    dist = np.empty(q)
    idx = np.empty(q, dtype=np.intp)
    for i in range(q):
        best, arg = np.inf, 0
        for j in range(m):
            sq = 0.0
            for k in range(d):
                diff = abs(queries[i, k] - points[j, k])
                if box[k] > 0.0 and box[k] - diff < diff:
                    diff = box[k] - diff
                sq += diff * diff
            if sq < best:
                best, arg = sq, j
        dist[i], idx[i] = np.sqrt(best), arg
    return dist, idx
