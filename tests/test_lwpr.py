"""Tests of the LWPR learner against analytic oracles."""

from __future__ import annotations

import pickle

import numpy as np
import pytest

from rompla.learning import _local_form
from rompla.learning.lwpr import _STATE_FIELDS, LWPR, NO_SUPPORT_STD, _SubModel


def _cross(X: np.ndarray) -> np.ndarray:
    x1, x2 = X[:, 0], X[:, 1]
    return np.maximum(
        np.maximum(np.exp(-10.0 * x1**2), np.exp(-50.0 * x2**2)),
        1.25 * np.exp(-5.0 * (x1**2 + x2**2)),
    )


def _nmse(pred: np.ndarray, target: np.ndarray) -> float:
    return float(np.mean((pred - target) ** 2) / np.var(target))


def _state(model: LWPR) -> list[np.ndarray]:
    arrays = [model.mean_x_, model.var_x_]
    for sub in model._subs:
        arrays += [a[:, : sub.n_rf] for a in sub.arrays()]
    return arrays


def _assert_same_state(a: LWPR, b: LWPR) -> None:
    assert a.n_receptive_fields_ == b.n_receptive_fields_
    assert a.n_samples_seen_ == b.n_samples_seen_
    for x, y in zip(_state(a), _state(b)):
        np.testing.assert_array_equal(x, y)


@pytest.fixture(scope="module")
def sine_model() -> LWPR:
    rng = np.random.default_rng(3)
    model = LWPR(1, 1, init_D=20.0, init_alpha=50.0, w_gen=0.2)
    for _ in range(10):
        X = rng.uniform(-2.0, 2.0, (200, 1))
        model.partial_fit(X, np.sin(2.0 * X) + 0.05 * rng.standard_normal((200, 1)))
    return model


