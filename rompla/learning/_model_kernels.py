"""Numba-compiled rollouts of :class:`rompla.learning.model.LWPRModel`.

A rollout of T control periods of N branches used to be T Python calls of ``predict_next``,
each a batched LWPR prediction plus a dozen NumPy calls; on the few receptive fields of an
early model the calls, not the arithmetic, took most of the planner's and GAL-MPC's time.
Here the whole rollout is one call, and its arithmetic is ``predict_next``'s, operation for
operation, so a rollout equals stepping the model bit for bit.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from rompla.learning._lwpr_kernels import F_DIAG, F_KERNEL, _predict_row, _q_limit

TWO_PI = 2 * np.pi


@njit(cache=True)
def rollout(
    states,
    actions,
    inputs,
    learned,
    kinematic,
    dt,
    periodic,
    norm_in,
    norm_out,
    subs,
    n_rfs,
    flags,
    cutoff,
    want_std,
    cap,
    out,
    out_std,
):
    """Roll ``states`` (N, nx) forward through the actions (T, N, nu) of each period.

    The model: input ``(state[inputs], action) / norm_in``; output ``d`` (LWPR sub-model
    ``subs[d]`` with ``n_rfs[d]`` RFs) is the rate of state ``learned[d]`` in units of
    ``norm_out[d]``; each ``kinematic`` pair (position, velocity) integrates the position by the
    trapezoid rule; ``periodic`` dimensions are wrapped into [-pi, pi); the confidence (state
    units, if ``want_std``) is capped at ``cap``.  Writes ``out`` (T, N, nx) and ``out_std``.
    """
    T, N, nu = actions.shape
    nx = states.shape[1]
    n_in = inputs.size + nu
    diag = flags[F_DIAG] != 0
    kern = flags[F_KERNEL]
    q_max = _q_limit(cutoff, kern)
    width = max(1, n_rfs.max())
    xn = np.empty(n_in)
    xc = np.empty(n_in)
    xu = np.empty(n_in)
    s = np.empty(n_in)
    cand = np.empty(width, dtype=np.int64)
    qs = np.empty(width)
    x = np.empty(nx)
    nxt = np.empty(nx)
    std = np.empty(nx)
    for i in range(N):
        for j in range(nx):
            x[j] = states[i, j]
        for t in range(T):
            for j in range(inputs.size):
                xn[j] = x[inputs[j]] / norm_in[j]
            for j in range(nu):
                xn[inputs.size + j] = actions[t, i, j] / norm_in[inputs.size + j]
            for j in range(nx):
                nxt[j] = x[j]
            for d in range(learned.size):
                y, conf, _ = _predict_row(
                    xn, n_rfs[d], subs[d], diag, kern, cutoff, q_max, want_std, xc, xu, s,
                    cand, qs,
                )  # fmt: skip
                nxt[learned[d]] = x[learned[d]] + dt * (y * norm_out[d])
                std[learned[d]] = dt * (conf * norm_out[d])
            for p in range(kinematic.shape[0]):
                pos, vel = kinematic[p, 0], kinematic[p, 1]
                nxt[pos] = x[pos] + 0.5 * dt * (x[vel] + nxt[vel])
                std[pos] = 0.5 * dt * std[vel]
            for j in range(nx):
                if periodic[j]:
                    nxt[j] = (nxt[j] + np.pi) % TWO_PI - np.pi
                x[j] = nxt[j]
                out[t, i, j] = nxt[j]
                if want_std:
                    out_std[t, i, j] = min(std[j], cap[j])
    return out, out_std
