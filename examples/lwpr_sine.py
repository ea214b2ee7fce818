"""LWPR on its own: learn a noisy sine incrementally and watch its confidence.

Usage::

    python examples/lwpr_sine.py --samples 2000
"""

from __future__ import annotations

import argparse

import numpy as np

import rompla


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)

    rng = np.random.default_rng(args.seed)
    model = rompla.LWPR(1, 1, init_D=20.0, w_gen=0.2)
    x = rng.uniform(-2.0, 2.0, (args.samples, 1))
    y = np.sin(2 * x) + rng.normal(0.0, 0.05, x.shape)
    for chunk in np.array_split(np.arange(args.samples), 10):
        model.partial_fit(x[chunk], y[chunk])  # incremental, in order

    queries = np.linspace(-3.0, 3.0, 13)[:, None]
    mean, std = model.predict(queries, return_std=True)
    print(f"{model.n_receptive_fields_[0]} receptive fields after {model.n_samples_seen_} samples")
    print(f"{'x':>6} {'sin 2x':>8} {'LWPR':>8} {'std':>10}")
    for q, m, s in zip(queries[:, 0], mean[:, 0], std[:, 0]):
        print(f"{q:>6.2f} {np.sin(2 * q):>8.3f} {m:>8.3f} {s:>10.3g}")
    inside = np.abs(queries[:, 0]) <= 1.5  # well within the data
    outside = np.abs(queries[:, 0]) > 2.0  # beyond it
    error = mean[inside, 0] - np.sin(2 * queries[inside, 0])
    return {
        "rmse_inside": float(np.sqrt(np.mean(error**2))),
        "std_inside": float(np.median(std[inside])),
        "std_outside": float(std[outside].min()),
    }


if __name__ == "__main__":
    main()
