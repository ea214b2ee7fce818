"""Numba-compiled inner loops of :class:`rompla.learning.lwpr.LWPR`.

The algorithm follows the reference LWPR library of Klanke, Vijayakumar & Schaal
(JMLR 2008, ``lwpr_aux.c``); equation numbers are not repeated here, but a function
that corresponds to a reference routine names it.

Storage layout (one sub-model = one output dimension, capacity ``K`` RFs, ``n`` inputs).
All per-RF state lives in a few field-major arrays (few arguments: low dispatch overhead
for single-sample calls), laid out so that the fields read by every activation
computation (centres, D) are contiguous over RFs. The kernels take them as one tuple
``rf = (rf_mat, rf_pmat, rf_pvec, rf_vec, rf_scal, rf_int)``:

=========  ==================  ===================================================
array      shape               fields (first index)
=========  ==================  ===================================================
rf_mat     (5, K, n, n)        M (upper-triangular, D = MᵀM), D, alpha, b, h_meta
rf_pmat    (4, K, n, n)        U, P, SXresYres, SSXres; row r = projection r
rf_pvec    (10, K, n)          beta, SSs2, SSYres, H, r, sum_w, sum_e_cv2, n_data,
                               lambda, s; entry r = projection r
rf_vec     (3, K, n)           c, mean_x, var_x
rf_scal    (4, K)              beta0, SSp, sum_e2, w (last activation)
rf_int     (2, K)              n_reg, trustworthy
=========  ==================  ===================================================

Matrices are stored row-major with ``M[row, col]``; the upper triangle ``col >= row``
is used, as in the reference (which stores column-major).
"""

from __future__ import annotations

import numpy as np
from numba import njit

# Only the prediction's few small helpers are inlined (``inline="always"``): inlining the
# update's two dozen cut the first-run compile by 11 of 73 s (CPU) for a tenth of its speed, and a
# learning run spends far more time planning than updating.

# Field indices (module-level ints are compile-time constants inside numba).
MAT_M = 0
MAT_D = 1
MAT_ALPHA = 2
MAT_B = 3
MAT_HMETA = 4
N_MAT = 5

PM_U = 0
PM_P = 1
PM_SXY = 2
PM_SSX = 3
N_PM = 4

PV_BETA = 0
PV_SSS2 = 1
PV_SSYRES = 2
PV_H = 3
PV_R = 4
PV_SUMW = 5
PV_SUMECV2 = 6
PV_NDATA = 7
PV_LAMBDA = 8
PV_S = 9
N_PV = 10

V_C = 0
V_MEANX = 1
V_VARX = 2
N_V = 3

S_BETA0 = 0
S_SSP = 1
S_SUME2 = 2
S_W = 3
N_S = 4

I_NREG = 0
I_TRUST = 1
N_I = 2

# Hyper-parameter vector ``hp`` (float64) and flag vector ``flags`` (int64).
HP_W_GEN = 0
HP_W_PRUNE = 1
HP_INIT_LAMBDA = 2
HP_FINAL_LAMBDA = 3
HP_TAU_LAMBDA = 4
HP_PENALTY = 5
HP_META_RATE = 6
HP_INIT_S2 = 7
HP_ADD_THRESHOLD = 8
N_HP = 9

F_DIAG = 0
F_META = 1
F_UPDATE_D = 2
F_KERNEL = 3
N_F = 4

KERNEL_GAUSSIAN = 0
KERNEL_BISQUARE = 1

# Model-level initial matrices ``init`` (3, n, n).
INIT_D = 0
INIT_M = 1
INIT_ALPHA = 2

# Derivatives of the distance-metric cost, ``deriv`` (4, n, n) (see the section there).
DER_DWDM = 0
DER_DJDM = 1
DER_DDWDMDM = 2
DER_DDJDMDM = 3
N_DER = 4

# Only RFs with activation above this are updated (reference: hard-coded 0.001).
W_UPDATE_MIN = 0.001
# Gaussian activations with q = (x-c)ᵀD(x-c) above this are exp(-50) < 2e-22: they can
# never influence any decision or sum, so the exp is skipped (saves most of the time).
Q_NEGLIGIBLE = 100.0

# Confidence returned where no RF is active (the reference library's value, before
# scaling by norm_out): large, finite, and squarable without overflow.
NO_SUPPORT_CONF = 1e20


@njit(cache=True, inline="always")
def _dist_full(xn, k, rf_mat, rf_vec, xc):
    """q = (x-c)ᵀ D (x-c) for RF ``k`` of a full metric; leaves x-c in ``xc`` (a diagonal
    metric's q is computed in place by ``_candidates``)."""
    n = xn.shape[0]
    for i in range(n):
        xc[i] = xn[i] - rf_vec[V_C, k, i]
    q = 0.0
    for j in range(n):
        acc = 0.0
        for i in range(n):
            acc += rf_mat[MAT_D, k, j, i] * xc[i]
        q += xc[j] * acc
    return q


@njit(cache=True)
def _q_limit(w_floor, kernel):
    """Largest q at which the activation can still exceed ``w_floor`` (small margin)."""
    if kernel == KERNEL_GAUSSIAN:
        if w_floor <= 0.0:
            return np.inf
        return -2.0 * np.log(w_floor) + 1e-6
    return 4.0


@njit(cache=True, inline="always")
def _kernel_w(q, kernel):
    """Activation w(q) with dw/dq and d²w/dq² (reference ``lwpr_aux_update_one_T``)."""
    if kernel == KERNEL_GAUSSIAN:
        if q > Q_NEGLIGIBLE:
            return 0.0, 0.0, 0.0
        w = np.exp(-0.5 * q)
        return w, -0.5 * w, 0.25 * w
    a = 1.0 - 0.25 * q
    if a < 0.0:
        return 0.0, 0.0, 0.0
    return a * a, -0.5 * a, 0.125