@pytest.fixture(scope="module")
def small_2d() -> tuple[LWPR, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(11)
    X = rng.uniform(-1.0, 1.0, (400, 2))
    Y = _cross(X)[:, None] + 0.05 * rng.standard_normal((400, 1))
    model = LWPR(2, 1, init_D=25.0, init_alpha=100.0, w_gen=0.2, diag_only=False, meta=True)
    model.partial_fit(X[:300], Y[:300])
    return model, X, Y


def test_cross_function_full_d_meta() -> None:
    rng = np.random.default_rng(0)
    X = rng.uniform(-1.0, 1.0, (500, 2))
    Y = _cross(X) + 0.1 * rng.standard_normal(500)
    g = np.linspace(-1.0, 1.0, 41)
    grid = np.stack(np.meshgrid(g, g), axis=-1).reshape(-1, 2)
    model = LWPR(
        2, 1, init_D=25.0, init_alpha=250.0, w_gen=0.2, diag_only=False, meta=True, meta_rate=250
    )
    for _ in range(20):
        order = rng.permutation(500)
        model.partial_fit(X[order], Y[order, None])
    assert _nmse(model.predict(grid)[:, 0], _cross(grid)) < 0.06
    assert 20 <= model.n_receptive_fields_[0] <= 60  # reference: ~40


def test_sine_accuracy_and_confidence(sine_model: LWPR) -> None:
    xs = np.linspace(-1.8, 1.8, 200)[:, None]
    y, std = sine_model.predict(xs, return_std=True)
    assert np.max(np.abs(y[:, 0] - np.sin(2.0 * xs[:, 0]))) < 0.1
    assert np.all(np.isfinite(std)) and np.all(std > 0)
    inside = float(np.median(std))
    outside = sine_model.predict(np.array([[2.6], [-2.6]]), return_std=True)[1]
    assert np.all(outside > 2.0 * inside)
    # Confidence grows monotonically as we walk away from the data.
    far = sine_model.predict(np.array([[2.2], [2.5], [2.8]]), return_std=True)[1][:, 0]
    assert far[0] < far[1] < far[2]
    # Where no RF is active: prediction 0 and the documented large finite value.
    y_far, std_far = sine_model.predict(np.array([100.0]), return_std=True)
    assert y_far.shape == (1,) and y_far[0] == 0.0
    assert std_far[0] == NO_SUPPORT_STD


def test_confidence_shrinks_with_data_to_noise_level() -> None:
    # The bound is predictive (it includes the noise): with more data it falls from the
    # no-support value to about the noise standard deviation.
    rng = np.random.default_rng(5)
    sigma = 0.1
    model = LWPR(1, 1, init_D=20.0, w_gen=0.2)
    model.partial_fit([-0.9], [np.cos(-0.9)])
    q = np.array([[0.3]])
    stds = [model.predict(q, return_std=True)[1][0, 0]]
    for _ in range(3):
        X = rng.uniform(-1.0, 1.0, (300, 1))
        model.partial_fit(X, np.cos(X) + sigma * rng.standard_normal((300, 1)))
        stds.append(model.predict(q, return_std=True)[1][0, 0])
    assert stds[0] == NO_SUPPORT_STD
    assert 0.5 * sigma < stds[-1] < 2.0 * sigma
    # Noiseless data: the bound is smaller than with noise.
    clean = LWPR(1, 1, init_D=20.0, w_gen=0.2)
    X = rng.uniform(-1.0, 1.0, (900, 1))
    clean.partial_fit(X, np.cos(X))
    assert clean.predict(q, return_std=True)[1][0, 0] < 0.7 * stds[-1]


def test_untrained_model_predicts_no_support() -> None:
    model = LWPR(3, 2, norm_out=[2.0, 4.0])
    y, std = model.predict(np.zeros((4, 3)), return_std=True)
    np.testing.assert_array_equal(y, np.zeros((4, 2)))
    np.testing.assert_array_equal(
        std, np.tile([2.0 * NO_SUPPORT_STD, 4.0 * NO_SUPPORT_STD], (4, 1))
    )
    assert not hasattr(model, "n_samples_seen_")
    assert not hasattr(model, "n_receptive_fields_")


def test_linear_function_1d_exact() -> None:
    rng = np.random.default_rng(1)
    X = rng.uniform(-1.0, 1.0, (1000, 1))
    model = LWPR(1, 1, init_D=4.0).partial_fit(X, 2.0 * X - 0.5)
    xs = np.linspace(-0.9, 0.9, 37)[:, None]
    y, J = model.predict_jacobian(xs)
    np.testing.assert_allclose(y, 2.0 * xs - 0.5, atol=1e-10)
    np.testing.assert_allclose(J, 2.0, atol=1e-10)


@pytest.mark.parametrize("diag_only", [True, False])
def test_linear_function_reproduced(diag_only: bool) -> None:
    # With n_in > 1 the incremental PLS is only asymptotically exact (its projection
    # directions drift while statistics accumulate), so the error must be small and shrink.
    rng = np.random.default_rng(1)
    a, b = np.array([1.5, -2.0, 0.7]), 0.3
    X = rng.uniform(-1.0, 1.0, (5000, 3))
    Y = X @ a + b
    Xt = rng.uniform(-0.8, 0.8, (300, 3))
    model = LWPR(3, 1, init_D=4.0, diag_only=diag_only)
    errs = []
    for _ in range(3):
        model.partial_fit(X, Y[:, None])
        errs.append(np.max(np.abs(model.predict(Xt)[:, 0] - (Xt @ a + b))))
    assert errs[-1] < 1e-2 * np.ptp(Xt @ a)  # < 1 % of the output range
    assert errs[-1] < errs[0]
    _, J = model.predict_jacobian(Xt[:20])
    np.testing.assert_allclose(J[:, 0, :], np.tile(a, (20, 1)), atol=0.03)


def test_jacobian_matches_finite_differences(small_2d) -> None:
    model = small_2d[0]
    x0 = np.array([0.21, -0.33])
    y0, J = model.predict_jacobian(x0)
    np.testing.assert_array_equal(y0, model.predict(x0))
    eps = 1e-6
    fd = [
        (model.predict(x0 + eps * e) - model.predict(x0 - eps * e)) / (2 * eps) for e in np.eye(2)
    ]
    np.testing.assert_allclose(J, np.array(fd).T, rtol=1e-5, atol=1e-6)


def test_save_load_roundtrip_and_continue(tmp_path, small_2d) -> None:
    model, X, Y = small_2d
    path = tmp_path / "m.npz"
    model.save(path)
    loaded = LWPR.load(path)
    _assert_same_state(model, loaded)
    Xq = np.random.default_rng(2).uniform(-1, 1, (50, 2))
    y0, s0 = model.predict(Xq, return_std=True)
    y1, s1 = loaded.predict(Xq, return_std=True)
    np.testing.assert_array_equal(y0, y1)
    np.testing.assert_array_equal(s0, s1)
    assert loaded.get_params().keys() == model.get_params().keys()

    cont = pickle.loads(pickle.dumps(model))  # continue a copy, keep the fixture intact
    cont.partial_fit(X[300:], Y[300:])
    loaded.partial_fit(X[300:], Y[300:])
    _assert_same_state(cont, loaded)
    np.testing.assert_array_equal(cont.predict(Xq), loaded.predict(Xq))


def test_save_load_unfitted_and_array_params(tmp_path) -> None:
    model = LWPR(2, 2, init_D=np.diag([3.0, 7.0]), norm_in=[1.0, 0.1], norm_out=[2.0, 3.0])
    model.save(tmp_path / "u.npz")
    loaded = LWPR.load(tmp_path / "u.npz")
    np.testing.assert_array_equal(loaded.init_D, model.init_D)
    np.testing.assert_array_equal(loaded.norm_in, model.norm_in)
    assert not hasattr(loaded, "n_samples_seen_")


def test_pickle_roundtrip(small_2d) -> None:
    model, X, _ = small_2d
    clone = pickle.loads(pickle.dumps(model))
    _assert_same_state(model, clone)
    np.testing.assert_array_equal(clone.predict(X[:20]), model.predict(X[:20]))


def test_load_errors(tmp_path, small_2d) -> None:
    model, _, _ = small_2d
    with pytest.raises(FileNotFoundError):
        LWPR.load(tmp_path / "missing.npz")
    good = tmp_path / "good.npz"
    model.save(good)
    raw = good.read_bytes()
    truncated = tmp_path / "trunc.npz"
    truncated.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(ValueError, match="LWPR"):
        LWPR.load(truncated)
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, a=np.arange(3))
    with pytest.raises(ValueError, match="LWPR"):
        LWPR.load(foreign)
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"not a zip file at all")
    with pytest.raises(ValueError):
        LWPR.load(garbage)
    # Right magic, inconsistent content.
    with np.load(good) as z:
        data = {k: z[k] for k in z.files}
    data["out0_rf_mat"] = data["out0_rf_mat"][:, :1]
    bad = tmp_path / "bad.npz"
    np.savez(bad, **data)
    with pytest.raises(ValueError, match="shape"):
        LWPR.load(bad)


