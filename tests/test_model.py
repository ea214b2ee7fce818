"""Forward models: the LWPR wrapper and the true-model stand-ins."""

import copy
import pickle

import numpy as np
import pytest

import rompla
from rompla.learning.model import (
    ForwardModel,
    LWPRModel,
    ModelStructure,
    TrueModel,
    fast_predictions,
    predict_held,
)


@pytest.fixture
def cart_data(cartpole, rng):
    plant, task = cartpole
    states = task.sample(rng, 3000)
    states[:, 3] *= 0.8
    actions = rng.uniform(-10, 10, (3000, 1))
    truth = TrueModel.cartpole(plant)
    return plant, task, states, actions, truth.predict_next(states, actions)


def test_true_models_agree(cartpole, rng):
    plant, task = cartpole
    states = task.sample(rng, 50)
    states[:, 3] = 0.0
    actions = rng.uniform(-10, 10, (50, 1))
    eq, sim = TrueModel.cartpole(plant), TrueModel.of_plant(plant)
    assert isinstance(eq, ForwardModel) and isinstance(sim, ForwardModel)
    diff = task.difference(eq.predict_next(states, actions), sim.predict_next(states, actions))
    # one control period: MuJoCo's soft Coulomb friction vs sgn(x_dot), ~1e-5 (test_cartpole_model)
    assert np.abs(diff).max() < 1e-4
    _, std = eq.predict_next(states, actions, return_std=True)
    assert np.all(std == 0)


def test_held_predictions_are_repeated_one_step_predictions(cartpole, cart_data, rng):
    """The compiled held kernel, TrueModel's own loop and the generic loop over ``predict_next``
    (here on a trained LWPR model) all equal ``steps`` one-period predictions."""
    plant, task, states, actions, nxt = cart_data
    learned = LWPRModel.for_task(plant, task).update(states, actions, nxt)
    truth = TrueModel.cartpole(plant)
    plain = TrueModel(
        truth.transition, state_dim=4, action_dim=1, dt=plant.dt, periodic=plant.periodic
    )
    x0, u = states[:40], actions[:40]
    for model in (truth, plain, learned):
        held = predict_held(model, x0, u, 5)
        assert held.shape == (5, 40, 4)
        x = x0
        for t in range(5):
            x = model.predict_next(x, u)
            np.testing.assert_allclose(task.difference(held[t], x), 0.0, atol=1e-12)
    with pytest.raises(ValueError, match="steps"):
        predict_held(truth, x0, u, 0)


def test_held_predictions_keep_a_diverged_branch_invalid():
    """A branch that a model drives to NaN stays NaN, even where the model, asked again from
    the placeholder state, would predict a finite one; the others are untouched."""

    def blows_up(x, u):
        nxt = x + u
        return np.where(nxt > 1.5, np.nan, nxt)

    model = TrueModel(blows_up, state_dim=1, action_dim=1, dt=0.1, periodic=np.zeros(1, bool))
    held = predict_held(model, np.zeros((2, 1)), np.array([[1.0], [-1.0]]), 4)
    np.testing.assert_array_equal(held[0, 0], [1.0])
    assert np.all(np.isnan(held[1:, 0]))
    np.testing.assert_allclose(held[:, 1, 0], [-1.0, -2.0, -3.0, -4.0])


STRUCTURED = ModelStructure(
    inputs=("theta", "theta_dot"), kinematic=(("theta", "theta_dot"), ("x", "x_dot"))
)
CIRCULAR = ModelStructure(
    inputs=("theta", "theta_dot"),
    kinematic=(("theta", "theta_dot"), ("x", "x_dot")),
    circular=("theta",),
)
STRUCTURES = pytest.mark.parametrize(
    "structure", [None, STRUCTURED, CIRCULAR], ids=["paper", "structured", "circular"]
)


