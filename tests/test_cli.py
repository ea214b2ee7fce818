"""The ``rompla`` command."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

import rompla
from rompla.cli import build_parser, main


def test_every_subcommand_has_help(capsys):
    parser = build_parser()
    commands = parser._subparsers._group_actions[0].choices
    for name in commands:
        with pytest.raises(SystemExit) as exit_:
            main([name, "--help"])
        assert exit_.value.code == 0
        assert "usage: rompla" in capsys.readouterr().out


def test_simulate_prints_records_and_writes_json(tmp_path, capsys):
    out, rrd = tmp_path / "sim.json", tmp_path / "sim.rrd"
    assert (
        main(
            [
                "simulate",
                "cartpole-swingup",
                "--seconds",
                "1",
                "--json",
                str(out),
                "--record",
                str(rrd),
            ]
        )
        == 0
    )
    text = capsys.readouterr().out
    assert "theta_dot" in text and "simulated" in text
    result = json.loads(out.read_text())
    assert result["task"] == "cartpole-swingup" and len(result["final_state"]) == 4
    assert 0 < result["seconds"] <= 1.0 + 1e-9
    assert rrd.stat().st_size > 1000


def test_bench_plant_json(tmp_path):
    out = tmp_path / "plant.json"
    assert main(["bench", "plant", "--task", "mountain-car", "--json", str(out)]) == 0
    result = json.loads(out.read_text())
    assert result["single_step_per_s"] > 0 and result["rollout_batched_steps_per_s"] > 0
    # the result says what made it: the command, and the commit of this checkout
    made = result["provenance"]
    assert made["command"] == f"rompla bench plant --task mountain-car --json {out}"
    head = subprocess.run(
        ["git", "-C", str(Path(rompla.__file__).parent), "rev-parse", "HEAD"],
        capture_output=True,
        text=True,
    )
    assert made["commit"] == (head.stdout.strip() if head.returncode == 0 else None)
    assert made["rompla"] == rompla.__version__ and made["date"].endswith("+00:00")


def test_bad_task_is_a_clear_error(capsys):
    assert main(["simulate", "nope"]) == 2
    assert "unknown task 'nope'" in capsys.readouterr().err


def test_console_script_runs():
    done = subprocess.run(
        [sys.executable, "-m", "rompla.cli", "tasks"], capture_output=True, text=True, check=True
    )
    assert "cartpole-swingup" in done.stdout and "mountain-car" in done.stdout


@pytest.mark.parametrize("interruption", [SystemExit(143), KeyboardInterrupt()])
def test_an_interruption_inside_a_compiled_kernel_ends_the_command_as_itself(interruption):
    """A signal handled while numba calls back into Python reaches the command as a
    SystemError caused by the interruption; the command ends as the interruption does (143
    for SIGTERM), and any other SystemError still propagates."""
    from rompla.cli import _sigterm_exits

    def kernel() -> None:
        try:
            raise interruption
        except BaseException as err:
            raise SystemError("CPUDispatcher returned a result with an exception set") from err

    with pytest.raises(type(interruption)) as ended:
        with _sigterm_exits():
            kernel()
    assert ended.value is interruption
    if isinstance(interruption, SystemExit):
        assert ended.value.code == 143
    with pytest.raises(SystemError, match="a real one"):
        with _sigterm_exits():
            raise SystemError("a real one")
