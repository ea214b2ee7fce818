"""GAL-MPC's population cost in one compiled call: the rollout of every candidate plan through
an LWPR model and eq. 4's cost along it, with no Python per candidate or per period.

The arithmetic is :class:`rompla.control.galmpc.TrackingCost`'s on the states the model
predicts in its local-linear form (:mod:`rompla.learning._local_form`, equal to
``predict_next`` up to rounding); a test holds the costs to 1e-9.  The cost
reaches the kernel as one tuple, ``TrackingCost.compiled()``::

    (weights, d, K, periodic, rail, low, high, rail_penalty)
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from rompla.learning import _local_form
from rompla.learning._model_kernels import local_period, wrapped


@njit(cache=True, inline="always")
def _stage(x, std, ref, weights, d, K, periodic, rail, low, high, rail_penalty):
    """Eq. 4 of predicted state ``x`` with confidence ``std`` against ``ref``, plus the rail
    penalty of ``x``."""
    err = 0.0
    for j in range(x.size):
        e = wrapped(x[j] - ref[j], periodic[j]) * weights[j]
        err += e * e
    total = np.sqrt(err)
    if K > 0:
        sig = 0.0
        q = 0.0
        for j in range(x.size):
            sw = std[j] * weights[j]
            sig += sw * sw
            e = wrapped(x[j] + 2.0 * std[j] - ref[j], periodic[j])
            q += e * e / d[j]
        total -= K * np.sqrt(sig) * np.exp(-0.5 * q)
    if rail_penalty > 0:
        weighted = 0.0
        for j in range(x.size):
            if rail[j]:
                excess = max(low[j] - x[j], 0.0) + max(x[j] - high[j], 0.0)
                weighted += excess * weights[j]
        if weighted > 0:
            total += rail_penalty * (1.0 + weighted)
    return total


@njit(cache=True, parallel=True)
def population_costs(state, plans, block_of_step, targets, model, cost, costs, first):
    """Summed cost of each plan (P, H, nu) from ``state`` (nx,) through ``model``
    (``LWPRModel.compiled(local=True)``), for a cost without the model's confidence (K = 0;
    :func:`population_costs_std` for K > 0).

    Period ``t`` applies block ``block_of_step[t]`` of a plan and is compared with
    ``targets[t]`` (T, nx).  Writes ``costs`` (P,), inf for a plan the model cannot predict
    (NaN), and each plan's first predicted state to ``first`` (P, nx).

    The plans are shared among numba's threads (``numba.set_num_threads``); each plan's cost
    is computed alone, so the result does not depend on how many there are.  Compiled as a
    parallel loop it is faster on one thread too (1.5 against 2.5 ms on the main job's
    controller): numba compiles a parallel loop's body knowing that its arrays do not alias.
    """
    _population(state, plans, block_of_step, targets, model, cost, costs, first, False)


@njit(cache=True, parallel=True)
def population_costs_std(state, plans, block_of_step, targets, model, cost, costs, first):
    """:func:`population_costs` for a cost with the model's confidence (K > 0)."""
    _population(state, plans, block_of_step, targets, model, cost, costs, first, True)


@njit(cache=True, inline="always")
def _population(state, plans, block_of_step, targets, model, cost, costs, first, want_std):
    # ``want_std`` a constant of each entry point: the loop without the confidence is half as
    # long, and only the one a cost uses is compiled (each takes ~20 s).
    # Every array out of its tuple once, here: see _local_form.activations.
    inputs, circular, learned, kinematic, dt, periodic, norm_in, norm_out, cap, form = model
    weights, d, K, task_periodic, rail, low, high, rail_penalty = cost
    for p in prange(plans.shape[0]):
        _plan_cost(
            p, state, plans, block_of_step, targets, inputs, circular, learned, kinematic, dt,
            periodic, norm_in, norm_out, cap, form, weights, d, K, task_periodic, rail, low, high,
            rail_penalty, costs, first, want_std,
        )  # fmt: skip


@njit(cache=True, inline="always")
def _plan_cost(
    p, state, plans, block_of_step, targets, inputs, circular, learned, kinematic, dt, periodic,
    norm_in, norm_out, cap, form, weights, d, K, task_periodic, rail, low, high, rail_penalty,
    costs, first, want_std,
):  # fmt: skip
    """Plan ``p``'s summed cost into ``costs[p]`` and its first predicted state into
    ``first[p]``."""
    ws = _local_form.workspace(form)
    nx = state.size
    xn = np.empty(norm_in.size)
    x = np.empty(nx)
    nxt = np.empty(nx)
    std = np.zeros(nx)
    # nxt: the state each period starts from; what the model does not predict carries over.
    for j in range(nx):
        nxt[j] = state[j]
    total = 0.0
    for t in range(block_of_step.size):
        for j in range(nx):
            x[j] = nxt[j]
        local_period(
            x, plans[p, block_of_step[t]], inputs, circular, learned, kinematic, dt,
            periodic, norm_in, norm_out, cap, form, want_std, ws, xn, nxt, std,
        )  # fmt: skip
        if t == 0:
            for j in range(nx):
                first[p, j] = nxt[j]
        total += _stage(
            nxt, std, targets[t], weights, d, K, task_periodic, rail, low, high, rail_penalty
        )
    # NaN propagates through the model and the cost, so one test at the end suffices.
    costs[p] = total if np.isfinite(total) else np.inf