@STRUCTURES
def test_a_compiled_rollout_is_stepping_the_model_bit_for_bit(cartpole, cart_data, structure):
    """Oracle: each period's ``predict_next`` fed back to it, along action sequences that vary
    per period, from starts all over the sampling box (angles wrap on the way)."""
    plant, task, states, actions, nxt = cart_data
    model = LWPRModel.for_task(plant, task, structure=structure)
    model.update(states[:1500], actions[:1500], nxt[:1500])
    rng = np.random.default_rng(7)
    starts = task.sample(rng, 64)
    sequences = rng.uniform(-10, 10, (12, 64, 1))
    predicted, std = model.rollout(starts, sequences, return_std=True)
    assert predicted.shape == std.shape == (12, 64, 4)
    x = starts
    for t in range(12):
        x, s = model.predict_next(x, sequences[t], return_std=True)
        np.testing.assert_array_equal(predicted[t], x)
        np.testing.assert_array_equal(std[t], s)
    assert np.all(np.abs(predicted[..., 0]) <= np.pi)
    np.testing.assert_array_equal(model.rollout(starts, sequences), predicted)


@STRUCTURES
def test_fast_predictions_equal_the_models_to_rounding(cartpole, cart_data, structure):
    """Oracle: the bit-for-bit rollout; the local-linear form (what re-planning steps with)
    equals it to 1e-9, widths included, through every entry point a planner uses."""
    plant, task, states, actions, nxt = cart_data
    model = LWPRModel.for_task(plant, task, structure=structure)
    model.update(states[:1500], actions[:1500], nxt[:1500])
    rng = np.random.default_rng(8)
    starts = task.sample(rng, 64)
    sequences = rng.uniform(-10, 10, (12, 64, 1))
    exact, exact_std = model.rollout(starts, sequences, return_std=True)
    fast = fast_predictions(model)
    local, local_std = fast.rollout(starts, sequences, return_std=True)
    np.testing.assert_allclose(local, exact, rtol=0, atol=1e-9)
    # a width near zero is a small difference of large terms: its rounding is 1e-9 of those
    np.testing.assert_allclose(local_std, exact_std, rtol=1e-6, atol=1e-7)
    held = predict_held(fast, starts, sequences[0], 5)
    np.testing.assert_allclose(held, model.predict_held(starts, sequences[0], 5), atol=1e-9)
    one, one_std = fast.predict_next(starts, sequences[0], return_std=True)
    np.testing.assert_allclose(one, exact[0], atol=1e-9)
    np.testing.assert_allclose(one_std, exact_std[0], rtol=1e-6, atol=1e-7)
    assert (fast.state_dim, fast.dt) == (model.state_dim, model.dt)
    twin = copy.deepcopy(fast)  # a controller copied mid-re-plan holds one
    np.testing.assert_array_equal(twin.rollout(starts, sequences), local)
    assert pickle.loads(pickle.dumps(fast)).state_dim == 4
    true = TrueModel.cartpole(plant)
    assert fast_predictions(true) is true  # any other model as it is


def test_fast_rollouts_are_the_same_on_any_number_of_threads(cart_data, on_one_and_all_threads):
    """Each branch is rolled out alone, whichever thread takes it: bit for bit, with a number
    of branches that is no multiple of the threads' chunk."""
    plant, task, states, actions, nxt = cart_data
    model = LWPRModel.for_task(plant, task)
    model.update(states[:800], actions[:800], nxt[:800])
    rng = np.random.default_rng(3)
    starts, sequences = task.sample(rng, 61), rng.uniform(-10, 10, (7, 61, 1))
    fast = fast_predictions(model)
    one, many = on_one_and_all_threads(lambda: fast.rollout(starts, sequences, return_std=True))
    for a, b in zip(one, many):
        np.testing.assert_array_equal(a, b)
    exact = model.rollout(starts, sequences)
    np.testing.assert_allclose(one[0], exact, rtol=0, atol=1e-9)


def test_a_rollout_of_an_untrained_model_stays_put_knowing_nothing(cartpole):
    plant, task = cartpole
    model = LWPRModel.for_task(plant, task)
    starts = np.array([[4.0, 0.0, 0.0, 1.0]])  # theta outside [-pi, pi): wrapped
    predicted, std = model.rollout(starts, np.zeros((3, 1, 1)), return_std=True)
    np.testing.assert_allclose(predicted, np.broadcast_to([[4.0 - 2 * np.pi, 0, 0, 1]], (3, 1, 4)))
    np.testing.assert_array_equal(
        std, np.broadcast_to(task.sample_high - task.sample_low, (3, 1, 4))
    )


