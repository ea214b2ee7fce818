"""`rompla bench controller`: the implementations of GAL-MPC's population cost, timed."""

from __future__ import annotations

import numba
import numpy as np
import pytest

import rompla
from rompla.bench import controller as bench
from rompla.phases.episodes import run_episode


def test_compiled_and_stepped_costs_choose_the_same_actions(mountain_car_learned):
    """The compiled population cost equals the stepped one to rounding, on any number of
    threads, so a controller from the same generator state acts the same every way."""
    plant, task = rompla.make("mountain-car")
    records = []
    for name in bench.IMPLEMENTATIONS:
        with bench._threads(name):
            controller = bench._controller(mountain_car_learned, name)
            records.append(run_episode(controller, plant, task, seconds=4.0))
    for other in records[1:]:
        np.testing.assert_allclose(records[0].actions, other.actions, rtol=0, atol=1e-9)
        np.testing.assert_allclose(records[0].states, other.states, rtol=0, atol=1e-9)
    # And the compiled path is deterministic: the same saved state, the same actions.
    again = run_episode(bench._controller(mountain_car_learned, "compiled"), plant, task, seconds=4)
    np.testing.assert_array_equal(again.actions, records[0].actions)


def test_bench_controller_measures_every_implementation(mountain_car_learned):
    result = bench.run(runs=(str(mountain_car_learned),), episodes=1, with_cold_start=False)
    (row,) = result["rows"]
    assert row["task"] == "mountain-car"
    for name in bench.IMPLEMENTATIONS:
        r = row[name]
        assert r["steps"] > 0 and 0 < r["median_us"] <= r["p99_us"]
        assert r["real_time_factor"] == pytest.approx(row["dt_ms"] * 1e3 / r["median_us"])
        assert r["success"] in (0.0, 1.0)
        # Same actions (above), so the same episode: as many steps, the same outcome.
        assert (r["steps"], r["success"]) == (row["compiled"]["steps"], row["compiled"]["success"])
        assert 0 <= r["lead_steps"] == row["compiled"]["lead_steps"] < r["steps"]
        if r["lead_steps"] == 0:  # every step tracked
            assert r["lead_median_us"] is None and r["tracking_p99_us"] == r["p99_us"]
        else:
            assert r["lead_median_us"] > 0
    assert row["one_thread"]["threads"] == 1
    assert row["compiled"]["threads"] == numba.config.NUMBA_NUM_THREADS
    first = row["first_steps"]
    assert len(first["cold"]["step_s"]) == len(first["warm_up"]["step_s"]) == 5
    assert "warm_up_s" not in first["cold"] and first["warm_up"]["warm_up_s"] > 0
    table = bench.format_table(result)
    assert table.count("mountain-car") == len(bench.IMPLEMENTATIONS) + 1
    assert all(name in table for name in bench.IMPLEMENTATIONS)
