"""LWPR benchmark: accuracy on the 2-D cross function and cart-pole dynamics, and speed.

``run()`` returns a JSON-serialisable dict; ``format_table()`` renders it next to the
reference figures of the reference C library (Klanke, Vijayakumar & Schaal 2008) as
measured on the same kind of machine.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from rompla.learning.lwpr import LWPR

#: Reference C-library figures: cross nMSE per epoch and RF count; cart-pole nMSE/RFs.
REFERENCE: dict[str, Any] = {
    "cross": {"epochs": [1, 5, 10, 20], "nmse": [0.149, 0.071, 0.048, 0.037], "n_rf": 40},
    "cartpole": {"20000": {"nmse": 0.021, "n_rf": 413}, "5000": {"nmse": 0.056, "n_rf": 267}},
    "targets": {
        "nmse_rel_tol": 0.10,
        "rf_factor": 1.5,
        "updates_per_s": 44_000,
        "batched_predict_points_per_s": 250_000,
    },
}

CROSS_PARAMS: dict[str, Any] = {
    "init_D": 25.0,
    "init_alpha": 250.0,
    "w_gen": 0.2,
    "diag_only": False,
    "meta": True,
    "meta_rate": 250.0,
}

# Half-ranges of (theta, theta_dot, x_dot, x, F); inputs are normalised by these.
_CP_HALF_RANGE = np.array([np.pi, 10.0, 5.0, 3.0, 10.0])

# Output normalisation: about the standard deviation of theta_ddot over the input box
# (12.2), fixed so that the model does not peek at the training data.
_CP_NORM_OUT = 12.0

# Reference-library defaults (init_alpha=50, penalty=1e-6, w_prune=1, no meta) except
# w_gen: 0.15 instead of 0.1 buys ~8 % lower nMSE for ~1.4x the RFs (0.1 gives 0.0237 at
# 364 RFs for 20k samples, i.e. fewer RFs than the reference but 13 % higher nMSE).
CARTPOLE_PARAMS: dict[str, Any] = {
    "init_D": 5.0,
    "init_alpha": 50.0,
    "w_gen": 0.15,
    "w_prune": 1.0,
    "penalty": 1e-6,
    "diag_only": True,
    "meta": False,
}


def _cross(X: np.ndarray) -> np.ndarray:
    x1, x2 = X[:, 0], X[:, 1]
    return np.maximum(
        np.maximum(np.exp(-10.0 * x1**2), np.exp(-50.0 * x2**2)),
        1.25 * np.exp(-5.0 * (x1**2 + x2**2)),
    )


def _cartpole_theta_ddot(X: np.ndarray) -> np.ndarray:
    """Angular acceleration of the classic cart-pole (Barto, Sutton & Anderson 1983)."""
    g, m_c, m_p, length, mu_c, mu_p = 9.8, 1.0, 0.1, 0.5, 0.0005, 0.000002
    th, th_d, x_d, F = X[:, 0], X[:, 1], X[:, 2], X[:, 4]
    m = m_c + m_p
    s, c = np.sin(th), np.cos(th)
    tmp = (-F - m_p * length * th_d**2 * s + mu_c * np.sign(x_d)) / m
    num = g * s + c * tmp - mu_p * th_d / (m_p * length)
    return num / (length * (4.0 / 3.0 - m_p * c**2 / m))


def _cartpole_data(rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    X = rng.uniform(-1.0, 1.0, (n, 5)) * _CP_HALF_RANGE
    return X, _cartpole_theta_ddot(X)[:, None]


def _nmse(pred: np.ndarray, target: np.ndarray) -> float:
    return float(np.mean((pred - target) ** 2) / np.var(target))


def _cartpole_model() -> LWPR:
    return LWPR(5, 1, norm_in=_CP_HALF_RANGE, norm_out=[_CP_NORM_OUT], **CARTPOLE_PARAMS)


def _bench_cross(seeds: int, epochs: list[int]) -> dict[str, Any]:
    g = np.linspace(-1.0, 1.0, 41)
    grid = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    y_grid = _cross(grid)
    nmse = np.zeros((seeds, len(epochs)))
    n_rf = np.zeros(seeds)
    for seed in range(seeds):
        rng = np.random.default_rng(seed)
        X = rng.uniform(-1.0, 1.0, (500, 2))
        Y = _cross(X) + 0.1 * rng.standard_normal(500)
        model = LWPR(2, 1, **CROSS_PARAMS)
        for ep in range(1, max(epochs) + 1):
            order = rng.permutation(500)
            model.partial_fit(X[order], Y[order, None])
            if ep in epochs:
                nmse[seed, epochs.index(ep)] = _nmse(model.predict(grid)[:, 0], y_grid)
        n_rf[seed] = model.n_receptive_fields_[0]
    return {
        "epochs": epochs,
        "nmse": nmse.mean(axis=0).tolist(),
        "nmse_per_seed": nmse.tolist(),
        "n_rf": float(n_rf.mean()),
        "params": dict(CROSS_PARAMS),
    }


def _bench_cartpole(seeds: int, sizes: list[int], n_test: int) -> dict[str, Any]:
    out: dict[str, Any] = {
        "params": {
            **CARTPOLE_PARAMS,
            "norm_in": _CP_HALF_RANGE.tolist(),
            "norm_out": [_CP_NORM_OUT],
        }
    }
    for n_train in sizes:
        nmse, n_rf = [], []
        for seed in range(seeds):
            rng = np.random.default_rng(1000 + seed)
            X, Y = _cartpole_data(rng, n_train)
            Xt, Yt = _cartpole_data(rng, n_test)
            model = _cartpole_model()
            model.partial_fit(X, Y)
            nmse.append(_nmse(model.predict(Xt)[:, 0], Yt[:, 0]))
            n_rf.append(model.n_receptive_fields_[0])
        out[str(n_train)] = {
            "nmse": float(np.mean(nmse)),
            "nmse_per_seed": nmse,
            "n_rf": float(np.mean(n_rf)),
        }
    return out


def _rate(fn, count: int, min_time: float = 0.3) -> float:
    """Calls per second of ``fn`` (best of repeated timing blocks)."""
    best = np.inf
    t_total = 0.0
    while t_total < min_time or not np.isfinite(best):
        t0 = time.perf_counter()
        for _ in range(count):
            fn()
        dt = time.perf_counter() - t0
        t_total += dt
        best = min(best, dt / count)
    return 1.0 / best


def _bench_speed(n_train: int) -> dict[str, Any]:
    rng = np.random.default_rng(1000)  # same data as the first accuracy seed
    X, Y = _cartpole_data(rng, n_train)
    Xq, _ = _cartpole_data(rng, 1000)

    # Warm the numba caches so that compile time is not measured.
    _cartpole_model().partial_fit(X[:50], Y[:50]).predict(Xq[:5], return_std=True)

    model = _cartpole_model()
    t0 = time.perf_counter()
    model.partial_fit(X, Y)
    t_batch = time.perf_counter() - t0
    n_rf_batch = model.n_receptive_fields_[0]

    single = _cartpole_model()
    t0 = time.perf_counter()
    for i in range(n_train):
        single.partial_fit(X[i], Y[i])
    t_single = time.perf_counter() - t0
    identical = bool(
        np.array_equal(single.predict(Xq), model.predict(Xq))
        and single.n_receptive_fields_ == model.n_receptive_fields_
    )

    x1 = Xq[0]
    pred_single = _rate(lambda: model.predict(x1), 2000)
    batched = {}
    for b in (1, 10, 100, 1000):
        xb = Xq[:b]
        batched[str(b)] = b * _rate(lambda xb=xb: model.predict(xb), max(1, 2000 // b))
    return {
        "n_train": n_train,
        "n_rf": n_rf_batch,
        "updates_per_s_batch": n_train / t_batch,
        "updates_per_s_single": n_train / t_single,
        "single_equals_batch": identical,
        "predict_single_per_s": pred_single,
        "predict_points_per_s": batched,
    }


def run(*, seeds: int = 5, quick: bool = False) -> dict[str, Any]:
    """Run the LWPR benchmark.

    Parameters
    ----------
    seeds : int, default 5
        Number of random seeds (data sets) averaged for the accuracy figures.
    quick : bool, default False
        Smoke-test size: one seed, 5 cross epochs, 2,000 cart-pole samples.

    Returns
    -------
    dict
        JSON-serialisable results: ``cross``, ``cartpole``, ``speed``, ``reference``.
    """
    if quick:
        seeds = 1
        cross_epochs = [1, 5]
        cp_sizes = [2000]
        n_test = 500
        n_speed = 2000
    else:
        cross_epochs = [1, 5, 10, 20]
        cp_sizes = [5000, 20000]
        n_test = 2000
        n_speed = 20000
    t0 = time.perf_counter()
    result = {
        "quick": quick,
        "seeds": seeds,
        "cross": _bench_cross(seeds, cross_epochs),
        "cartpole": _bench_cartpole(seeds, cp_sizes, n_test),
        "speed": _bench_speed(n_speed),
        "reference": REFERENCE,
    }
    result["wall_time_s"] = time.perf_counter() - t0
    return result


def format_table(result: dict[str, Any]) -> str:
    """Render :func:`run` output as a plain-text table against the reference figures."""
    ref = result.get("reference", REFERENCE)
    tgt = ref["targets"]
    lines: list[str] = []
    seeds = result.get("seeds", "?")
    lines.append(f"LWPR benchmark (mean of {seeds} seed(s){', QUICK' if result['quick'] else ''})")
    lines.append("")

    cr = result["cross"]
    rc = ref["cross"]
    lines.append("Cross 2-D (500 pts, sigma=0.1, full D, meta) - nMSE on 41x41 grid")
    lines.append(f"  {'epoch':>6} {'rompla':>9} {'reference':>10} {'ratio':>7}")
    for ep, v in zip(cr["epochs"], cr["nmse"]):
        r = rc["nmse"][rc["epochs"].index(ep)] if ep in rc["epochs"] else None
        rs = f"{r:10.3f} {v / r:7.2f}" if r else f"{'-':>10} {'-':>7}"
        lines.append(f"  {ep:>6} {v:9.3f} {rs}")
    lines.append(f"  {'#RFs':>6} {cr['n_rf']:9.1f} {rc['n_rf']:10d} {cr['n_rf'] / rc['n_rf']:7.2f}")
    lines.append("")

    cp = result["cartpole"]
    lines.append("Cart-pole theta_ddot (5-D, diag D, init_D=5, one pass) - nMSE on held-out")
    lines.append(f"  {'samples':>8} {'nMSE':>8} {'ref':>7} {'ratio':>6} {'#RFs':>7} {'ref':>5}")
    for key, v in cp.items():
        if key == "params":
            continue
        r = ref["cartpole"].get(key)
        if r:
            lines.append(
                f"  {key:>8} {v['nmse']:8.4f} {r['nmse']:7.3f} {v['nmse'] / r['nmse']:6.2f} "
                f"{v['n_rf']:7.1f} {r['n_rf']:5d}"
            )
        else:
            lines.append(f"  {key:>8} {v['nmse']:8.4f} {'-':>7} {'-':>6} {v['n_rf']:7.1f}")
    params = ", ".join(f"{k}={v}" for k, v in cp["params"].items() if k != "norm_in")
    params += ", norm_in=(pi, 10, 5, 3, 10)"
    lines.append(f"  params: {params}")
    lines.append("")

    sp = result["speed"]
    lines.append(f"Speed, cart-pole model ({sp['n_train']} samples, {sp['n_rf']} RFs)")
    lines.append(
        f"  updates/s, one call      {sp['updates_per_s_batch']:12,.0f}  "
        f"(target >= {tgt['updates_per_s']:,})"
    )
    lines.append(
        f"  updates/s, 1 sample/call {sp['updates_per_s_single']:12,.0f}  "
        f"(same model: {sp['single_equals_batch']})"
    )
    lines.append(f"  predict, single point/s  {sp['predict_single_per_s']:12,.0f}")
    for b, v in sp["predict_points_per_s"].items():
        note = f"  (target >= {tgt['batched_predict_points_per_s']:,})" if int(b) >= 100 else ""
        lines.append(f"  predict, batch {b:>5} pts/s {v:10,.0f}{note}")
    lines.append("")
    lines.append(f"wall time {result.get('wall_time_s', float('nan')):.1f} s")
    return "\n".join(lines)