@njit(cache=True, inline="always")
def _project(nin, nr, k, rf_pmat, x, xu, s):
    """PLS projections s of (mean-removed) x onto the first ``nr`` directions.

    Reference ``lwpr_aux_compute_projection``: s_j = U_jᵀ x_j, x_{j+1} = x_j - P_j s_j.
    """
    for i in range(nin):
        xu[i] = x[i]
    for j in range(nr):
        sj = 0.0
        for i in range(nin):
            sj += rf_pmat[PM_U, k, j, i] * xu[i]
        s[j] = sj
        if j < nr - 1:
            for i in range(nin):
                xu[i] -= rf_pmat[PM_P, k, j, i] * sj


@njit(cache=True)
def _candidates(xn, n_rf, rf_mat, rf_vec, diag, q_max, xc, cand, qs):
    """Indices (ascending) and q of all RFs with q <= q_max; returns their count.

    A separate pass without any exp: if the exp sits in the same loop behind the rarely
    taken ``q <= q_max`` branch, LLVM if-converts it and evaluates exp for every RF.
    """
    nc = 0
    if diag:
        # The prediction's hot loop: a tight loop of its own for diagonal metrics (twice as
        # fast as through a distance function with both cases), x-c never stored, and no
        # branch (which RFs pass is data-dependent, so a branch is mispredicted about once per
        # candidate; the write past the last candidate is overwritten).
        n = xn.shape[0]
        for k in range(n_rf):
            q = 0.0
            for i in range(n):
                xci = xn[i] - rf_vec[V_C, k, i]
                q += xci * rf_mat[MAT_D, k, i, i] * xci
            cand[nc] = k
            qs[nc] = q
            nc += q <= q_max
        return nc
    for k in range(n_rf):
        q = _dist_full(xn, k, rf_mat, rf_vec, xc)
        if q <= q_max:
            cand[nc] = k
            qs[nc] = q
            nc += 1
    return nc


@njit(cache=True)
def _init_rf(k, tmpl, xn, yn, rf, hp, init):
    """Initialise slot ``k`` as a new RF centred at ``xn`` (reference ``lwpr_aux_init_rf``).

    ``tmpl >= 0`` copies the distance metric, learning rates, n_reg and beta0 from that
    (trustworthy, nearby) RF, otherwise the model's ``init_D`` / ``init_alpha`` are used.
    """
    rf_mat, rf_pmat, rf_pvec, rf_vec, rf_scal, rf_int = rf
    n = xn.shape[0]
    rf_mat[:, k] = 0.0
    rf_pmat[:, k] = 0.0
    rf_pvec[:, k] = 0.0
    rf_vec[:, k] = 0.0
    rf_scal[:, k] = 0.0
    if tmpl >= 0:
        nreg = rf_int[I_NREG, tmpl]
        for i in range(n):
            for j in range(n):
                rf_mat[MAT_D, k, i, j] = rf_mat[MAT_D, tmpl, i, j]
                rf_mat[MAT_M, k, i, j] = rf_mat[MAT_M, tmpl, i, j]
                rf_mat[MAT_ALPHA, k, i, j] = rf_mat[MAT_ALPHA, tmpl, i, j]
        rf_scal[S_BETA0, k] = rf_scal[S_BETA0, tmpl]
    else:
        nreg = 2 if n > 1 else 1
        for i in range(n):
            for j in range(n):
                rf_mat[MAT_D, k, i, j] = init[INIT_D, i, j]
                rf_mat[MAT_M, k, i, j] = init[INIT_M, i, j]
                rf_mat[MAT_ALPHA, k, i, j] = init[INIT_ALPHA, i, j]
        rf_scal[S_BETA0, k] = yn
    rf_int[I_NREG, k] = nreg
    rf_int[I_TRUST, k] = 0
    for i in range(n):
        rf_vec[V_C, k, i] = xn[i]
    for r in range(nreg):
        rf_pvec[PV_SSS2, k, r] = hp[HP_INIT_S2]
        rf_pmat[PM_U, k, r, r] = 1.0
        rf_pmat[PM_P, k, r, r] = 1.0
        rf_pvec[PV_SUMW, k, r] = 1e-10
        rf_pvec[PV_NDATA, k, r] = 1e-10
        rf_pvec[PV_LAMBDA, k, r] = hp[HP_INIT_LAMBDA]
    for r in range(n):
        for c in range(r, n):
            rf_mat[MAT_B, k, r, c] = np.log(rf_mat[MAT_ALPHA, k, r, c] + 1e-10)


@njit(cache=True)
def _copy_rf(dst, src, rf):
    """Overwrite RF slot ``dst`` with RF ``src``.

    Element loops, not slice assignments: those compile numba's shape-mismatch error and its
    string formatting, a sixth of the package's first-run compile time."""
    rf_mat, rf_pmat, rf_pvec, rf_vec, rf_scal, rf_int = rf
    n = rf_vec.shape[2]
    for i in range(n):
        for j in range(n):
            for f in range(rf_mat.shape[0]):
                rf_mat[f, dst, i, j] = rf_mat[f, src, i, j]
            for f in range(rf_pmat.shape[0]):
                rf_pmat[f, dst, i, j] = rf_pmat[f, src, i, j]
        for f in range(rf_pvec.shape[0]):
            rf_pvec[f, dst, i] = rf_pvec[f, src, i]
        for f in range(rf_vec.shape[0]):
            rf_vec[f, dst, i] = rf_vec[f, src, i]
    for f in range(rf_scal.shape[0]):
        rf_scal[f, dst] = rf_scal[f, src]
    for f in range(rf_int.shape[0]):
        rf_int[f, dst] = rf_int[f, src]


@njit(cache=True)
def _update_means(k, xn, yn, w, rf, xmz):
    """Weighted, forgetting running means (reference ``lwpr_aux_update_means``).

    Writes the mean-removed input to ``xmz`` (n,) and returns the mean-removed target.
    """
    _, _, rf_pvec, rf_vec, rf_scal, _ = rf
    n = xn.shape[0]
    swl = rf_pvec[PV_SUMW, k, 0] * rf_pvec[PV_LAMBDA, k, 0]
    inv = 1.0 / (swl + w)
    for i in range(n):
        mx = (swl * rf_vec[V_MEANX, k, i] + w * xn[i]) * inv
        rf_vec[V_MEANX, k, i] = mx
        d = xn[i] - mx
        xmz[i] = d
        rf_vec[V_VARX, k, i] = (swl * rf_vec[V_VARX, k, i] + w * d * d) * inv
    b0 = (swl * rf_scal[S_BETA0, k] + w * yn) * inv
    rf_scal[S_BETA0, k] = b0
    return yn - b0


