"""The examples run, with small budgets, and do what they say."""

import importlib.util
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parent.parent / "examples"


def _load(name):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_lwpr_sine():
    result = _load("lwpr_sine").main(["--samples", "1500"])
    assert result["rmse_inside"] < 0.1
    assert result["std_outside"] > 3 * result["std_inside"]  # less data out there


def test_blind_rrt_true_model():
    result = _load("blind_rrt_true_model").main(["--seed", "1", "--nodes", "30000"])
    assert result["reached_goal"] and result["replay_in_goal"]
    assert result["replay_deviation"] < 1e-3  # eqs. 5-6 vs MuJoCo over the whole swing-up


def test_own_mjcf_pendulum_learns_from_scratch(tmp_path):
    result = _load("own_mjcf").main(["--iterations", "60", "--record", str(tmp_path / "p.rrd")])
    assert result["success"]
    assert (tmp_path / "p.rrd").stat().st_size > 1000


def test_swingup_runs_end_to_end(tmp_path):
    result = _load("swingup").main(
        [
            "--iterations",
            "2",
            "--episodes",
            "1",
            "--eval-episodes",
            "1",
            "--out",
            str(tmp_path),
            "--record",
            str(tmp_path / "run.rrd"),
        ]
    )
    assert result["phase1_iterations"] == 2
    assert (tmp_path / "summary.json").is_file() and (tmp_path / "run.rrd").stat().st_size > 0


def test_galmpc_true_model_balances_under_noise():
    results = _load("galmpc_true_model").main(
        ["--episodes", "1", "--noise", "1", "--modes", "horizon", "--seconds", "6"]
    )
    assert results["horizon"][1.0]["success_rate"] == 1.0
