"""Nearest-neighbour search under a weighted metric with wrapped angles.

The metric is ``d(a, b) = || w * wrap(a - b) ||``, the one :meth:`rompla.tasks.task.Task.distance`
uses.
Points are stored in weight-scaled coordinates, where the metric is Euclidean and each angle lives
on a circle of circumference ``2 pi w``.  They are kept in a compiled k-d tree that grows by
insertion, so that nothing is ever rebuilt: a new point descends to a leaf, widening the bounding
box of every node it passes, and a leaf holding more than ``leaf_size`` points is split at the
median of its widest dimension.  A query searches depth first, nearer side first, and skips a
subtree whose bounding box (measured around the circle in periodic dimensions) is no nearer than
the best point found; the leaves' points are stored in the leaves, contiguous, and scanned.

Of equally near points the earliest added wins, whatever the tree's shape: each node knows the
earliest point below it.  That rule also lets a leaf of identical points stop growing: a further
copy could never be an answer, so it is counted but not stored in the tree.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["NearestIndex"]


class NearestIndex:
    """A growing set of points with batched nearest-neighbour queries.

    Args:
        weights: metric weights, shape (nx,), each >= 0.
        periodic: bool, shape (nx,): dimensions wrapped with period ``2 pi``.
        capacity: initial storage, in points (grows by doubling as needed).
        leaf_size: points a leaf holds before it is split.

    Raises:
        ValueError: bad shapes, negative weights or non-positive sizes.
    """

    def __init__(
        self,
        weights: np.ndarray,
        periodic: np.ndarray,
        *,
        capacity: int = 1024,
        leaf_size: int = 16,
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
        for name, value in (("capacity", capacity), ("leaf_size", leaf_size)):
            if int(value) != value or value < 1:
                raise ValueError(f"{name} must be an integer >= 1, got {value!r}")
        self.weights = weights
        self.periodic = periodic
        self.leaf_size = int(leaf_size)
        # The circumference of each scaled periodic dimension; 0 marks "not periodic".
        self._box = np.where(periodic, 2 * np.pi * weights, 0.0)
        self._wrapped = periodic & (self._box > 0)
        self._n = 0
        self._tree = _Nodes.empty(weights.size, self.leaf_size, int(capacity) // 4 + 2)

    def __len__(self) -> int:
        return self._n

    @property
    def dim(self) -> int:
        return self.weights.size

    @property
    def depth(self) -> int:
        """Levels of splits above the deepest leaf."""
        return int(self._tree.meta[1])

    def _scale(self, states: np.ndarray) -> np.ndarray:
        """States (..., nx) in scaled coordinates, periodic ones in ``[0, box)``."""
        scaled = np.asarray(states, dtype=float) * self.weights
        if np.any(self._wrapped):
            box = self._box[self._wrapped]
            wrapped = np.mod(scaled[..., self._wrapped], box)
            # np.mod can round up to the period itself.
            scaled[..., self._wrapped] = np.where(wrapped >= box, 0.0, wrapped)
        return scaled

    def add(self, states: np.ndarray) -> None:
        """Append points, shape (m, nx) or (nx,).

        Raises:
            ValueError: the points have the wrong shape or are not finite.
        """
        states = np.asarray(states, dtype=float)
        if states.ndim not in (1, 2) or states.shape[-1] != self.dim:
            raise ValueError(f"points must have shape (m, {self.dim}), got {states.shape}")
        scaled = np.atleast_2d(self._scale(states))
        if not np.all(np.isfinite(scaled)):
            raise ValueError("points must be finite, got NaN or inf")
        # Each inserted point splits at most one leaf into two new nodes.
        self._tree.reserve(2 * scaled.shape[0] + 1)
        _insert(scaled, self._n, *self._tree.arrays())
        self._n += scaled.shape[0]

    def query(self, states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Nearest stored point of each query; of equally near points, the earliest added.

        Args:
            states: queries, shape (q, nx).

        Returns:
            ``(distances, indices)``, each shape (q,), indices in insertion order.

        Raises:
            ValueError: the index is empty or the queries have the wrong shape or are not finite.
        """
        if self._n == 0:
            raise ValueError("query on an empty NearestIndex")
        states = np.asarray(states, dtype=float)
        if states.ndim != 2 or states.shape[1] != self.dim:
            raise ValueError(f"queries must have shape (q, {self.dim}), got {states.shape}")
        queries = self._scale(states)
        if not np.all(np.isfinite(queries)):
            raise ValueError("queries must be finite, got NaN or inf")
        return _query(queries, self._box, *self._tree.arrays())