@njit(cache=True, inline="always")
def _regression_workspace(n):
    """Scratch of ``_update_regression``: (xres (n, n), yres, ecv, ytar, xu (n,))."""
    return np.empty((n, n)), np.empty(n), np.empty(n), np.empty(n), np.empty(n)


@njit(cache=True)
def _update_regression(k, x, y, w, rf, ws):
    """Incremental PLS step (reference ``lwpr_aux_update_regression``).

    ``x`` (n,) / ``y`` are mean-removed; ``ws`` is a ``_regression_workspace``. Returns
    (e_cv, e): the leave-one-out residual (prediction before this update, last
    trustworthy projection) and the residual after the update.
    """
    _, rf_pmat, rf_pvec, _, rf_scal, rf_int = rf
    xres, yres, ecv, ytar, xu = ws
    n = x.shape[0]
    nreg = rf_int[I_NREG, k]
    s = rf_pvec[PV_S, k]
    # Residual chain with the old projections: xres_{j+1} = xres_j - P_j s_j.
    for i in range(n):
        xres[0, i] = x[i]
    for j in range(nreg):
        sj = 0.0
        for i in range(n):
            sj += rf_pmat[PM_U, k, j, i] * xres[j, i]
        s[j] = sj
        if j < nreg - 1:
            for i in range(n):
                xres[j + 1, i] = xres[j, i] - rf_pmat[PM_P, k, j, i] * sj
    acc = 0.0
    for j in range(nreg):
        acc += rf_pvec[PV_BETA, k, j] * s[j]
        yres[j] = acc
    for j in range(nreg):
        rf_pvec[PV_SUMW, k, j] = rf_pvec[PV_SUMW, k, j] * rf_pvec[PV_LAMBDA, k, j] + w
        ecv[j] = y - yres[j]
    ytar[0] = y
    for j in range(nreg - 1):
        ytar[j + 1] = ecv[j]

    ws2_sss2 = 0.0
    for j in range(nreg):
        lam = rf_pvec[PV_LAMBDA, k, j]
        # The projection direction forgets faster than the regression statistics so
        # that it can track the (changing) input distribution of an adapting RF.
        lam_slow = 0.9 + 0.1 * lam
        wyt = w * ytar[j]
        unorm = 0.0
        for i in range(n):
            v = rf_pmat[PM_SXY, k, j, i] * lam_slow + wyt * xres[j, i]
            rf_pmat[PM_SXY, k, j, i] = v
            unorm += v * v
        if unorm > 1e-24:  # keep the old direction rather than normalise ~0
            unorm = 1.0 / np.sqrt(unorm)
            for i in range(n):
                rf_pmat[PM_U, k, j, i] = unorm * rf_pmat[PM_SXY, k, j, i]
        wsj = w * s[j]
        sss2 = lam * rf_pvec[PV_SSS2, k, j] + s[j] * wsj
        rf_pvec[PV_SSS2, k, j] = sss2
        ssy = lam * rf_pvec[PV_SSYRES, k, j] + ytar[j] * wsj
        rf_pvec[PV_SSYRES, k, j] = ssy
        inv = 1.0 / sss2
        for i in range(n):
            v = lam * rf_pmat[PM_SSX, k, j, i] + wsj * xres[j, i]
            rf_pmat[PM_SSX, k, j, i] = v
            rf_pmat[PM_P, k, j, i] = v * inv
        rf_pvec[PV_BETA, k, j] = ssy * inv
        ws2_sss2 += wsj * wsj * inv
    rf_scal[S_SSP, k] = rf_pvec[PV_LAMBDA, k, nreg - 1] * rf_scal[S_SSP, k] + ws2_sss2

    _project(n, nreg, k, rf_pmat, x, xu, s)

    # The newest projection only counts once it has seen enough data (2 n_in points).
    ypred = 0.0
    if rf_pvec[PV_NDATA, k, nreg - 1] > 2.0 * n:
        for j in range(nreg):
            ypred += rf_pvec[PV_BETA, k, j] * s[j]
        e_cv = ecv[nreg - 1]
    else:
        for j in range(nreg - 1):
            ypred += rf_pvec[PV_BETA, k, j] * s[j]
        # With a single projection (n_in == 1) "no projection" predicts 0 (= mean).
        e_cv = ecv[nreg - 2] if nreg >= 2 else y
    e = y - ypred

    if rf_pvec[PV_NDATA, k, 0] * (1.0 - rf_pvec[PV_LAMBDA, k, 0]) > 0.1:
        rf_scal[S_SUME2, k] = rf_scal[S_SUME2, k] * rf_pvec[PV_LAMBDA, k, nreg - 1] + w * e * e
        for j in range(nreg):
            rf_pvec[PV_SUMECV2, k, j] = (
                rf_pvec[PV_SUMECV2, k, j] * rf_pvec[PV_LAMBDA, k, j] + w * ecv[j] * ecv[j]
            )
    if rf_pvec[PV_NDATA, k, 0] > 2.0 * n:
        rf_int[I_TRUST, k] = 1
    return e_cv, e