def test_bad_inputs() -> None:
    model = LWPR(3, 2)
    assert model.partial_fit(np.zeros(3), np.zeros(2)) is model
    with pytest.raises(ValueError, match=r"\(N, 3\).*got shape \(4,\)"):
        model.partial_fit(np.zeros(4), np.zeros(2))  # changed feature count
    with pytest.raises(ValueError, match="n_in=3"):
        model.predict(np.zeros((5, 2)))
    with pytest.raises(ValueError, match="Y must have shape"):
        model.partial_fit(np.zeros((5, 3)), np.zeros((5, 3)))
    with pytest.raises(ValueError, match="Y must have shape"):
        model.partial_fit(np.zeros((5, 3)), np.zeros((4, 2)))
    n_before = model.n_samples_seen_
    state_before = [a.copy() for a in _state(model)]
    with pytest.raises(ValueError, match="finite"):
        model.partial_fit(np.array([[0.0, np.nan, 1.0]]), np.zeros((1, 2)))
    with pytest.raises(ValueError, match="finite"):
        model.partial_fit(np.zeros((2, 3)), np.array([[0.0, 1.0], [np.inf, 0.0]]))
    with pytest.raises(ValueError, match="finite"):
        model.predict(np.array([np.inf, 0.0, 0.0]))
    # Rejected calls leave the model untouched.
    assert model.n_samples_seen_ == n_before
    for a, b in zip(state_before, _state(model)):
        np.testing.assert_array_equal(a, b)
    # A rejected first call does not mark an untrained model as trained.
    fresh = LWPR(2, 1)
    with pytest.raises(ValueError):
        fresh.partial_fit([np.nan, 0.0], [1.0])
    assert not hasattr(fresh, "n_samples_seen_")


@pytest.mark.parametrize(
    "kwargs",
    [
        {"w_gen": 0.0},
        {"w_gen": 1.5},
        {"init_D": -1.0},
        {"init_D": np.ones((2, 2))},  # not positive definite
        {"init_D": np.array([[2.0, 0.5], [0.5, 2.0]])},  # not diagonal with diag_only
        {"init_D": np.eye(3)},
        {"init_alpha": 0.0},
        {"norm_in": [1.0]},
        {"norm_out": [0.0]},
        {"kernel": "tricube"},
        {"init_lambda": 1.5},
        {"penalty": -1.0},
        {"meta": 1},
        {"initial_capacity": 0},
    ],
)
def test_bad_hyper_parameters(kwargs) -> None:
    with pytest.raises(ValueError):
        LWPR(2, 1, **kwargs)