class _Nodes:
    """The k-d tree's node arrays, grown by doubling; node 0 is the root."""

    FIELDS = ("axis", "split", "children", "low", "high", "first", "count", "leaf_idx", "leaf_pts")

    def __init__(self, **arrays: np.ndarray) -> None:
        for name in self.FIELDS:
            setattr(self, name, arrays[name])
        self.meta = arrays["meta"]  # [nodes in use, depth]

    @classmethod
    def empty(cls, dim: int, leaf_size: int, capacity: int) -> _Nodes:
        slots = leaf_size + 1  # a leaf is split when its last slot fills
        return cls(
            axis=np.full(capacity, -1, dtype=np.intp),  # -1: a leaf
            split=np.empty(capacity),
            children=np.empty((capacity, 2), dtype=np.intp),
            low=np.empty((capacity, dim)),  # bounding box of the points below
            high=np.empty((capacity, dim)),
            first=np.empty(capacity, dtype=np.intp),  # earliest point below
            count=np.zeros(capacity, dtype=np.intp),
            leaf_idx=np.empty((capacity, slots), dtype=np.intp),
            leaf_pts=np.empty((capacity, slots, dim)),
            meta=np.zeros(2, dtype=np.intp),
        )

    def reserve(self, extra: int) -> None:
        needed = int(self.meta[0]) + extra
        capacity = self.axis.shape[0]
        if needed <= capacity:
            return
        capacity = max(2 * capacity, needed)
        used = int(self.meta[0])
        for name in self.FIELDS:
            old = getattr(self, name)
            new = np.empty((capacity, *old.shape[1:]), dtype=old.dtype)
            new[:used] = old[:used]
            setattr(self, name, new)
        # The root is read before it is first written when the tree grows before its first point.
        self.axis[used:] = -1
        self.count[used:] = 0

    def arrays(self) -> tuple[np.ndarray, ...]:
        return (*(getattr(self, name) for name in self.FIELDS), self.meta)


@njit(cache=True)
def _insert(points, offset, axis, split, children, low, high, first, count, idx, pts, meta):
    """Insert ``points`` (m, d), numbered from ``offset`` on."""
    for r in range(points.shape[0]):
        p, i = points[r], offset + r
        if meta[0] == 0:
            meta[0] = 1
            first[0] = i
        node, level = 0, 0
        while axis[node] >= 0:
            _widen(low, high, node, p, False)
            node = children[node, 0 if p[axis[node]] < split[node] else 1]
            level += 1
        _widen(low, high, node, p, count[node] == 0)
        c = count[node]
        idx[node, c] = i
        pts[node, c] = p
        count[node] = c + 1
        if c + 1 == idx.shape[1]:
            if _split_leaf(node, axis, split, children, low, high, first, count, idx, pts, meta):
                level += 1
        meta[1] = max(meta[1], level)


@njit(cache=True, inline="always")
def _widen(low, high, node, p, fresh):
    for k in range(p.shape[0]):
        if fresh:
            low[node, k] = p[k]
            high[node, k] = p[k]
        else:
            low[node, k] = min(low[node, k], p[k])
            high[node, k] = max(high[node, k], p[k])