# ---------------------------------------------------------------------------------------
# Distance-metric adaptation (reference ``lwpr_aux_update_distance_metric``).
#
# The cost is J = J1(w(M)) + (w/W) J2(M): J1 the leave-one-out (PRESS) error, which depends
# on M only through the activation w, and J2 = (penalty / n) Σ D_ij², the penalty on large D.
# Derivatives w.r.t. M therefore come from those of w and J2 w.r.t. M (``_dist_derivatives``,
# as the reference ``lwpr_aux_dist_derivatives``) and those of J1 w.r.t. w (``_dj1dw``,
# ``_ddj1dwdw``), combined by the chain rule. M is upper triangular (diagonal with
# ``diag``); only those elements are touched.
#
# Tuples passed around: ``act`` = (w, dw/dq, d²w/dq²) from ``_kernel_w``; ``err`` =
# (e_cv, e) from ``_update_regression``; ``loo`` = (w, e, e_cv, h, W, E), the scalars of
# the cost at this sample (h leverage, W sum of weights, E sum of squared LOO errors).
# ``deriv`` (4, n, n) holds dw/dM, dJ2/dM, d²w/dM², d²J2/dM² (``DER_*``; the second
# derivatives only with meta learning); dJ/dM and d²J/dM² replace dJ2/dM and d²J2/dM² in
# place. The RF's fields are indexed in the state arrays rather than passed as views:
# every view is reference counted, and in these short loops that costs measurably.
# ---------------------------------------------------------------------------------------


@njit(cache=True, inline="always")
def _metric_workspace(n):
    """Scratch of ``_update_distance_metric``: (dx, ps, pse (n,), dok (n,) bool, deriv)."""
    return (
        np.empty(n),
        np.empty(n),
        np.empty(n),
        np.empty(n, dtype=np.bool_),
        np.zeros((N_DER, n, n)),
    )


@njit(cache=True)
def _trusted_projections(k, nr, rf_pvec, dok):
    """Mark in ``dok`` (nr,) the projections whose statistics enter the cost; returns dok[0].

    A projection's statistics are only trusted once its effective sample count (under
    forgetting) is non-negligible.
    """
    lam0 = rf_pvec[PV_LAMBDA, k, 0]
    for i in range(nr):
        dok[i] = rf_pvec[PV_NDATA, k, i] * (1.0 - lam0) > 0.1
    return dok[0]


@njit(cache=True)
def _loo_error_sum(k, nr, rf_pvec):
    """E: the weighted squared LOO errors of the projections that predict (cf. predict)."""
    n = rf_pvec.shape[2]
    if nr == 1:
        return rf_pvec[PV_SUMECV2, k, 0]
    if rf_pvec[PV_NDATA, k, nr - 1] > 2 * n:
        return rf_pvec[PV_SUMECV2, k, nr - 1]
    return rf_pvec[PV_SUMECV2, k, nr - 2]


@njit(cache=True)
def _transient_multiplier(sum_e2, E):
    """Step scale (sum_e2 / E)⁴, at most 1 (reference ``transMul``).

    Damps the step while the fit error is still far below the LOO error, i.e. while the
    RF has seen too little data for its cost to say much about D.
    """
    tm = sum_e2 / (E + 1e-10)
    tm *= tm
    tm *= tm
    if tm > 1.0:
        tm = 1.0
    return tm


@njit(cache=True)
def _leverage(k, nr, w, rf_pvec, dok):
    """h = w Σ s²/SSs2 over the trusted projections: this sample's weight in its own fit."""
    h = 0.0
    for i in range(nr):
        if dok[i]:
            s = rf_pvec[PV_S, k, i]
            h += s * s / rf_pvec[PV_SSS2, k, i]
    h *= w
    return h


@njit(cache=True)
def _dj1dw(k, nr, loo, rf_pvec, dok, ps, pse):
    """dJ1/dw; leaves ps = s/SSs2 and pse = e ps (nr,) (0 where untrusted) for d²J1/dw²."""
    _, e, e_cv, _, W, E = loo
    e_cv2 = e_cv * e_cv
    dj1dw = -E / W + e_cv2
    for i in range(nr):
        if dok[i]:
            ps[i] = rf_pvec[PV_S, k, i] / rf_pvec[PV_SSS2, k, i]
            pse[i] = e * ps[i]
            dj1dw -= 2.0 * pse[i] * rf_pvec[PV_H, k, i] + 2.0 * ps[i] * ps[i] * rf_pvec[PV_R, k, i]
        else:
            ps[i] = 0.0
            pse[i] = 0.0
    dj1dw /= W
    return dj1dw


@njit(cache=True)
def _ddj1dwdw(k, nr, loo, rf_pvec, ps, pse):
    """d²J1/dw², from the ps and pse left by ``_dj1dw``."""
    w, e, e_cv, h, W, E = loo
    e2 = e * e
    e_cv2 = e_cv * e_cv
    spse = 0.0
    for i in range(nr):
        spse += rf_pvec[PV_S, k, i] * pse[i]
    ddj1dwdw = 2.0 * (e2 * h / w - e_cv2 / W) + E / (W * W)
    for i in range(nr):
        ddj1dwdw += 4.0 * (pse[i] / W + ps[i] * spse) * rf_pvec[PV_H, k, i]
    ddj1dwdw /= W
    return ddj1dwdw


@njit(cache=True)
def _dist_derivatives_diag(k, rf_mat, dx, act, pen2, meta, deriv):
    """``_dist_derivatives`` for a diagonal M."""
    _, dwdq, ddwdqdq = act
    for a in range(dx.shape[0]):
        aux = 2.0 * rf_mat[MAT_M, k, a, a]
        dq = dx[a] * dx[a] * aux
        deriv[DER_DWDM, a, a] = dq * dwdq
        deriv[DER_DJDM, a, a] = pen2 * rf_mat[MAT_D, k, a, a] * aux
        if meta:
            deriv[DER_DDWDMDM, a, a] = ddwdqdq * dq * dq + 2.0 * dwdq * dx[a] * dx[a]
            deriv[DER_DDJDMDM, a, a] = pen2 * (2.0 * rf_mat[MAT_D, k, a, a] + aux * aux)


