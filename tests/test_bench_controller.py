"""`rompla bench controller`: both implementations of GAL-MPC's population cost, timed."""

from __future__ import annotations

import numpy as np
import pytest

import rompla
from rompla.bench import controller as bench
from rompla.phases.episodes import run_episode


def test_compiled_and_stepped_costs_choose_the_same_actions(mountain_car_learned):
    """The compiled population cost equals the stepped one to rounding, so a controller from
    the same generator state acts the same either way."""
    plant, task = rompla.make("mountain-car")
    records = [
        run_episode(bench._controller(mountain_car_learned, name), plant, task, seconds=4.0)
        for name in bench.IMPLEMENTATIONS
    ]
    np.testing.assert_allclose(records[0].actions, records[1].actions, rtol=0, atol=1e-9)
    np.testing.assert_allclose(records[0].states, records[1].states, rtol=0, atol=1e-9)
    # And the compiled path is deterministic: the same saved state, the same actions.
    again = run_episode(bench._controller(mountain_car_learned, "compiled"), plant, task, seconds=4)
    np.testing.assert_array_equal(again.actions, records[0].actions)


def test_bench_controller_measures_both_implementations(mountain_car_learned):
    result = bench.run(runs=(str(mountain_car_learned),), episodes=1, with_cold_start=False)
    (row,) = result["rows"]
    assert row["task"] == "mountain-car"
    for name in bench.IMPLEMENTATIONS:
        r = row[name]
        assert r["steps"] > 0 and 0 < r["median_us"] <= r["p99_us"]
        assert r["real_time_factor"] == pytest.approx(row["dt_ms"] * 1e3 / r["median_us"])
        assert r["success"] in (0.0, 1.0)
    # Same actions (above), so the same episode: as many steps, the same outcome.
    assert row["compiled"]["steps"] == row["stepped"]["steps"]
    assert row["compiled"]["success"] == row["stepped"]["success"]
    table = bench.format_table(result)
    assert table.count("mountain-car") == 2 and "compiled" in table and "stepped" in table
