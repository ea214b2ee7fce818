"""Phase 2's stop rule and its evidence: Wilson intervals, the model's measured errors, dreams
that replay them, and runs whose "solved" the rule has not earned."""

import json

import numpy as np
import pytest

import rompla
from rompla.cli import NOT_SOLVED, main
from rompla.control.controller import Controller
from rompla.learning.model import TrueModel
from rompla.phases.closed_loop import ClosedLoopLearner, EpisodeSummary, Phase2Config
from rompla.phases.evidence import model_errors, success_interval
from rompla.plants.model_plant import ModelErrors, ModelPlant
from rompla.sweeps.executor import LocalExecutor

Z95 = 1.959963984540054


def _wilson(k, n, z=Z95):
    """The Wilson score interval from its formula."""
    p = k / n
    centre = (p + z**2 / (2 * n)) / (1 + z**2 / n)
    half = z / (1 + z**2 / n) * np.sqrt(p * (1 - p) / n + z**2 / (4 * n**2))
    return centre - half, centre + half


@pytest.mark.parametrize("k, n", [(0, 10), (8, 10), (19, 20), (20, 20), (1, 1), (48, 50)])
def test_the_wilson_interval_is_the_formulas(k, n):
    low, high = success_interval(k, n)
    np.testing.assert_allclose((low, high), _wilson(k, n), atol=1e-9)
    assert 0 <= low <= k / n <= high <= 1


def test_the_wilson_interval_against_tabulated_values():
    # tabulated 95 % Wilson intervals (e.g. Newcombe 1998, table I, method 3)
    np.testing.assert_allclose(success_interval(0, 10), (0.0, 0.2775), atol=1e-4)
    np.testing.assert_allclose(success_interval(8, 10), (0.4902, 0.9433), atol=1e-4)
    np.testing.assert_allclose(success_interval(20, 20), (0.8389, 1.0), atol=1e-4)
    # a wider interval at a higher confidence
    assert success_interval(8, 10, confidence=0.99)[0] < success_interval(8, 10)[0]


@pytest.mark.parametrize("k, n", [(3, 2), (-1, 5), (0, 0), (1.5, 4)])
def test_the_wilson_interval_refuses_bad_counts(k, n):
    with pytest.raises(ValueError, match="successes"):
        success_interval(k, n)
    with pytest.raises(ValueError, match="confidence"):
        success_interval(1, 2, confidence=1.0)


def _car(power):
    return rompla.MountainCarPlant(rompla.MountainCarParams(power=power))


def test_model_errors_are_what_the_model_missed():
    """Oracle: a model of a car with a weaker motor misses ``(p_real - p_model) * a`` in the
    velocity and, through it, the same in the position (away from the clips)."""
    real, believed = _car(0.0015), _car(0.001)
    rng = np.random.default_rng(0)
    states = np.column_stack([rng.uniform(-1.0, 0.3, 50), rng.uniform(-0.03, 0.03, 50)])
    actions = rng.uniform(-1, 1, (50, 1))
    errors = model_errors(
        TrueModel.of_plant(believed), states, actions, real.transition(states, actions)
    )
    push = 0.0005 * actions[:, 0]
    np.testing.assert_allclose(errors, np.column_stack([push, push]), atol=1e-12)
    own = model_errors(TrueModel.of_plant(real), states, actions, real.transition(states, actions))
    np.testing.assert_allclose(own, 0.0, atol=1e-15)
    with pytest.raises(ValueError, match="next_states"):
        model_errors(TrueModel.of_plant(real), states, actions, states[:-1])


def test_model_errors_wrap_angles():
    plant, _ = rompla.make("cartpole-swingup")
    model = TrueModel.of_plant(plant)
    theta = plant.state_names.index("theta")
    state = np.zeros((1, plant.state_dim))
    state[0, theta] = np.pi - 0.01
    nxt = model.predict_next(state, np.zeros((1, 1)))
    nxt[0, theta] -= 2 * np.pi - 0.02  # the same angle, 0.02 further round, written wrapped
    errors = model_errors(model, state, np.zeros((1, 1)), nxt)
    assert errors[0, theta] == pytest.approx(0.02, abs=1e-9)


def _measured(real, believed, n=400, seed=0):
    """``believed``'s errors on ``n`` transitions of ``real`` from the valley's middle."""
    rng = np.random.default_rng(seed)
    states = np.column_stack([rng.uniform(-0.9, -0.1, n), rng.uniform(-0.03, 0.03, n)])
    actions = rng.uniform(-1, 1, (n, 1))
    model = TrueModel.of_plant(believed)
    errors = model_errors(model, states, actions, real.transition(states, actions))
    return model, ModelErrors(states, actions, errors, np.array([1.0, 10.0]), np.ones(1))