def test_a_rollout_rejects_bad_actions(cartpole, cart_data):
    plant, task, states, actions, nxt = cart_data
    model = LWPRModel.for_task(plant, task).update(states[:50], actions[:50], nxt[:50])
    with pytest.raises(ValueError, match=r"actions must have shape \(T >= 1, N, 1\)"):
        model.rollout(states[:2], np.zeros((2, 1)))
    with pytest.raises(ValueError, match="actions must have shape"):
        model.rollout(states[:2], np.zeros((3, 5, 1)))
    with pytest.raises(ValueError, match="actions must be finite"):
        model.rollout(states[:2], np.full((3, 2, 1), np.nan))


def test_untrained_model_predicts_no_change_with_no_confidence(cartpole):
    plant, task = cartpole
    model = LWPRModel.for_task(plant, task)
    nxt, std = model.predict_next(task.start[None], np.zeros((1, 1)), return_std=True)
    np.testing.assert_array_equal(nxt, task.start[None])
    np.testing.assert_array_equal(std[0], task.sample_high - task.sample_low)


@STRUCTURES
def test_learns_cartpole_transitions(cart_data, structure):
    plant, task, states, actions, nxt = cart_data
    model = LWPRModel.for_task(plant, task, structure=structure, init_D=5.0, w_gen=0.2)
    model.update(states[:2500], actions[:2500], nxt[:2500])
    pred, std = model.predict_next(states[2500:], actions[2500:], return_std=True)
    err = np.abs(task.difference(pred, nxt[2500:]))
    step = np.abs(task.difference(nxt[2500:], states[2500:]))
    # from 2,500 random samples in 5-D the one-step error is a fraction of the one-step change
    assert np.all(np.median(err, axis=0) < 0.35 * np.median(step, axis=0))
    assert np.all(std > 0) and np.all(np.isfinite(std))


def test_structure_integrates_positions_and_ignores_dropped_inputs(cart_data):
    plant, task, states, actions, nxt = cart_data
    structure = ModelStructure(
        inputs=("theta", "theta_dot"), kinematic=(("theta", "theta_dot"), ("x", "x_dot"))
    )
    model = LWPRModel.for_task(plant, task, structure=structure).update(states, actions, nxt)
    assert model.lwpr_.n_in == 3 and model.lwpr_.n_out == 2
    pred = model.predict_next(states[:20], actions[:20])
    expected_x = states[:20, 3] + 0.5 * plant.dt * (states[:20, 2] + pred[:, 2])
    np.testing.assert_allclose(pred[:, 3], expected_x, rtol=0, atol=1e-12)
    moved = states[:20].copy()
    moved[:, 3] += 0.5  # the cart elsewhere on the rail: same accelerations
    again = model.predict_next(moved, actions[:20])
    np.testing.assert_allclose(again[:, 2] - moved[:, 2], pred[:, 2] - states[:20, 2], atol=1e-12)


def test_a_circular_angle_is_one_input_across_its_wrap(cart_data):
    """Oracle: theta = pi - e and -pi + e are states 2e apart, so a model of a smooth system
    predicts nearly the same rates at both.  The plain model's inputs are 2 pi apart there."""
    plant, task, states, actions, nxt = cart_data
    model = LWPRModel.for_task(plant, task, structure=CIRCULAR, init_D=5.0, w_gen=0.2)
    model.update(states, actions, nxt)
    assert model.lwpr_.n_in == 4  # sin, cos, theta_dot, u
    rng = np.random.default_rng(3)
    near = task.sample(rng, 50)
    u = rng.uniform(-10, 10, (50, 1))
    below, above = near.copy(), near.copy()
    below[:, 0], above[:, 0] = np.pi - 1e-6, -np.pi + 1e-6
    rate_below = task.difference(model.predict_next(below, u), below)
    rate_above = task.difference(model.predict_next(above, u), above)
    np.testing.assert_allclose(rate_below, rate_above, atol=1e-4)
    x = model._x(near, u)
    np.testing.assert_allclose(x[:, 0] ** 2 + x[:, 1] ** 2, 1.0)
    np.testing.assert_array_equal(model.lwpr_._norm_in[:2], [1.0, 1.0])