@njit(cache=True)
def _dist_derivatives_full(k, rf_mat, dx, act, pen2, meta, deriv):
    """``_dist_derivatives`` for an upper-triangular M."""
    _, dwdq, ddwdqdq = act
    n = dx.shape[0]
    for a in range(n):
        for m in range(a, n):
            dq = 0.0
            sa = 0.0
            sa1 = 0.0
            for i in range(a, n):
                mai = rf_mat[MAT_M, k, a, i]
                dq += dx[i] * mai
                sa += rf_mat[MAT_D, k, i, m] * mai
                if meta:
                    sa1 += (2.0 if i == m else 1.0) * mai * mai
            dq *= 2.0 * dx[m]
            deriv[DER_DWDM, a, m] = dq * dwdq
            deriv[DER_DJDM, a, m] = 2.0 * pen2 * sa
            if meta:
                deriv[DER_DDWDMDM, a, m] = ddwdqdq * dq * dq + 2.0 * dwdq * dx[m] * dx[m]
                deriv[DER_DDJDMDM, a, m] = 2.0 * pen2 * (rf_mat[MAT_D, k, m, m] + sa1)


@njit(cache=True)
def _dist_derivatives(k, rf_mat, dx, act, pen2, diag, meta, deriv):
    """dw/dM and dJ2/dM of RF ``k``, with ``meta`` also the diagonal second derivatives.

    Reference ``lwpr_aux_dist_derivatives``. ``dx`` (n,) = x - c; ``pen2`` = 2 penalty.
    """
    if diag:
        _dist_derivatives_diag(k, rf_mat, dx, act, pen2, meta, deriv)
    else:
        _dist_derivatives_full(k, rf_mat, dx, act, pen2, meta, deriv)


@njit(cache=True)
def _max_abs_factor(k, rf_mat, diag):
    """Largest |M_ij| of RF ``k`` over the adapted elements (upper triangle, or diagonal)."""
    n = rf_mat.shape[2]
    maxm = 0.0
    for a in range(n):
        m0 = a if diag else 0
        for m in range(m0, a + 1):
            v = abs(rf_mat[MAT_M, k, m, a])
            if v > maxm:
                maxm = v
    return maxm


@njit(cache=True)
def _cost_gradient(wW, dj1dw, deriv, diag):
    """dJ/dM = (w/W) dJ2/dM + dw/dM dJ1/dw, in place of dJ2/dM."""
    n = deriv.shape[1]
    for a in range(n):
        m0 = a if diag else 0
        for m in range(m0, a + 1):
            deriv[DER_DJDM, m, a] = wW * deriv[DER_DJDM, m, a] + deriv[DER_DWDM, m, a] * dj1dw


@njit(cache=True)
def _cost_curvature(wW, dj1dw, ddj1dwdw, deriv, diag):
    """Diagonal of d²J/dM² (elementwise), in place of d²J2/dM²."""
    n = deriv.shape[1]
    for a in range(n):
        m0 = a if diag else 0
        for m in range(m0, a + 1):
            dwdm = deriv[DER_DWDM, m, a]
            dd = wW * deriv[DER_DDJDMDM, m, a] + deriv[DER_DDWDMDM, m, a] * dj1dw
            dd += dwdm * dwdm * ddj1dwdw
            deriv[DER_DDJDMDM, m, a] = dd


@njit(cache=True)
def _meta_update(k, rf_mat, deriv, tm, meta_rate, diag):
    """Incremental delta-bar-delta (Sutton 1992) of the log learning rates b = log alpha.

    h_meta is a decaying trace of M's recent steps; b grows while the descent direction
    -dJ/dM keeps agreeing with it and shrinks when they disagree. Both steps are clipped
    as in the reference.
    """
    n = rf_mat.shape[2]
    for a in range(n):
        m0 = a if diag else 0
        for m in range(m0, a + 1):
            djdm = deriv[DER_DJDM, m, a]
            aux = meta_rate * tm * djdm * rf_mat[MAT_HMETA, k, m, a]
            if aux > 0.1:
                aux = 0.1
            elif aux < -0.1:
                aux = -0.1
            bv = rf_mat[MAT_B, k, m, a] - aux
            if bv > 10.0:
                bv = 10.0
            elif bv < -10.0:
                bv = -10.0
            rf_mat[MAT_B, k, m, a] = bv
            al = np.exp(bv)
            rf_mat[MAT_ALPHA, k, m, a] = al
            aux = 1.0 - al * deriv[DER_DDJDMDM, m, a] * tm
            if aux < 0.0:
                aux = 0.0
            rf_mat[MAT_HMETA, k, m, a] = rf_mat[MAT_HMETA, k, m, a] * aux - al * tm * djdm


@njit(cache=True)
def _step_factor(k, rf_mat, deriv, tm, maxm, diag):
    """M -= alpha tm dJ/dM elementwise; ``maxm`` is the largest |M_ij| before the step."""
    n = rf_mat.shape[2]
    for a in range(n):
        m0 = a if diag else 0
        for m in range(m0, a + 1):
            dm = rf_mat[MAT_ALPHA, k, m, a] * tm * deriv[DER_DJDM, m, a]
            # A step of more than 10 % of the largest element signals a too-large rate:
            # halve it and skip this step (reference safety heuristic).
            if dm > 0.1 * maxm:
                rf_mat[MAT_ALPHA, k, m, a] *= 0.5
            else:
                rf_mat[MAT_M, k, m, a] -= dm


@njit(cache=True)
def _metric_from_factor(k, rf_mat, diag):
    """D = MᵀM for RF ``k`` (symmetric, both triangles written)."""
    n = rf_mat.shape[2]
    if diag:
        for a in range(n):
            rf_mat[MAT_D, k, a, a] = rf_mat[MAT_M, k, a, a] * rf_mat[MAT_M, k, a, a]
    else:
        for j in range(n):
            for i in range(j, n):
                acc = 0.0
                for q in range(j + 1):
                    acc += rf_mat[MAT_M, k, q, i] * rf_mat[MAT_M, k, q, j]
                rf_mat[MAT_D, k, i, j] = acc
                rf_mat[MAT_D, k, j, i] = acc