@njit(cache=True)
def _sorted(x):
    """A sorted copy of a leaf's few values: an insertion sort compiles in a fraction of the
    time of ``np.sort`` (a first run compiles it)."""
    out = x.copy()
    for i in range(1, out.size):
        v = out[i]
        j = i - 1
        while j >= 0 and out[j] > v:
            out[j + 1] = out[j]
            j -= 1
        out[j + 1] = v
    return out


@njit(cache=True)
def _split_leaf(node, axis, split, children, low, high, first, count, idx, pts, meta):
    """Split a full leaf at the median of its widest dimension; False if its points are equal."""
    spread = high[node] - low[node]
    a = int(np.argmax(spread))
    if spread[a] == 0.0:
        # Identical points: the newest can never be nearest before the earliest.
        count[node] -= 1
        return False
    n = count[node]
    values = _sorted(pts[node, :n, a])
    cut = values[n // 2]
    if cut == values[0]:  # keep both sides non-empty: the next larger value
        k = 1
        while values[k] == values[0]:
            k += 1
        cut = values[k]
    left, right = meta[0], meta[0] + 1
    meta[0] += 2
    for child in (left, right):
        axis[child] = -1
        count[child] = 0
    for s in range(n):
        child = left if pts[node, s, a] < cut else right
        c = count[child]
        _widen(low, high, child, pts[node, s], c == 0)
        if c == 0 or idx[node, s] < first[child]:
            first[child] = idx[node, s]
        idx[child, c] = idx[node, s]
        for k in range(pts.shape[2]):  # not a row assignment, whose error compiles slowly
            pts[child, c, k] = pts[node, s, k]
        count[child] = c + 1
    axis[node], split[node] = a, cut
    children[node, 0], children[node, 1] = left, right
    count[node] = 0
    return True


@njit(cache=True, inline="always")
def _gap(a, b, box):
    """Distance from ``a`` to ``b`` along one axis, around the circle if ``box`` > 0."""
    diff = abs(a - b)
    if box > 0.0 and box - diff < diff:
        return box - diff
    return diff


@njit(cache=True, inline="always")
def _box_sq(x, low, high, j, box):
    """Squared distance from ``x`` to the bounding box of node ``j``."""
    sq = 0.0
    for k in range(x.shape[0]):
        if x[k] < low[j, k]:
            g = _gap(x[k], low[j, k], box[k])
        elif x[k] > high[j, k]:
            g = _gap(x[k], high[j, k], box[k])
        else:
            continue
        if box[k] > 0.0:  # around the circle the box's other end may be the nearer
            g = min(g, _gap(x[k], high[j, k] if x[k] < low[j, k] else low[j, k], box[k]))
        sq += g * g
    return sq


@njit(cache=True)
def _query(queries, box, axis, split, children, low, high, first, count, idx, pts, meta):
    q, d = queries.shape
    dist = np.empty(q)
    found = np.empty(q, dtype=np.intp)
    # Depth first: a node's far child waits under its near one, at most one per level.
    stack = np.empty(meta[1] + 2, dtype=np.intp)
    bounds = np.empty(meta[1] + 2)
    for i in range(q):
        x = queries[i]
        best, arg = np.inf, 0
        stack[0], bounds[0], top = 0, 0.0, 1
        while top > 0:
            top -= 1
            node = stack[top]
            # Every point below is at least ``bound`` away and no earlier than ``first[node]``.
            if bounds[top] > best or (bounds[top] == best and first[node] > arg):
                continue
            if axis[node] < 0:
                for s in range(count[node]):
                    sq = 0.0
                    for k in range(d):
                        g = _gap(x[k], pts[node, s, k], box[k])
                        sq += g * g
                    j = idx[node, s]
                    if sq < best or (sq == best and j < arg):
                        best, arg = sq, j
                continue
            near = 0 if x[axis[node]] < split[node] else 1
            for child in (children[node, 1 - near], children[node, near]):
                bound = _box_sq(x, low, high, child, box)
                if bound < best or (bound == best and first[child] < arg):
                    stack[top], bounds[top] = child, bound
                    top += 1
        dist[i], found[i] = np.sqrt(best), arg
    return dist, found