def test_a_model_plant_with_its_errors_steps_as_the_real_system():
    """Oracle: a weaker motor's model errs by ``(p_real - p_model) * a``, affine in the
    action, so the local fit recovers it exactly and the dream with it is the real car
    (with no spread: the fit leaves no residual)."""
    real = _car(0.0015)
    model, measured = _measured(real, _car(0.001))
    dream = ModelPlant(model, real, errors=measured, rng=3)
    state = real.reset(np.array([-0.5, 0.0]))
    dream.reset(state)
    for action in np.random.default_rng(1).uniform(-1, 1, (40, 1)):
        np.testing.assert_allclose(dream.step(action)[0], real.step(action)[0], atol=1e-9)
    # without them the dream is the weaker car
    plain = ModelPlant(model, real)
    plain.reset(state)
    assert plain.step(np.ones(1))[0][1] == pytest.approx(state[1] + 0.001 - 0.0025 * np.cos(-1.5))


def test_the_error_estimate_is_local_and_its_spread_is_its_noise():
    """Errors that are a function of the state plus noise: the fit at a point recovers the
    function there to within the spread it reports, which is the noise over sqrt(k)."""
    rng = np.random.default_rng(0)
    states = rng.uniform(-1, 1, (3000, 2))
    actions = rng.uniform(-1, 1, (3000, 1))
    bias = 0.01 * np.column_stack([np.sin(3 * states[:, 0]), states[:, 1] ** 2])
    errors = bias + rng.normal(0, 0.002, bias.shape)
    measured = ModelErrors(states, actions, errors, np.ones(2), np.ones(1))
    assert measured.neighbours == 40
    for point in ([0.3, -0.5], [-0.7, 0.2]):
        estimate, spread = measured.estimate(np.array(point), np.zeros(1), np.zeros(2, bool))
        truth = 0.01 * np.array([np.sin(3 * point[0]), point[1] ** 2])
        np.testing.assert_allclose(spread, 0.002 / np.sqrt(40), rtol=0.35)
        np.testing.assert_allclose(estimate, truth, atol=5 * spread.max())
    big = np.array([1.0, 1.0])
    np.testing.assert_array_equal(measured.bounded(big), errors.max(axis=0))


def test_bad_model_errors():
    states, actions, errors = np.zeros((5, 2)), np.zeros((5, 1)), np.zeros((5, 2))
    weights = np.ones(2), np.ones(1)
    with pytest.raises(ValueError, match="share a shape"):
        ModelErrors(states[:-1], actions, errors, *weights)
    with pytest.raises(ValueError, match="actions"):
        ModelErrors(states, actions[:-1], errors, *weights)
    with pytest.raises(ValueError, match="action_weights"):
        ModelErrors(states, actions, errors, np.ones(2), np.ones(2))
    with pytest.raises(ValueError, match="finite"):
        ModelErrors(states, actions, errors * np.nan, *weights)
    measured = ModelErrors(states, actions, errors, *weights)
    with pytest.raises(ValueError, match="errors of 2 state dimensions"):
        ModelPlant(TrueModel.of_plant(rompla.make("cartpole-swingup")[0]),
                   rompla.make("cartpole-swingup")[0], errors=measured)  # fmt: skip


def _episode(i, success, *, mse=0.1, imagined=None):
    runs = 0 if imagined is None else imagined[1]
    wins = 0 if imagined is None else imagined[0]
    return EpisodeSummary(
        i,
        success,
        reached_goal=success,
        balanced=success,
        valid=True,
        tracking_mse=mse,
        steps=1,
        real_interaction_s=float(i),
        wall_s=0.0,
        act_ms=0.0,
        model_rfs=1,
        successes_in_a_row=0,
        imagined_success=None if imagined is None else wins / runs,
        imagined_run=runs,
        imagined_wins=wins,
    )


def _learner(**config):
    """Phase 2 on the mountain car with a true-model controller, for recorded histories."""
    plant, task = rompla.make("mountain-car")
    reference = np.linspace(task.start, task.goal, 3)
    model = TrueModel.of_plant(plant)
    controller = Controller.for_plant(model, plant, task, np.arange(3.0), reference)
    return ClosedLoopLearner(plant, task, controller, config=Phase2Config(**config))


