"""The two-link systems bench: its draws, their plants and tasks, and its bookkeeping."""

import json

import numpy as np
import pytest

from rompla.bench import systems
from rompla.bench.systems import GRAVITY, KINDS, draw, system
from rompla.sweeps.executor import LocalExecutor


def _gravity_torques(masses, lengths, pose):
    """The torques that hold a two-rod chain still at ``pose`` (angles from upright), by
    statics: each joint carries the weight of the links beyond it."""
    (m1, m2), (l1, l2), (q1, q2) = masses, lengths, pose
    elbow = -m2 * GRAVITY * l2 / 2 * np.sin(q1 + q2)
    shoulder = elbow - GRAVITY * (m1 * l1 / 2 + m2 * l1) * np.sin(q1)
    return np.array([shoulder, elbow])


def test_draws_are_of_their_kind_and_an_arm_can_hold_its_pose():
    rng = np.random.default_rng(0)
    for _ in range(50):
        pendubot, acrobot = draw("pendubot", rng), draw("acrobot", rng)
        for p, motor in ((pendubot, 0), (acrobot, 1)):
            assert p["torque_limits"][1 - motor] is None
            lift = systems._lift(p["masses"], p["lengths"])
            assert 0.3 * lift <= p["torque_limits"][motor] <= 0.6 * lift  # must pump
        arm = draw("arm", rng)
        need = _gravity_torques(arm["masses"], arm["lengths"], arm["pose"])
        links = {k: arm[k] for k in ("masses", "lengths", "damping")}
        np.testing.assert_allclose(systems._holding_torques(links, arm["pose"]), need, atol=1e-9)
        assert np.all(np.array(arm["torque_limits"]) > 1.3 * np.abs(need))


@pytest.mark.parametrize("kind", KINDS)
def test_a_drawn_systems_task_starts_hanging_in_the_plants_order(kind):
    params = draw(kind, np.random.default_rng(3))
    plant, task, noise = system(kind, params)
    assert task.state_names == plant.state_names
    first = "hinge_1" if kind == "cart-double-pole" else "shoulder"
    assert abs(task.start[plant.state_names.index(first)]) == pytest.approx(np.pi)
    assert np.all(task.start[plant.periodic][1:] == 0)  # the second link straight on
    np.testing.assert_allclose(noise, 0.1 * plant.action_high)
    if kind == "arm":
        np.testing.assert_allclose(task.goal[:2], params["pose"])
        assert plant.action_dim == 2
    else:
        np.testing.assert_array_equal(task.goal, 0.0)
        assert plant.action_dim == 1
    assert np.all(np.isfinite(task.sample_high)) and np.all(task.weights > 0)


def _fake_job(kind, index, params, episodes):
    return {"kind": kind, "draw": index, "params": params, "infeasible": index == 0} | {
        "solved": True,
        "phase1_s": 1.0,
        "phase2_s": 1.0,
        "wall_s": 1.0,
        "phase1_iterations": 3,
        "phase2_episodes": 1,
        "model_rfs": 120,
        "act_ms": 4.5,
        "eval_success": 1.0,
        "why": "",
    }


def test_the_bench_draws_each_kind_and_replaces_the_infeasible(tmp_path):
    rows = tmp_path / "rows.jsonl"
    result = systems.run(
        seed=9, per_kind=2, episodes=1, executor=LocalExecutor(1), rows_path=rows, job=_fake_job
    )
    assert result["systems"] == 8 and result["infeasible_draws"] == dict.fromkeys(KINDS, 1)
    assert [(r["kind"], r["draw"]) for r in result["rows"]] == [
        (k, i) for k in KINDS for i in (1, 2)
    ]
    assert json.loads(rows.read_text().splitlines()[0])["bench"] == "systems"
    table = systems.format_table(result)
    assert "| pendubot 1 | yes |" in table and "| 100 % | 120 | 4.5 |" in table
    # each kind's own stream of the seed: the first row is the pendubots' second draw
    stream = np.random.default_rng([9, KINDS.index("pendubot")])
    draw("pendubot", stream)
    assert _plain(result["rows"][0]["params"]) == _plain(draw("pendubot", stream))


def _plain(value):
    return json.loads(json.dumps(value))
