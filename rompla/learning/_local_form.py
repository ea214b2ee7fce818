"""LWPR's prediction-only form: each trusted receptive field as its centre, its metric and
its local model written as one affine function of the input.

A trained RF predicts ``beta0 + beta . s`` from the PLS projections ``s`` of ``x - mean_x``.
The projections are linear in ``x`` (``s_j = U_j . x_j``, ``x_{j+1} = x_j - P_j s_j``), so
``s = L (x - mean_x)`` for a matrix ``L`` of each RF, and the prediction is ``c0 + b . x``;
the confidence term ``sum_j s_j^2 / SSs2_j`` is the quadratic form ``(x - m)' Q (x - m)``.
Precomputing ``c0``, ``b`` and ``Q`` turns each active RF's projections into a dot product,
and the centres and diagonal metrics are stored transposed so that the distance to every RF is
one vectorised pass.  Untrusted RFs, which never contribute to a prediction, are left out.

Predictions equal :meth:`LWPR.predict` up to rounding (a test holds them to 1e-9); they are
what GAL-MPC's population cost (:mod:`rompla.control._cost_kernels`) steps the model with,
every control period, for every candidate.

The form is one tuple (:func:`build`)::

    (offsets, centres_t, metric_t, metric, c0, b, mean, Q, F, diag, kernel, cutoff)

with the RFs of output ``d`` at ``offsets[d]:offsets[d + 1]``.
"""

from __future__ import annotations

import numpy as np
from numba import njit, uint64

from rompla.learning import _lwpr_kernels as _k


def build(subs: list, n_in: int, *, diag: bool, kernel: int, cutoff: float) -> tuple:
    """The form of an LWPR's sub-models (``_SubModel`` per output, in order)."""
    parts = [_sub_form(sub, n_in) for sub in subs]
    offsets = np.cumsum([0] + [p["c0"].size for p in parts]).astype(np.int64)

    def cat(name: str) -> np.ndarray:
        return np.ascontiguousarray(np.concatenate([p[name] for p in parts]))

    centres, metric = cat("centres"), cat("metric")
    return (
        offsets,
        np.ascontiguousarray(centres.T),
        # a copy: the diagonal is a read-only view (another numba type), kept by
        # ascontiguousarray where it is contiguous already (one RF)
        np.diagonal(metric, axis1=1, axis2=2).T.copy(),
        metric,
        cat("c0"),
        cat("b"),
        cat("mean"),
        cat("Q"),
        cat("F"),
        bool(diag),
        int(kernel),
        float(cutoff),
    )


def _sub_form(sub, n: int) -> dict[str, np.ndarray]:
    k = sub.n_rf
    idx = np.flatnonzero(sub.rf_int[_k.I_TRUST, :k] != 0)
    nr = sub.rf_int[_k.I_NREG, idx].copy()
    # The projection the reference leaves out while it has seen too little data.
    last_data = sub.rf_pvec[_k.PV_NDATA, idx, np.maximum(nr - 1, 0)]
    nr[(nr > 1) & (last_data <= 2 * n)] -= 1
    U = sub.rf_pmat[_k.PM_U, idx]  # (k, n, n): row j = projection j
    P = sub.rf_pmat[_k.PM_P, idx]
    A = np.broadcast_to(np.eye(n), (idx.size, n, n)).copy()  # x_j = A_j x
    L = np.zeros((idx.size, n, n))
    for j in range(n):
        row = np.einsum("ki,kil->kl", U[:, j], A)
        L[:, j] = np.where((j < nr)[:, None], row, 0.0)
        A -= P[:, j, :, None] * row[:, None, :]
    used = np.arange(n)[None] < nr[:, None]  # (k, n)
    beta = np.where(used, sub.rf_pvec[_k.PV_BETA, idx], 0.0)
    inv_ss = np.where(used, 1.0 / np.where(used, sub.rf_pvec[_k.PV_SSS2, idx], 1.0), 0.0)
    mean = sub.rf_vec[_k.V_MEANX, idx]
    b = np.einsum("kj,kjl->kl", beta, L)
    last = np.maximum(nr - 1, 0)
    den = sub.rf_pvec[_k.PV_SUMW, idx, last] - sub.rf_scal[_k.S_SSP, idx]
    return {
        "centres": sub.rf_vec[_k.V_C, idx],
        "metric": sub.rf_mat[_k.MAT_D, idx],
        "c0": sub.rf_scal[_k.S_BETA0, idx] - np.einsum("kl,kl->k", b, mean),
        "b": b,
        "mean": mean,
        "Q": np.einsum("kji,kj,kjl->kil", L, inv_ss, L),
        "F": sub.rf_pvec[_k.PV_SUMECV2, idx, last] / np.maximum(den, 1e-10),
    }