@njit(cache=True)
def _update_traces(k, nr, loo, tm, rf_pvec, dok):
    """Forgetting sums H and r over past samples, which dJ1/dw of later samples needs."""
    w, _, e_cv, h, _, _ = loo
    e_cv2 = e_cv * e_cv
    for i in range(nr):
        if dok[i]:
            lam = rf_pvec[PV_LAMBDA, k, i]
            s = rf_pvec[PV_S, k, i]
            rf_pvec[PV_H, k, i] = lam * rf_pvec[PV_H, k, i] + (w / (1.0 - h)) * s * e_cv * tm
            rf_pvec[PV_R, k, i] = (
                lam * rf_pvec[PV_R, k, i] + (w * w * e_cv2 / (1.0 - h)) * s * s * tm
            )


@njit(cache=True)
def _update_distance_metric(k, xn, act, err, rf, hp, diag, meta, ws):
    """Gradient step on the penalised leave-one-out cost w.r.t. M of RF ``k``.

    Reference ``lwpr_aux_update_distance_metric``, including the incremental
    delta-bar-delta meta-learning of the per-element rates. ``xn`` (n,) is the normalised
    input, ``act`` / ``err`` as above, ``ws`` a ``_metric_workspace``.
    """
    rf_mat, _, rf_pvec, rf_vec, rf_scal, rf_int = rf
    dx, ps, pse, dok, deriv = ws
    n = xn.shape[0]
    nr = rf_int[I_NREG, k]
    if not _trusted_projections(k, nr, rf_pvec, dok):
        return
    w = act[0]
    e_cv, e = err
    W = rf_pvec[PV_SUMW, k, 0]
    E = _loo_error_sum(k, nr, rf_pvec)
    loo = (w, e, e_cv, _leverage(k, nr, w, rf_pvec, dok), W, E)
    tm = _transient_multiplier(rf_scal[S_SUME2, k], E)
    dj1dw = _dj1dw(k, nr, loo, rf_pvec, dok, ps, pse)
    wW = w / W

    for i in range(n):
        dx[i] = xn[i] - rf_vec[V_C, k, i]
    _dist_derivatives(k, rf_mat, dx, act, 2.0 * (hp[HP_PENALTY] / n), diag, meta, deriv)
    maxm = _max_abs_factor(k, rf_mat, diag)
    _cost_gradient(wW, dj1dw, deriv, diag)
    if meta:
        _cost_curvature(wW, dj1dw, _ddj1dwdw(k, nr, loo, rf_pvec, ps, pse), deriv, diag)
        _meta_update(k, rf_mat, deriv, tm, hp[HP_META_RATE], diag)
    _step_factor(k, rf_mat, deriv, tm, maxm, diag)
    _metric_from_factor(k, rf_mat, diag)
    _update_traces(k, nr, loo, tm, rf_pvec, dok)


@njit(cache=True)
def _check_add_projection(k, rf, hp):
    """Add a PLS direction if it pays off (reference ``lwpr_aux_check_add_projection``)."""
    _, rf_pmat, rf_pvec, _, rf_scal, rf_int = rf
    n = rf_pvec.shape[2]
    nreg = rf_int[I_NREG, k]
    if nreg >= n:
        return
    mse_n = rf_pvec[PV_SUMECV2, k, nreg - 1] / rf_pvec[PV_SUMW, k, nreg - 1] + 1e-10
    mse_n1 = rf_pvec[PV_SUMECV2, k, nreg - 2] / rf_pvec[PV_SUMW, k, nreg - 2] + 1e-10
    nd = rf_pvec[PV_NDATA, k, nreg - 1]
    if (
        mse_n < hp[HP_ADD_THRESHOLD] * mse_n1
        and nd > 0.99 * rf_pvec[PV_NDATA, k, 0]
        and nd * (1.0 - rf_pvec[PV_LAMBDA, k, nreg - 1]) > 0.5
    ):
        r = nreg
        rf_pvec[PV_SSS2, k, r] = hp[HP_INIT_S2]
        rf_pmat[PM_U, k, r, r] = 1.0
        rf_pmat[PM_P, k, r, r] = 1.0
        rf_pvec[PV_SUMW, k, r] = 1e-10
        rf_pvec[PV_LAMBDA, k, r] = hp[HP_INIT_LAMBDA]
        rf_int[I_NREG, k] = nreg + 1
        rf_scal[S_SSP, k] = 0.0


@njit(cache=True)
def _advance_forgetting(k, rf, tau, final_lam):
    """Count the sample in n_data and move each lambda along its schedule to final_lam."""
    _, _, rf_pvec, _, _, rf_int = rf
    for r in range(rf_int[I_NREG, k]):
        lam = rf_pvec[PV_LAMBDA, k, r]
        rf_pvec[PV_NDATA, k, r] = rf_pvec[PV_NDATA, k, r] * lam + 1.0
        rf_pvec[PV_LAMBDA, k, r] = tau * lam + final_lam * (1.0 - tau)


@njit(cache=True)
def _wider_rf(i, j, rf_mat):
    """Of RFs ``i`` and ``j`` the one with the smaller trace of D: the reference prunes it."""
    tr_i = 0.0
    tr_j = 0.0
    for a in range(rf_mat.shape[2]):
        tr_i += rf_mat[MAT_D, i, a, a]
        tr_j += rf_mat[MAT_D, j, a, a]
    return i if tr_i < tr_j else j