def test_failures_then_one_success_do_not_stop_learning():
    """A recorded history: ten failures, then successes confirmed in the model.  One success
    would stop a run that never failed; after failures three in a row are asked for."""
    rule = dict(stable_episodes=1, stable_after_failure=3, imagined_episodes=20)
    learner = _learner(**rule)
    learner.history = [_episode(1, True, imagined=(20, 20))]
    assert learner.solved and learner.required_in_a_row() == 1
    learner.history = [_episode(i, False) for i in range(1, 11)]
    learner.history.append(_episode(11, True, imagined=(20, 20)))
    assert learner.required_in_a_row() == 3
    assert not learner.solved and learner.verdict == "not verified"
    learner.history.append(_episode(12, True, imagined=(20, 20)))
    assert not learner.solved
    learner.history.append(_episode(13, True, imagined=(20, 20)))
    assert learner.solved and learner.verdict == "solved"
    # ... and the dreams after the third must agree too
    learner.history[-1] = _episode(13, True, imagined=(18, 20))
    assert not learner.solved
    learner.history = [_episode(1, False)]
    assert learner.verdict == "not solved"
    with pytest.raises(ValueError, match="stable_after_failure"):
        Phase2Config(stable_after_failure=0)


def _brake() -> ModelErrors:
    """Errors that brake the car by 0.002 a step everywhere: stronger than its motor's 0.0015,
    as if the model got the motor wrong."""
    return ModelErrors(
        states=np.array([[-0.5, 0.0]]),
        actions=np.zeros((1, 1)),
        errors=np.array([[0.0, -0.002]]),
        weights=np.ones(2),
        action_weights=np.ones(1),
    )


def test_a_success_whose_dreams_disagree_does_not_stop(car_phase2):
    """The car reaches its flag for real, but the dreams add an error that brakes it (a
    model that got the motor wrong): the rule does not pass, the run is not verified, and
    the dreams end as soon as the rule cannot pass."""
    learner = car_phase2(imagined_episodes=2, imagined_success=1.0, imagined_errors=True)
    learner.dream_errors = _brake
    summary = learner.episode()
    assert summary.success  # for real
    assert (summary.imagined_wins, summary.imagined_run) == (0, 1)  # no failure allowed
    assert not learner.solved and learner.verdict == "not verified"
    evidence = learner.evidence()
    assert evidence["real"]["successes"] == 1 and evidence["imagined"]["episodes"] == 1
    np.testing.assert_allclose(evidence["imagined"]["interval"], success_interval(0, 1))
    assert evidence["confidence"] == evidence["imagined"]["interval"][0]


def test_the_dreams_face_the_models_errors_on_all_its_real_transitions(car_phase2):
    """After a success the dreams add the errors of the model that dreams (the one that
    learned the success) on every real transition the learner holds."""
    learner = car_phase2(imagined_episodes=2, imagined_errors=True)
    controller, task = learner.controller, learner.task
    seen = []
    imagine = learner.imagine

    def recorded(n, **kw):
        seen.append(kw["errors"])
        return imagine(n, **kw)

    learner.imagine = recorded
    summary = learner.episode()
    assert summary.success and summary.imagined_run == 2
    (errors,) = seen
    data = learner.data
    np.testing.assert_array_equal(errors.states, data.states)
    np.testing.assert_array_equal(errors.actions, data.actions)
    expected = model_errors(controller.model, data.states, data.actions, data.next_states)
    np.testing.assert_allclose(errors.errors, expected, atol=1e-12)
    np.testing.assert_allclose(summary.model_error_rms, np.sqrt(np.mean(expected**2, axis=0)))
    np.testing.assert_array_equal(errors.weights, task.weights)
    assert learner.evidence()["imagined"]["model_error_rms"] == summary.model_error_rms
    assert car_phase2(imagined_episodes=2).dream_errors() is None


def test_a_success_its_siblings_fail_does_not_stop(car_phase2):
    """The dreams in the model pass, but the sibling models the data allow disagree (here: a
    car without a motor): the rule does not pass, and the evidence shows both sets."""
    learner = car_phase2(imagined_episodes=2, imagined_siblings=True)
    learner.sibling = lambda rng: TrueModel.of_plant(
        rompla.MountainCarPlant(rompla.MountainCarParams(power=0.0))
    )
    summary = learner.episode()
    assert summary.success and (summary.imagined_wins, summary.imagined_run) == (2, 2)
    assert (summary.sibling_wins, summary.sibling_run) == (0, 1)  # no failure allowed
    assert not learner.solved and learner.verdict == "not verified"
    evidence = learner.evidence()
    assert evidence["siblings"]["successes"] == 0 and evidence["rule"]["imagined_siblings"]
    np.testing.assert_allclose(evidence["siblings"]["interval"], success_interval(0, 1))
    assert evidence["confidence"] == evidence["siblings"]["interval"][0]
    # siblings that are the car itself agree with the model: the rule passes
    learner = car_phase2(imagined_episodes=2, imagined_siblings=True)
    learner.sibling = lambda rng: TrueModel.of_plant(rompla.MountainCarPlant())
    summary = learner.episode()
    assert (summary.sibling_wins, summary.sibling_run) == (2, 2) and learner.solved