@pytest.mark.parametrize(
    ("kwargs", "reported"),
    [
        ({"w_gen": 0.0, "kernel": "x", "init_D": -1.0}, "w_gen"),
        ({"tau_lambda": 2.0, "penalty": -1.0}, "tau_lambda"),
        ({"penalty": -1.0, "meta": 1}, "penalty"),
        ({"meta": 1, "kernel": "x"}, "meta"),
        ({"kernel": "x", "init_D": -1.0}, "kernel"),
        ({"init_D": -1.0, "init_alpha": 0.0, "norm_in": [0.0]}, "init_D"),
        ({"init_alpha": 0.0, "norm_in": [0.0]}, "init_alpha"),
        ({"norm_in": [0.0], "norm_out": [0.0]}, "norm_in"),
    ],
)
def test_first_bad_hyper_parameter_reported(kwargs, reported) -> None:
    # Sizes, scalars, switches, matrices, normalisers: always the same one of several.
    with pytest.raises(ValueError, match=f"^{reported} must"):
        LWPR(2, 1, **kwargs)


def test_state_tuple_follows_state_fields() -> None:
    # The kernels unpack the state tuple by position; arrays() spells the order out.
    sub = _SubModel(2, 4)
    assert len(sub.arrays()) == len(_STATE_FIELDS)
    assert all(a is getattr(sub, f) for a, f in zip(sub.arrays(), _STATE_FIELDS))


def test_full_init_d_accepted() -> None:
    D = np.array([[2.0, 0.5], [0.5, 2.0]])
    model = LWPR(2, 1, init_D=D, diag_only=False)
    model.partial_fit(np.zeros(2), [1.0])
    np.testing.assert_allclose(model.receptive_fields()["D"][0], D)


def test_multi_output_equals_separate_models() -> None:
    rng = np.random.default_rng(4)
    X = rng.uniform(-1.0, 1.0, (600, 2))

    def bump(Z: np.ndarray) -> np.ndarray:
        return 2.0 * np.exp(-2.0 * (Z[:, 0] ** 2 + Z[:, 1] ** 2))

    Y = np.stack([np.sin(3 * X[:, 0]) * X[:, 1], bump(X)], axis=1)
    kw = {"init_D": 25.0, "w_gen": 0.2, "norm_in": [1.0, 2.0]}
    joint = LWPR(2, 2, norm_out=[1.0, 2.0], **kw).partial_fit(X, Y).partial_fit(X, Y)
    sep = [
        LWPR(2, 1, norm_out=[no], **kw).partial_fit(X, Y[:, d]).partial_fit(X, Y[:, d])
        for d, no in enumerate([1.0, 2.0])
    ]
    Xq = rng.uniform(-1.0, 1.0, (100, 2))
    y, std = joint.predict(Xq, return_std=True)
    assert y.shape == (100, 2) and std.shape == (100, 2)
    assert joint.n_receptive_fields_ == (
        sep[0].n_receptive_fields_[0],
        sep[1].n_receptive_fields_[0],
    )
    for d in range(2):
        yd, sd = sep[d].predict(Xq, return_std=True)
        np.testing.assert_array_equal(y[:, d], yd[:, 0])
        np.testing.assert_array_equal(std[:, d], sd[:, 0])
    assert _nmse(y[:, 0], np.sin(3 * Xq[:, 0]) * Xq[:, 1]) < 0.05
    assert _nmse(y[:, 1], bump(Xq)) < 0.05
    y1 = joint.predict(Xq[0])
    assert y1.shape == (2,)
    np.testing.assert_array_equal(y1, y[0])


def test_determinism_and_single_vs_batch() -> None:
    rng = np.random.default_rng(6)
    X = rng.uniform(-1.0, 1.0, (300, 3))
    Y = np.tanh(X @ np.array([1.0, -1.0, 0.5]))[:, None]
    kw = {"init_D": 8.0, "meta": True, "initial_capacity": 2}  # forces capacity growth
    a = LWPR(3, 1, **kw).partial_fit(X, Y)
    b = LWPR(3, 1, **kw).partial_fit(X, Y)
    c = LWPR(3, 1, **kw)
    for i in range(len(X)):
        c.partial_fit(X[i], Y[i])
    _assert_same_state(a, b)
    _assert_same_state(a, c)
    assert a.n_receptive_fields_[0] > 2