@njit(cache=True)
def update_submodel(X, y, start, n_rf, rf, hp, flags, init):
    """Train one sub-model (one output) on samples ``X[start:]``, ``y[start:]`` in order.

    Parameters
    ----------
    X : (N, n) float64, normalised inputs.
    y : (N,) float64, normalised targets of this output.
    start : int, first sample to process.
    n_rf : int, number of RFs in use (slots ``0..n_rf-1``).
    rf : tuple of the state arrays (see module docstring), modified in place.
    hp, flags, init : hyper-parameters (see ``HP_*``, ``F_*``, ``INIT_*``).

    Returns
    -------
    (stop, n_rf, n_pruned) : samples ``start..stop-1`` were processed. ``stop < N`` means
    the RF capacity is exhausted: the caller must grow the arrays and call again.
    """
    rf_mat, _, _, rf_vec, rf_scal, rf_int = rf
    N, n = X.shape
    cap = rf_scal.shape[1]
    diag = flags[F_DIAG] != 0
    meta = flags[F_META] != 0
    update_d = flags[F_UPDATE_D] != 0
    kern = flags[F_KERNEL]
    w_gen = hp[HP_W_GEN]
    w_prune = hp[HP_W_PRUNE]
    tau = hp[HP_TAU_LAMBDA]
    final_lam = hp[HP_FINAL_LAMBDA]

    xc = np.empty(n)
    xmz = np.empty(n)
    reg_ws = _regression_workspace(n)
    metric_ws = _metric_workspace(n)
    cand = np.empty(cap, dtype=np.int64)
    qs = np.empty(cap)
    q_skip = _q_limit(min(W_UPDATE_MIN, 0.1 * w_gen, w_prune), kern)
    n_pruned = 0

    for t in range(start, N):
        if n_rf >= cap:
            return t, n_rf, n_pruned
        xn = X[t]
        yn = y[t]
        w_max = 0.0
        w_sec = 0.0
        ind_max = -1
        ind_sec = -1
        # RFs outside the candidates have w below every threshold that matters (update,
        # 0.1*w_gen, w_prune), so skipping them changes no decision.
        nc = _candidates(xn, n_rf, rf_mat, rf_vec, diag, q_skip, xc, cand, qs)
        for ic in range(nc):
            k = cand[ic]
            act = _kernel_w(qs[ic], kern)
            w = act[0]
            if w > w_sec:
                if w > w_max:
                    ind_sec = ind_max
                    w_sec = w_max
                    ind_max = k
                    w_max = w
                else:
                    ind_sec = k
                    w_sec = w
            if w > W_UPDATE_MIN:
                rf_scal[S_W, k] = w
                ymz = _update_means(k, xn, yn, w, rf, xmz)
                err = _update_regression(k, xmz, ymz, w, rf, reg_ws)
                if update_d:
                    _update_distance_metric(k, xn, act, err, rf, hp, diag, meta, metric_ws)
                _check_add_projection(k, rf, hp)
                _advance_forgetting(k, rf, tau, final_lam)

        if w_max <= w_gen:
            tmpl = -1
            if w_max > 0.1 * w_gen and rf_int[I_TRUST, ind_max] != 0:
                tmpl = ind_max
            _init_rf(n_rf, tmpl, xn, yn, rf, hp, init)
            n_rf += 1
        elif w_sec > w_prune:
            prune = _wider_rf(ind_max, ind_sec, rf_mat)
            if prune < n_rf - 1:
                _copy_rf(prune, n_rf - 1, rf)
            n_rf -= 1
            n_pruned += 1
    return N, n_rf, n_pruned


@njit(cache=True, inline="always")
def _predict_row(xn, n_rf, rf, diag, kern, cutoff, q_max, want_conf, xc, xu, s, cand, qs):
    """Normalised prediction, confidence bound (reference ``lwpr_aux_predict_conf_one_T``;
    ``NO_SUPPORT_CONF`` where no RF is active; 0 unless ``want_conf``) and maximal activation
    of one output at one normalised query ``xn`` (n,); ``xc``, ``xu``, ``s`` (n,) and ``cand``,
    ``qs`` (>= n_rf) are workspace."""
    rf_mat, rf_pmat, rf_pvec, rf_vec, rf_scal, rf_int = rf
    n = xn.shape[0]
    w_max = 0.0
    sum_w = 0.0
    sum_wy = 0.0
    sum_wyy = 0.0
    sum_conf = 0.0
    nc = _candidates(xn, n_rf, rf_mat, rf_vec, diag, q_max, xc, cand, qs)
    for ic in range(nc):
        k = cand[ic]
        w, _, _ = _kernel_w(qs[ic], kern)
        if w > w_max:
            w_max = w
        if w > cutoff and rf_int[I_TRUST, k] != 0:
            nr = rf_int[I_NREG, k]
            if nr > 1 and rf_pvec[PV_NDATA, k, nr - 1] <= 2 * n:
                nr -= 1
            for i in range(n):
                xc[i] = xn[i] - rf_vec[V_MEANX, k, i]
            _project(n, nr, k, rf_pmat, xc, xu, s)
            yp = rf_scal[S_BETA0, k]
            sig = 0.0
            for i in range(nr):
                yp += s[i] * rf_pvec[PV_BETA, k, i]
                sig += s[i] * s[i] / rf_pvec[PV_SSS2, k, i]
            if want_conf:
                # Guard the dof-corrected variance denominator against ~0 just after
                # creation / a new projection (reference would divide by ~0).
                den = rf_pvec[PV_SUMW, k, nr - 1] - rf_scal[S_SSP, k]
                if den < 1e-10:
                    den = 1e-10
                sig = rf_pvec[PV_SUMECV2, k, nr - 1] / den * (1.0 + w * sig)
                sum_wyy += w * yp * yp
                sum_conf += w * sig
            sum_wy += w * yp
            sum_w += w
    ym, conf = _combined(sum_w, sum_wy, sum_wyy, sum_conf, want_conf)
    return ym, conf, w_max


@njit(cache=True, inline="always")
def _combined(sum_w, sum_wy, sum_wyy, sum_conf, want_conf):
    """The prediction and confidence bound from the active RFs' weighted sums
    (``NO_SUPPORT_CONF`` where none is active; 0 unless ``want_conf``)."""
    if sum_w > 0.0:
        ym = sum_wy / sum_w
        conf = np.sqrt(abs(sum_conf + sum_wyy - sum_wy * ym)) / sum_w if want_conf else 0.0
        return ym, conf
    return 0.0, NO_SUPPORT_CONF if want_conf else 0.0