@pytest.mark.parametrize(
    "structure",
    [
        ModelStructure(circular=("theta_dot",)),  # not periodic
        ModelStructure(inputs=("theta_dot",), circular=("theta",)),  # not an input
    ],
    ids=["not-periodic", "not-an-input"],
)
def test_only_periodic_inputs_are_circular(cartpole, structure):
    plant, task = cartpole
    with pytest.raises(ValueError, match="circular must name periodic model inputs"):
        LWPRModel.for_task(plant, task, structure=structure)


def test_save_load_round_trip(cart_data, tmp_path):
    plant, task, states, actions, nxt = cart_data
    structure = ModelStructure(kinematic=(("theta", "theta_dot"),), circular=("theta",))
    model = LWPRModel.for_task(plant, task, structure=structure, init_D=4.0)
    model.update(states[:500], actions[:500], nxt[:500])
    model.save(tmp_path / "m.npz")
    loaded = LWPRModel.load(tmp_path / "m.npz")
    a = model.predict_next(states[500:600], actions[500:600], return_std=True)
    b = loaded.predict_next(states[500:600], actions[500:600], return_std=True)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    assert loaded.structure == structure and loaded.lwpr_options["init_D"] == 4.0
    (tmp_path / "m.json").unlink()
    with pytest.raises(FileNotFoundError, match="settings"):
        LWPRModel.load(tmp_path / "m.npz")
    (tmp_path / "m.json").write_text('{"kind": "other"}')
    with pytest.raises(ValueError, match="not an LWPRModel"):
        LWPRModel.load(tmp_path / "m.npz")
    with pytest.raises(ValueError, match="no data"):
        LWPRModel.for_task(plant, task).save(tmp_path / "empty.npz")


def test_bad_inputs(cartpole):
    plant, task = cartpole
    model = LWPRModel.for_task(plant, task)
    with pytest.raises(ValueError, match=r"shape \(N, 4\)"):
        model.predict_next(np.zeros((2, 3)), np.zeros((2, 1)))
    with pytest.raises(ValueError, match="actions must have shape"):
        model.predict_next(np.zeros((2, 4)), np.zeros((3, 1)))
    with pytest.raises(ValueError, match="finite"):
        model.update(np.full((2, 4), np.nan), np.zeros((2, 1)), np.zeros((2, 4)))
    with pytest.raises(ValueError, match="next_states"):
        model.update(np.zeros((2, 4)), np.zeros((2, 1)), np.zeros((3, 4)))
    with pytest.raises(ValueError, match="not state names"):
        LWPRModel.for_task(plant, task, structure=ModelStructure(inputs=("phi",)))
    with pytest.raises(ValueError, match="state_scale"):
        LWPRModel(
            state_scale=[1.0, 0.0],
            action_scale=[1.0],
            dt=0.1,
            periodic=[False, False],
            state_names=("a", "b"),
        )


def test_mountain_car_model_on_the_registry_plant():
    plant, task = rompla.make("mountain-car")
    rng = np.random.default_rng(0)
    states = task.sample(rng, 2000)
    actions = rng.uniform(-1, 1, (2000, 1))
    nxt = plant.transition(states, actions)
    # cos(3 p) spans 1.5 periods of the road: narrow receptive fields, a few passes
    model = LWPRModel.for_task(plant, task, init_D=25.0)
    for _ in range(4):
        model.update(states, actions, nxt)
    err = np.abs(model.predict_next(states[:200], actions[:200]) - nxt[:200])
    change = np.abs(nxt[:200] - states[:200])
    assert np.median(err[:, 1]) < 0.25 * np.median(change[:, 1])
