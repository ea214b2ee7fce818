"""Numba-compiled rollouts of :class:`rompla.learning.model.LWPRModel`.

A rollout of T control periods of N branches used to be T Python calls of ``predict_next``,
each a batched LWPR prediction plus a dozen NumPy calls; on the few receptive fields of an
early model the calls, not the arithmetic, took most of the planner's and GAL-MPC's time.
Here the whole rollout is one call, and its arithmetic is ``predict_next``'s, operation for
operation, so a rollout equals stepping the model bit for bit.

A model reaches the kernels as one tuple, ``LWPRModel.compiled()``::

    (inputs, circular, learned, kinematic, dt, periodic, norm_in, norm_out, cap, prediction)

(see :func:`step`), ``prediction`` being LWPR's state ``(subs, n_rfs, flags, cutoff)`` for
:func:`step`, bit for bit ``predict_next``, or its local-linear form (:mod:`._local_form`) for
:func:`local_period`, equal up to rounding and several times faster: what GAL-MPC's cost
(:mod:`rompla.control._cost_kernels`) and Blind-RRT, in phase 1 and re-planning
(:func:`local_rollout`), step with.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from rompla.learning import _local_form
from rompla.learning._lwpr_kernels import F_DIAG, F_KERNEL, _predict_row, _q_limit

TWO_PI = 2 * np.pi


@njit(cache=True)
def workspace(model):
    """Scratch arrays of :func:`step`."""
    n_in = model[6].size
    width = max(1, model[9][1].max())
    xn, xc, xu, s = np.empty(n_in), np.empty(n_in), np.empty(n_in), np.empty(n_in)
    return xn, xc, xu, np.empty(width, dtype=np.int64), np.empty(width), s


@njit(cache=True, inline="always")
def normalised_input(x, u, inputs, circular, norm_in, xn):
    """The model's input ``(x[inputs], u) / norm_in`` into ``xn``, a ``circular`` input as
    its sine and cosine (``LWPRModel._x``)."""
    j = 0
    for k in range(inputs.size):
        v = x[inputs[k]]
        if circular[k]:
            xn[j] = np.sin(v) / norm_in[j]
            xn[j + 1] = np.cos(v) / norm_in[j + 1]
            j += 2
        else:
            xn[j] = v / norm_in[j]
            j += 1
    for k in range(u.size):
        xn[j + k] = u[k] / norm_in[j + k]


@njit(cache=True, inline="always")
def set_rate(x, d, y, conf, learned, dt, norm_out, nxt, std):
    """Output ``d``'s normalised rate ``y`` (confidence ``conf``) integrated into ``nxt``."""
    nxt[learned[d]] = x[learned[d]] + dt * (y * norm_out[d])
    std[learned[d]] = dt * (conf * norm_out[d])


@njit(cache=True, inline="always")
def wrapped(a, periodic):
    """``a`` wrapped into [-pi, pi) if ``periodic`` (``wrap_angles``' arithmetic)."""
    if periodic:
        return (a + np.pi) % TWO_PI - np.pi
    return a


@njit(cache=True, inline="always")
def integrate(x, kinematic, dt, periodic, cap, want_std, nxt, std):
    """The kinematic positions, the angle wrapping and the confidence cap of ``nxt``."""
    for p in range(kinematic.shape[0]):
        pos, vel = kinematic[p, 0], kinematic[p, 1]
        nxt[pos] = x[pos] + 0.5 * dt * (x[vel] + nxt[vel])
        std[pos] = 0.5 * dt * std[vel]
    for j in range(x.size):
        nxt[j] = wrapped(nxt[j], periodic[j])
        if want_std:
            std[j] = min(std[j], cap[j])