class _Counted(LocalExecutor):
    """A pool that counts the jobs given to it."""

    jobs = 0

    def submit(self, fn, *args):
        self.jobs += 1
        return super().submit(fn, *args)


def test_dreams_on_a_pool_of_processes_count_as_dreams_here(car_phase2):
    """Every dream's draws are made before any runs: a pool of two counts the successes one
    process counts, in the model, with its errors and in its siblings, early stop and all,
    and leaves the learner's generator where it leaves it."""
    here, pool = car_phase2(), car_phase2()
    pool.executor = _Counted(2)
    try:
        for learner in (here, pool):
            learner.episode()  # real transitions for the siblings
        for options in ({}, {"siblings": True}, {"errors": _brake(), "allowed_failures": 1}):
            counts = [learner.imagine(3, **options) for learner in (here, pool)]
            assert counts[0] == counts[1], options
            assert here.rng.bit_generator.state == pool.rng.bit_generator.state
        # the brake stops every car; the second failure ends them
        assert (counts[0].successes, counts[0].episodes) == (0, 2)
        assert pool.executor.jobs >= 3 + 3 + 2
    finally:
        pool.executor.close()


def test_a_sibling_learns_a_bootstrap_resample_of_every_real_transition(car_phase2):
    learner = car_phase2(imagined_episodes=0, replay_passes=2)
    learner.episode()
    real = len(learner.data)
    assert real > 0
    model = learner.controller.model
    sibling = learner.sibling()
    assert sibling is not model and sibling.n_samples_seen == 3 * real  # once, then replayed twice
    fresh = model.unfitted()
    assert fresh.n_samples_seen == 0 and fresh.lwpr_options == model.lwpr_options
    np.testing.assert_array_equal(fresh.state_scale, model.state_scale)
    # the data pin the sibling down where the model learned them: both predict the real
    # transitions as well as the model does, within the learning's own error
    states, actions, nxt = learner.data.states, learner.data.actions, learner.data.next_states
    own = np.abs(model_errors(model, states, actions, nxt)).max(axis=0)
    theirs = np.abs(model_errors(sibling, states, actions, nxt)).max(axis=0)
    span = np.ptp(nxt, axis=0)
    assert np.all(theirs <= own + 0.05 * span)
    # a model that cannot be rebuilt is its own sibling
    learner.controller.model = TrueModel.of_plant(rompla.MountainCarPlant())
    assert learner.sibling() is learner.controller.model


def test_a_fresh_model_taught_the_same_transitions_is_the_same_model(car_phase2):
    learner = car_phase2(imagined_episodes=0)
    learner.episode()
    data = learner.data
    one, two = learner.controller.model.unfitted(), learner.controller.model.unfitted()
    for m in (one, two):
        m.update(data.states, data.actions, data.next_states)
    np.testing.assert_array_equal(
        one.predict_next(data.states, data.actions), two.predict_next(data.states, data.actions)
    )


def test_an_unverified_run_says_so_and_exits_3(mountain_car_learned, tmp_path, capsys):
    """A run whose phase 2 succeeded, but whose budget ran out before its stop rule passed,
    is "not verified", in its files, its words and its exit status."""
    settings = tmp_path / "settings.toml"
    settings.write_text("[phase2]\nmax_episodes = 1\nstable_episodes = 2\n")
    out = tmp_path / "run"
    model = mountain_car_learned / "controller" / "model.npz"
    args = ["learn", "mountain-car", "--out", str(out), "--model", str(model), "--quiet"]
    assert main([*args, "--settings", str(settings)]) == NOT_SOLVED
    summary = json.loads((out / "summary.json").read_text())
    assert summary["phase2_episodes"] == 1 and summary["evidence"]["real"]["successes"] == 1
    assert summary["verdict"] == "not verified" and not summary["success"]
    assert "NOT verified (1 of 1 phase-2 episodes succeeded" in capsys.readouterr().out
    phase2 = json.loads((out / "phase2.json").read_text())
    assert phase2["verdict"] == "not verified"
    assert phase2["evidence"]["rule"]["successes_in_a_row"] == 2