@njit(cache=True)
def workspace(form):
    """Scratch arrays of :func:`activations` and :func:`predict_output`."""
    width = max(1, form[1].shape[1])
    return (
        np.empty(width),
        np.empty(width),
        np.empty(width, dtype=np.int64),
        np.empty(form[1].shape[0]),
    )


@njit(cache=True, inline="always")
def _exp_neg_half(q):
    """exp(-q/2) for 0 <= q <= 14 (activations above 1e-3), to 1e-13 relative:
    ``exp(-q/128) ** 64``, the inner exp by its Taylor series to degree 8 (|q/128| <= 0.11).
    Unlike a call of libm's exp it is inlined, and every RF's activation costs half as much."""
    r = -q * (1.0 / 128.0)
    p = 1.0 + r * (1.0 + r * (1.0 / 2 + r * (1.0 / 6 + r * (1.0 / 24 + r * (
        1.0 / 120 + r * (1.0 / 720 + r * (1.0 / 5040 + r * (1.0 / 40320))))))))  # fmt: skip
    for _ in range(6):
        p = p * p
    return p


@njit(cache=True, inline="always")
def activations(xn, centres_t, metric_t, metric, diag, kern, cutoff, w):
    """The activation of every RF of every output at normalised input ``xn`` (n,), into ``w``
    (0 where it cannot exceed the cutoff): one pass for all outputs, vectorised over the RFs.

    The form's arrays come one by one (as from every function here): taken from its tuple in
    the inner loop, each costs a reference count, which made the whole step twice as slow.
    Unsigned indices and row views make the pass ten times faster than without."""
    n = xn.size
    n_rf = uint64(centres_t.shape[1])
    for k in range(n_rf):
        w[k] = 0.0
    if diag:
        for i in range(n):
            xi = xn[i]
            c = centres_t[i]
            m = metric_t[i]
            for k in range(n_rf):
                e = xi - c[k]
                w[k] += e * m[k] * e
    else:
        for k in range(n_rf):
            q = 0.0
            for j in range(n):
                acc = 0.0
                for i in range(n):
                    acc += metric[k, j, i] * (xn[i] - centres_t[i, k])
                q += (xn[j] - centres_t[j, k]) * acc
            w[k] = q
    q_max = _k._q_limit(cutoff, kern)
    if kern == _k.KERNEL_GAUSSIAN:
        for k in range(n_rf):
            q = w[k]
            w[k] = _exp_neg_half(q) if q <= q_max else 0.0
    else:
        for k in range(n_rf):
            a = max(1.0 - 0.25 * w[k], 0.0)
            w[k] = a * a


@njit(cache=True, inline="always")
def predict_output(xn, lo, hi, c0, b, mean, Q, F, cutoff, want_conf, w_all, w_act, active, xm):
    """Normalised prediction and confidence bound at normalised input ``xn`` (n,) of the
    output whose RFs are ``lo:hi``, their :func:`activations` in ``w_all``:
    :func:`rompla.learning._lwpr_kernels._predict_row`'s, from the form.  ``w_act``,
    ``active`` and ``xm`` are workspace."""
    n = xn.size
    na = 0
    for k in range(uint64(lo), uint64(hi)):  # branch-free: which pass is data-dependent
        active[na] = k
        w_act[na] = w_all[k]
        na += w_all[k] > cutoff
    sum_w = 0.0
    sum_wy = 0.0
    sum_wyy = 0.0
    sum_conf = 0.0
    for ia in range(na):
        k = active[ia]
        w = w_act[ia]
        yp = c0[k]
        for i in range(n):
            yp += b[k, i] * xn[i]
        if want_conf:
            for i in range(n):
                xm[i] = xn[i] - mean[k, i]
            sig = 0.0
            for i in range(n):
                acc = 0.0
                for j in range(n):
                    acc += Q[k, i, j] * xm[j]
                sig += xm[i] * acc
            sum_wyy += w * yp * yp
            sum_conf += w * F[k] * (1.0 + w * sig)
        sum_wy += w * yp
        sum_w += w
    return _k._combined(sum_w, sum_wy, sum_wyy, sum_conf, want_conf)


@njit(cache=True)
def predict(X, form, want_conf, out_y, out_conf):
    """Every output at every row of normalised ``X`` (N, n); writes ``out_y`` and
    ``out_conf`` (n_out, N)."""
    offsets, centres_t, metric_t, metric, c0, b, mean, Q, F, diag, kern, cutoff = form
    w_all, w_act, active, xm = workspace(form)
    for t in range(X.shape[0]):
        activations(X[t], centres_t, metric_t, metric, diag, kern, cutoff, w_all)
        for d in range(offsets.size - 1):
            out_y[d, t], out_conf[d, t] = predict_output(
                X[t], offsets[d], offsets[d + 1], c0, b, mean, Q, F, cutoff, want_conf, w_all,
                w_act, active, xm,
            )  # fmt: skip
