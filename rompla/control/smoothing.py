"""State-trajectory smoothing by constrained least-squares polynomial regression (section V-B-1).

Each state dimension of a trajectory ``S_0 .. S_K`` is fitted, independently, by a polynomial
``S_n(t) = a_0 + a_1 t + ... + a_m t^m`` in least squares, subject to passing *exactly* through
the first and the last point (the start and end conditions), and resampled at the original
instants.  The paper's rule of thumb sets the order ``m`` to 75-90 % of the number of points,
always below ``K``.

Orders that close to the number of equispaced samples are hopeless in monomials (and still badly
conditioned in a Chebyshev basis at equispaced points).  Since the fit is only resampled at the
sample instants, the polynomial space is represented by an orthonormal basis *on those instants*,
built by "Vandermonde with Arnoldi" [1]: the columns span exactly the degree-``m`` polynomials
evaluated at the (scaled) times, with condition number 1.  The end-point constraints are imposed
by the null-space method, so the fit is the least-squares optimum among polynomials through both
end points, with no kink from overwriting.

[1] P. D. Brubeck, Y. Nakatsukasa, L. N. Trefethen, "Vandermonde with Arnoldi", SIAM Review 63(2),
    2021.
"""

from __future__ import annotations

import numpy as np

from rompla.tasks.task import Task
from rompla.utils import check_finite, wrap_angles

__all__ = ["default_order", "make_reference", "polynomial_basis", "smooth"]

#: Fraction of the number of intervals ``K`` used as the default order (paper: 75-90 %).
DEFAULT_ORDER_FRACTION = 0.8


def default_order(n_points: int, fraction: float = DEFAULT_ORDER_FRACTION) -> int:
    """The paper's rule: ``round(fraction * K)`` for ``K + 1 = n_points``, clipped to [2, K-1].

    For fewer than 4 points (nothing to smooth with two end constraints) returns ``K``.
    """
    k = int(n_points) - 1
    if k < 3:
        return max(k, 0)
    return int(np.clip(round(fraction * k), 2, k - 1))


def polynomial_basis(times: np.ndarray, order: int) -> np.ndarray:
    """Orthonormal basis of the polynomials of degree <= ``order``, sampled at ``times``.

    Arnoldi on the scaled times ``s`` in [-1, 1]: column ``j`` is ``s * q_{j-1}`` orthogonalised
    (twice, classical Gram-Schmidt) against all earlier columns.

    Args:
        times: shape (n,), distinct.
        order: polynomial order m, ``0 <= m < n``.

    Returns:
        Shape (n, m + 1) with orthonormal columns; their span is that of ``1, t, ..., t^m``.
    """
    t = np.asarray(times, dtype=float)
    n = t.shape[0]
    lo, hi = t.min(), t.max()
    s = (2.0 * t - (lo + hi)) / (hi - lo) if hi > lo else np.zeros(n)
    q = np.empty((n, order + 1))
    q[:, 0] = 1.0 / np.sqrt(n)
    for j in range(1, order + 1):
        v = s * q[:, j - 1]
        for _ in range(2):  # re-orthogonalisation keeps the columns orthonormal to rounding
            v -= q[:, :j] @ (q[:, :j].T @ v)
        q[:, j] = v / np.linalg.norm(v)
    return q


def _check(
    times: np.ndarray, states: np.ndarray, periodic: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    t = np.asarray(times, dtype=float)
    x = np.asarray(states, dtype=float)
    if t.ndim != 1:
        raise ValueError(f"times must have shape (K+1,), got {t.shape}")
    if x.ndim != 2 or x.shape[0] != t.shape[0]:
        raise ValueError(f"states must have shape ({t.shape[0]}, nx) to match times, got {x.shape}")
    check_finite(t, "times")
    check_finite(x, "states")
    if t.shape[0] > 1 and not np.all(np.diff(t) > 0):
        raise ValueError("times must be strictly increasing")
    nx = x.shape[1]
    per = np.zeros(nx, bool) if periodic is None else np.asarray(periodic, dtype=bool)
    if per.shape != (nx,):
        raise ValueError(f"periodic must have shape ({nx},), got {per.shape}")
    return t, x, per


def smooth(
    times: np.ndarray,
    states: np.ndarray,
    *,
    order: int | None = None,
    periodic: np.ndarray | None = None,
) -> np.ndarray:
    """Smooth a state trajectory by an end-point-constrained least-squares polynomial fit.

    Args:
        times: sample instants, shape (K+1,), strictly increasing.
        states: the trajectory ``S_0 .. S_K``, shape (K+1, nx).
        order: polynomial order m, ``1 <= m <= K`` (``K`` reproduces the data); default
            :func:`default_order` (80 % of ``K``, the paper's 75-90 % rule, clipped to [2, K-1]).
            A rough trajectory wants a lower order.
        periodic: bool, shape (nx,): angle dimensions.  They are unwrapped along time before the
            fit (so a crossing of ±pi is no jump) and wrapped into [-pi, pi) after it.

    Returns:
        The smoothed states at ``times``, shape (K+1, nx); rows 0 and K equal the input's
        exactly.  Trajectories of at most 3 points are returned unchanged (a copy).

    Raises:
        ValueError: bad shapes, non-finite values, non-increasing times, or a bad order.
    """
    t, x, per = _check(times, states, periodic)
    n = t.shape[0]
    k = n - 1
    if order is not None:
        if int(order) != order or not 1 <= order <= max(k, 1):
            raise ValueError(f"order must be an integer in [1, K={k}], got {order!r}")
        order = int(order)
    if n <= 3:
        return x.copy()
    m = default_order(n) if order is None else order
    if m >= k:
        return x.copy()

    y = x.copy()
    if np.any(per):
        y[:, per] = np.unwrap(y[:, per], axis=0)

    q = polynomial_basis(t, m)  # (n, m+1), orthonormal columns
    # Null-space method for  min ||q a - y||  s.t.  q[ends] a = y[ends].
    ends = q[[0, -1]]  # (2, m+1), rank 2 for m >= 1
    basis, r = np.linalg.qr(ends.T, mode="complete")  # ends.T = basis[:, :2] r[:2]
    particular = basis[:, :2] @ np.linalg.solve(r[:2].T, y[[0, -1]])  # (m+1, nx)
    null = basis[:, 2:]  # (m+1, m-1): directions keeping the end points
    # q and q @ null have orthonormal columns, so the reduced least squares is a projection.
    coefficients = particular + null @ (null.T @ (q.T @ y - particular))
    fitted = q @ coefficients

    if np.any(per):
        fitted[:, per] = wrap_angles(fitted[:, per], np.ones(int(per.sum()), bool))
    # The constrained fit meets the end points to rounding; restore their exact input values.
    fitted[0], fitted[-1] = x[0], x[-1]
    return fitted


def make_reference(
    times: np.ndarray, states: np.ndarray, task: Task, *, order: int | None = None
) -> np.ndarray:
    """The smoothed reference (K+1, nx) of a phase-1 trajectory (section V-B-1)."""
    return smooth(times, states, order=order, periodic=task.periodic)