def test_bisquare_kernel() -> None:
    rng = np.random.default_rng(8)
    X = rng.uniform(-1.0, 1.0, (4000, 1))
    model = LWPR(1, 1, init_D=40.0, kernel="bisquare", w_gen=0.5, norm_out=[0.5])
    model.partial_fit(X, X**2)
    xs = np.linspace(-0.8, 0.8, 50)[:, None]
    err = np.abs(model.predict(xs) - xs**2)
    assert np.max(err) < 0.015 and np.median(err) < 0.005


def test_pruning_removes_overlapping_rfs() -> None:
    # w_prune < w_gen is unusual, but it makes pruning happen and must stay consistent.
    rng = np.random.default_rng(9)
    X = rng.uniform(-1.0, 1.0, (3000, 2))
    model = LWPR(2, 1, init_D=30.0, w_gen=0.5, w_prune=0.45, init_alpha=100.0)
    model.partial_fit(X, np.sin(2 * X[:, :1]) + X[:, 1:] ** 2)
    assert model.n_pruned_[0] > 0
    assert _nmse(model.predict(X[:500])[:, 0], np.sin(2 * X[:500, 0]) + X[:500, 1] ** 2) < 0.05


def test_stress_outliers_stays_finite_and_bounded() -> None:
    rng = np.random.default_rng(10)
    n = 20_000
    X = rng.uniform(-1.0, 1.0, (n, 3))
    Y = np.sin(2 * X[:, 0]) + X[:, 1] * X[:, 2]
    outliers = rng.random(n) < 0.02
    Y[outliers] += rng.choice([-1.0, 1.0], outliers.sum()) * 1e4
    X[rng.random(n) < 0.001] *= 50.0  # occasional far-away inputs
    for kw in ({"meta": True, "diag_only": False}, {"meta": False}):
        model = LWPR(3, 1, init_D=5.0, init_alpha=200.0, **kw)
        model.partial_fit(X, Y[:, None])
        for a in _state(model):
            assert np.all(np.isfinite(a))
        assert model.n_receptive_fields_[0] < 1500
        y, std = model.predict(X[:1000], return_std=True)
        assert np.all(np.isfinite(y)) and np.all(np.isfinite(std))


@pytest.mark.parametrize(
    "options",
    [
        {"diag_only": True},
        {"diag_only": False, "meta": True},
        {"diag_only": True, "kernel": "bisquare", "w_gen": 0.5},
    ],
)
def test_local_linear_form_predicts_what_predict_does(options) -> None:
    """Oracle: ``LWPR.predict`` (its PLS projections RF by RF), against the prediction-only
    form that rolls each trusted RF's projections into one affine map; three inputs, two
    outputs, RFs still untrusted (few data) and with several projections among them, and
    queries inside, at the edge of and outside the data."""
    rng = np.random.default_rng(21)
    X = rng.uniform(-1.0, 1.0, (1500, 3))
    Y = np.stack([_cross(X[:, :2]) + 0.3 * X[:, 2], np.sin(2 * X[:, 0]) * X[:, 1]], axis=1)
    model = LWPR(3, 2, init_D=10.0, init_alpha=50.0, **({"w_gen": 0.2} | options))
    model.partial_fit(X, Y + 0.02 * rng.standard_normal(Y.shape))
    model.partial_fit(rng.uniform(1.0, 1.3, (5, 3)), np.zeros((5, 2)))  # untrusted newcomers
    trusted = [s.rf_int[1, : s.n_rf].astype(bool) for s in model._subs]
    assert all(t.any() and not t.all() for t in trusted)
    assert max(int(s.rf_int[0, : s.n_rf].max()) for s in model._subs) >= 2
    Q = rng.uniform(-1.6, 1.6, (500, 3))
    y, std = model.predict(Q, return_std=True)
    out_y, out_conf = np.empty((2, 500)), np.empty((2, 500))
    _local_form.predict(Q / model._norm_in, model._local_form(), True, out_y, out_conf)
    np.testing.assert_allclose(out_y.T * model._norm_out, y, rtol=1e-9, atol=1e-9)
    # The bound is the root of a difference of sums, so rounding of 1e-16 in them is 1e-8 in
    # the root where the difference is near 0 (one RF active).
    np.testing.assert_allclose(out_conf.T * model._norm_out, std, rtol=1e-9, atol=1e-6)
    assert (std >= NO_SUPPORT_STD).any() and (std < NO_SUPPORT_STD).any()
    # The form follows the model: after more data it is rebuilt.
    form = model._local_form()
    assert model._local_form() is form
    model.partial_fit(X[:10], Y[:10])
    assert model._local_form() is not form