@njit(cache=True, inline="always")
def step(x, u, model, want_std, ws, nxt, std):
    """One control period of the model from state ``x`` (nx,) under action ``u`` (nu,).

    The model: input ``(x[inputs], u) / norm_in`` (``circular`` inputs as their sine and
    cosine); output ``d`` (LWPR sub-model ``subs[d]``
    with ``n_rfs[d]`` RFs) is the rate of state ``learned[d]`` in units of ``norm_out[d]``;
    each ``kinematic`` pair (position, velocity) integrates the position by the trapezoid
    rule; ``periodic`` dimensions are wrapped into [-pi, pi); the confidence (state units, if
    ``want_std``) is capped at ``cap``.  Writes ``nxt`` and ``std`` (nx,); ``x`` is not
    changed (it may not alias ``nxt``).
    """
    inputs, circular, learned, kinematic, dt, periodic, norm_in, norm_out, cap, prediction = model
    subs, n_rfs, flags, cutoff = prediction
    xn, xc, xu, cand, qs, s = ws
    diag = flags[F_DIAG] != 0
    kern = flags[F_KERNEL]
    q_max = _q_limit(cutoff, kern)
    normalised_input(x, u, inputs, circular, norm_in, xn)
    for j in range(x.size):
        nxt[j] = x[j]
    for d in range(learned.size):
        y, conf, _ = _predict_row(
            xn, n_rfs[d], subs[d], diag, kern, cutoff, q_max, want_std, xc, xu, s, cand, qs
        )
        set_rate(x, d, y, conf, learned, dt, norm_out, nxt, std)
    integrate(x, kinematic, dt, periodic, cap, want_std, nxt, std)


@njit(cache=True)
def rollout(states, actions, model, want_std, out, out_std):
    """Roll ``states`` (N, nx) forward through the actions (T, N, nu) of each period.

    Writes ``out`` (T, N, nx), entry ``t`` the state after ``t + 1`` periods, and its
    confidence to ``out_std`` (same shape) if ``want_std``.
    """
    T, N, _ = actions.shape
    nx = states.shape[1]
    ws = workspace(model)
    x = np.empty(nx)
    nxt = np.empty(nx)
    std = np.empty(nx)
    for i in range(N):
        for j in range(nx):
            x[j] = states[i, j]
        for t in range(T):
            step(x, actions[t, i], model, want_std, ws, nxt, std)
            for j in range(nx):
                x[j] = nxt[j]
                out[t, i, j] = nxt[j]
                if want_std:
                    out_std[t, i, j] = std[j]
    return out, out_std


@njit(cache=True, inline="always")
def local_period(
    x, u, inputs, circular, learned, kinematic, dt, periodic, norm_in, norm_out, cap, form,
    want_std, ws, xn, nxt, std,
):  # fmt: skip
    """:func:`step` with the local-linear form ``form`` (:mod:`._local_form`) and its
    workspace ``ws``; ``xn`` (n_in,) is scratch.  The model's tuple comes unpacked: a kernel
    takes every array out of its tuples once, before its loops."""
    offsets, centres_t, metric_t, metric, c0, b, mean, Q, F, diag, kern, cutoff = form
    w_all, w_act, active, xm = ws
    normalised_input(x, u, inputs, circular, norm_in, xn)
    _local_form.activations(xn, centres_t, metric_t, metric, diag, kern, cutoff, w_all)
    for o in range(learned.size):
        y, conf = _local_form.predict_output(
            xn, offsets[o], offsets[o + 1], c0, b, mean, Q, F, cutoff, want_std, w_all, w_act,
            active, xm,
        )  # fmt: skip
        set_rate(x, o, y, conf, learned, dt, norm_out, nxt, std)
    integrate(x, kinematic, dt, periodic, cap, want_std, nxt, std)


# Branches a thread of :func:`local_rollout` takes at a time, with one workspace.
CHUNK = 8


@njit(cache=True, parallel=True)
def local_rollout(states, actions, model, want_std, out, out_std):
    """:func:`rollout` through ``model`` with its local-linear form
    (``LWPRModel.compiled(local=True)``), the branches in parallel on numba's threads: each
    branch is computed alone, so the result is the same on any number of threads."""
    inputs, circular, learned, kinematic, dt, periodic, norm_in, norm_out, cap, form = model
    T, N, _ = actions.shape
    nx = states.shape[1]
    for chunk in prange((N + CHUNK - 1) // CHUNK):
        ws = _local_form.workspace(form)
        xn = np.empty(norm_in.size)
        x = np.empty(nx)
        nxt = np.empty(nx)
        std = np.zeros(nx)
        for i in range(chunk * CHUNK, min(N, (chunk + 1) * CHUNK)):
            for j in range(nx):
                nxt[j] = states[i, j]
            for t in range(T):
                for j in range(nx):
                    x[j] = nxt[j]
                local_period(
                    x, actions[t, i], inputs, circular, learned, kinematic, dt, periodic,
                    norm_in, norm_out, cap, form, want_std, ws, xn, nxt, std,
                )  # fmt: skip
                for j in range(nx):
                    out[t, i, j] = nxt[j]
                    if want_std:
                        out_std[t, i, j] = std[j]
    return out, out_std