@njit(cache=True)
def predict_submodel(X, n_rf, rf, flags, cutoff, want_conf, out_y, out_conf, out_wmax):
    """Predict one output at all rows of normalised ``X`` (N, n) from the state tuple ``rf``.

    Writes the normalised prediction to ``out_y`` (N,), the confidence bound to ``out_conf``
    (N,) if ``want_conf``, and the maximal activation to ``out_wmax`` (N,) (see
    :func:`_predict_row`).
    """
    N, n = X.shape
    diag = flags[F_DIAG] != 0
    kern = flags[F_KERNEL]
    xc = np.empty(n)
    xu = np.empty(n)
    s = np.empty(n)
    # Skip the exp (and everything else) for RFs that cannot exceed the cutoff.
    cand = np.empty(max(n_rf, 1), dtype=np.int64)
    qs = np.empty(max(n_rf, 1))
    q_max = _q_limit(cutoff, kern)
    for t in range(N):
        y, conf, w_max = _predict_row(
            X[t], n_rf, rf, diag, kern, cutoff, q_max, want_conf, xc, xu, s, cand, qs
        )
        out_y[t] = y
        out_wmax[t] = w_max
        if want_conf:
            out_conf[t] = conf


@njit(cache=True)
def predict_jacobian_submodel(X, n_rf, rf, flags, cutoff, out_y, out_j):
    """Prediction (N,) and gradient d y / d x (N, n), both in normalised units.

    Reference ``lwpr_aux_predict_one_J_T``; the local slope is obtained by reverse-mode
    differentiation through the PLS projection chain instead of forming d s / d x.
    """
    rf_mat, rf_pmat, rf_pvec, rf_vec, rf_scal, rf_int = rf
    N, n = X.shape
    diag = flags[F_DIAG] != 0
    kern = flags[F_KERNEL]
    xc = np.empty(n)
    xu = np.empty(n)
    s = np.empty(n)
    dxv = np.empty(n)
    g = np.empty(n)
    sum_dwdx = np.empty(n)
    sum_yd = np.empty(n)
    cand = np.empty(max(n_rf, 1), dtype=np.int64)
    qs = np.empty(max(n_rf, 1))
    q_max = _q_limit(cutoff, kern)
    for t in range(N):
        xn = X[t]
        sum_w = 0.0
        sum_wy = 0.0
        for i in range(n):
            sum_dwdx[i] = 0.0
            sum_yd[i] = 0.0
        nc = _candidates(xn, n_rf, rf_mat, rf_vec, diag, q_max, xc, cand, qs)
        for ic in range(nc):
            k = cand[ic]
            for i in range(n):
                xc[i] = xn[i] - rf_vec[V_C, k, i]
            w, dwdq, _ = _kernel_w(qs[ic], kern)
            if w > cutoff and rf_int[I_TRUST, k] != 0:
                # dq/dx = 2 D (x - c)
                for j in range(n):
                    acc = 0.0
                    for i in range(n):
                        acc += rf_mat[MAT_D, k, j, i] * xc[i]
                    dxv[j] = acc
                nr = rf_int[I_NREG, k]
                if nr > 1 and rf_pvec[PV_NDATA, k, nr - 1] <= 2 * n:
                    nr -= 1
                for i in range(n):
                    xc[i] = xn[i] - rf_vec[V_MEANX, k, i]
                _project(n, nr, k, rf_pmat, xc, xu, s)
                yp = rf_scal[S_BETA0, k]
                for i in range(nr):
                    yp += s[i] * rf_pvec[PV_BETA, k, i]
                # Adjoint a_j = d(sum beta s)/d xres_j: a_j = a_{j+1} + U_j (beta_j - P_j·a_{j+1}).
                for i in range(n):
                    g[i] = 0.0
                for j in range(nr - 1, -1, -1):
                    pa = 0.0
                    for i in range(n):
                        pa += rf_pmat[PM_P, k, j, i] * g[i]
                    coef = rf_pvec[PV_BETA, k, j] - pa
                    for i in range(n):
                        g[i] += rf_pmat[PM_U, k, j, i] * coef
                sum_w += w
                sum_wy += w * yp
                for i in range(n):
                    dw = 2.0 * dwdq * dxv[i]
                    sum_dwdx[i] += dw
                    sum_yd[i] += yp * dw + w * g[i]
        if sum_w > 0.0:
            ym = sum_wy / sum_w
            out_y[t] = ym
            for i in range(n):
                out_j[t, i] = (sum_yd[i] - ym * sum_dwdx[i]) / sum_w
        else:
            out_y[t] = 0.0
            for i in range(n):
                out_j[t, i] = 0.0


@njit(cache=True)
def update_input_stats(X, mean_x, var_x, n_seen):
    """Running mean/variance of the raw inputs (informational, as in the reference)."""
    N, n = X.shape
    for t in range(N):
        nd = float(n_seen + t)
        inv = 1.0 / (nd + 1.0)
        for i in range(n):
            mean_x[i] = (mean_x[i] * nd + X[t, i]) * inv
            d = X[t, i] - mean_x[i]
            var_x[i] = (var_x[i] * nd + d * d) * inv


@njit(cache=True)
def prepare_batch(X, Y, norm_in, norm_out, mean_x, var_x, n_seen, Xn, Yn):
    """Check finiteness, normalise, and update the running input statistics.

    ``X`` (N, n) and ``Y`` (N, n_out) raw; writes ``Xn`` (N, n) and ``Yn`` (n_out, N, output
    rows contiguous for the per-output kernels). Returns -1 on success; otherwise the flat
    index of the first non-finite entry, in X if < N*n else (index - N*n) in Y, and
    nothing is modified. One compiled call keeps the per-sample Python overhead small.
    """
    N, n = X.shape
    n_out = Y.shape[1]
    for t in range(N):
        for i in range(n):
            if not np.isfinite(X[t, i]):
                return t * n + i
    for t in range(N):
        for d in range(n_out):
            if not np.isfinite(Y[t, d]):
                return N * n + t * n_out + d
    for t in range(N):
        for i in range(n):
            Xn[t, i] = X[t, i] / norm_in[i]
        for d in range(n_out):
            Yn[d, t] = Y[t, d] / norm_out[d]
    update_input_stats(X, mean_x, var_x, n_seen)
    return -1
