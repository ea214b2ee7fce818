"""Locally Weighted Projection Regression (LWPR).

Incremental, online non-linear function approximation by a set of locally linear models
(receptive fields, RFs), after Vijayakumar, D'Souza & Schaal, *Incremental online learning
in high dimensions*, Neural Computation 17 (2005), following the algorithm of the reference
library of Klanke, Vijayakumar & Schaal, *A library for locally weighted projection
regression*, JMLR 9 (2008):

* each RF k has a centre c_k and a distance metric D_k = M_kᵀM_k (M_k upper triangular)
  giving the activation w_k = exp(-½ (x-c_k)ᵀD_k(x-c_k)) (or the bisquare kernel);
* inside each RF an incremental partial-least-squares regression with forgetting adds
  projection directions while they reduce the leave-one-out error;
* D_k adapts by stochastic gradient descent on the penalised leave-one-out (PRESS) cost,
  optionally with incremental delta-bar-delta meta-learning of the learning rates;
* an RF is created where no RF is activated by more than ``w_gen``; of two RFs both
  activated by more than ``w_prune``, one is removed;
* every output dimension has its own, independent set of RFs.

The hot loops live in :mod:`rompla.learning._lwpr_kernels` (numba, cached on disk).
"""

from __future__ import annotations

import json
import math
import os
import zipfile
from typing import Any

import numpy as np
from numba.typed import List

from rompla.learning import _local_form
from rompla.learning import _lwpr_kernels as _k

__all__ = ["LWPR", "NO_SUPPORT_STD"]

#: Confidence (in normalised output units, i.e. multiplied by ``norm_out``) reported where
#: no receptive field is active: the reference library's ``1e20``.
NO_SUPPORT_STD = _k.NO_SUPPORT_CONF
# Receptive fields of smaller activation do not contribute to a prediction.
PREDICT_CUTOFF = 0.001

_MAGIC = "rompla.learning.LWPR"
_FORMAT_VERSION = 1
_KERNELS = {"gaussian": _k.KERNEL_GAUSSIAN, "bisquare": _k.KERNEL_BISQUARE}
_STATE_FIELDS = ("rf_mat", "rf_pmat", "rf_pvec", "rf_vec", "rf_scal", "rf_int")


class _SubModel:
    """RF storage of one output dimension; capacity grows by doubling."""

    def __init__(self, n_in: int, capacity: int) -> None:
        n = n_in
        self.n_rf = 0
        self.n_pruned = 0
        self.rf_mat = np.zeros((_k.N_MAT, capacity, n, n))
        self.rf_pmat = np.zeros((_k.N_PM, capacity, n, n))
        self.rf_pvec = np.zeros((_k.N_PV, capacity, n))
        self.rf_vec = np.zeros((_k.N_V, capacity, n))
        self.rf_scal = np.zeros((_k.N_S, capacity))
        self.rf_int = np.zeros((_k.N_I, capacity), dtype=np.int64)

    @property
    def capacity(self) -> int:
        return self.rf_scal.shape[1]

    def arrays(self) -> tuple[np.ndarray, ...]:
        """The state arrays in ``_STATE_FIELDS`` order: the kernels' ``rf`` tuple."""
        # Spelled out: a generator over _STATE_FIELDS costs ~1 µs per predict call.
        return (self.rf_mat, self.rf_pmat, self.rf_pvec, self.rf_vec, self.rf_scal, self.rf_int)

    def resize(self, capacity: int) -> None:
        for f in _STATE_FIELDS:
            old = getattr(self, f)
            new = np.zeros((old.shape[0], capacity, *old.shape[2:]), dtype=old.dtype)
            m = min(self.n_rf, capacity)
            new[:, :m] = old[:, :m]
            setattr(self, f, new)


def _as_float_array(value: Any, name: str) -> np.ndarray:
    try:
        arr = np.array(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be numeric, got {value!r}") from exc
    return arr


def _check_finite(arr: np.ndarray, name: str) -> None:
    if not np.isfinite(arr).all():
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise ValueError(
            f"{name} must be finite (no NaN/inf); found {arr[tuple(bad)]!r} at index "
            f"{tuple(int(b) for b in bad)}"
        )


# Scalar hyper-parameters that must be > 0, in the order they are checked: name, index in
# the kernels' ``hp`` vector, upper bound (or None), whether the upper bound is allowed.
_POSITIVE_SCALARS = (
    ("w_gen", _k.HP_W_GEN, 1.0, False),
    ("w_prune", _k.HP_W_PRUNE, None, False),
    ("meta_rate", _k.HP_META_RATE, None, False),
    ("init_S2", _k.HP_INIT_S2, None, False),
    ("add_threshold", _k.HP_ADD_THRESHOLD, None, False),
    ("init_lambda", _k.HP_INIT_LAMBDA, 1.0, True),
    ("final_lambda", _k.HP_FINAL_LAMBDA, 1.0, True),
    ("tau_lambda", _k.HP_TAU_LAMBDA, 1.0, True),
)


def _check_positive_int(value: Any, name: str) -> None:
    # bool is an int subclass, but LWPR(True) is surely a mistake.
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}")


def _check_real(value: Any, name: str) -> None:
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ValueError(f"{name} must be a real number, got {value!r}")


def _positive_real(
    value: Any, name: str, *, upper: float | None = None, closed: bool = False
) -> float:
    """``value`` as a float in (0, upper) (``closed``: (0, upper]), or (0, inf) without upper."""
    _check_real(value, name)
    v = float(value)
    ok = math.isfinite(v) and v > 0.0
    if upper is not None:
        ok = ok and (v <= upper if closed else v < upper)
    if not ok:
        rng = f"(0, {upper}{']' if closed else ')'}" if upper is not None else "> 0"
        raise ValueError(f"{name} must be finite and in {rng}, got {v!r}")
    return v


def _non_negative_real(value: Any, name: str) -> float:
    """``value`` as a finite float >= 0."""
    _check_real(value, name)
    if not (math.isfinite(float(value)) and float(value) >= 0.0):
        raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
    return float(value)


class LWPR:
    """Locally Weighted Projection Regression, incremental and online.

    Parameters
    ----------
    n_in : int
        Input dimension.
    n_out : int, default 1
        Output dimension; every output gets its own independent set of RFs.
    init_D : float or array of shape (n_in, n_in), default 25.0
        Distance metric of new RFs in *normalised* input units (x / norm_in); a scalar
        means ``init_D * I``. Must be symmetric positive definite (diagonal if
        ``diag_only``).
    init_alpha : float or array of shape (n_in, n_in), default 50.0
        Initial learning rate(s) of the distance-metric gradient descent.
    w_gen : float, default 0.1
        A new RF is created at x if no RF has activation greater than ``w_gen``.
    w_prune : float, default 1.0
        If two RFs both have activation greater than ``w_prune``, one is removed (the
        one with the smaller trace of D, as the reference library does). With the
        Gaussian kernel, ``w_prune >= 1`` disables pruning.
    diag_only : bool, default True
        Adapt only the diagonal of D (else the full upper-triangular factor M).
    update_D : bool, default True
        Adapt the distance metrics at all.
    meta : bool, default False
        Meta-learn per-element learning rates (incremental delta-bar-delta).
    meta_rate : float, default 250.0
        Meta learning rate.
    penalty : float, default 1e-6
        Weight of the penalty on large D in the leave-one-out cost (divided by n_in).
    init_lambda, final_lambda, tau_lambda : float, defaults 0.999, 0.99999, 0.9999
        Forgetting factor schedule per RF: starts at ``init_lambda``, then
        ``lambda <- tau_lambda * lambda + final_lambda * (1 - tau_lambda)`` per update.
    norm_in : array of shape (n_in,), optional
        Input normalisation; the model works on x / norm_in. Default ones.
    norm_out : array of shape (n_out,), optional
        Output normalisation; the model works on y / norm_out. Default ones.
    kernel : {"gaussian", "bisquare"}, default "gaussian"
        Activation kernel; bisquare is w = (1 - q/4)² for q < 4, else 0.
    init_S2 : float, default 1e-10
        Initial value of the PLS projection variance statistics (regulariser).
    add_threshold : float, default 0.5
        A PLS projection is added if the leave-one-out MSE with the current number of
        projections is below ``add_threshold`` times that with one fewer.
    initial_capacity : int, default 16
        Initial RF storage per output (doubles when exhausted; no effect on results).

    Attributes
    ----------
    n_samples_seen_ : int
        Number of training samples processed.
    n_receptive_fields_ : tuple of int, length n_out
        Number of RFs per output.
    n_pruned_ : tuple of int, length n_out
        Number of RFs pruned so far per output.
    mean_x_, var_x_ : ndarray of shape (n_in,)
        Running mean and variance of the raw training inputs (informational).

    Notes
    -----
    LWPR is deterministic: the same data in the same order give bit-identical models.
    Training one sample per call or all samples in one call gives the same model.
    """

    def __init__(
        self,
        n_in: int,
        n_out: int = 1,
        *,
        init_D: float | np.ndarray = 25.0,
        init_alpha: float | np.ndarray = 50.0,
        w_gen: float = 0.1,
        w_prune: float = 1.0,
        diag_only: bool = True,
        update_D: bool = True,
        meta: bool = False,
        meta_rate: float = 250.0,
        penalty: float = 1e-6,
        init_lambda: float = 0.999,
        final_lambda: float = 0.99999,
        tau_lambda: float = 0.9999,
        norm_in: np.ndarray | None = None,
        norm_out: np.ndarray | None = None,
        kernel: str = "gaussian",
        init_S2: float = 1e-10,
        add_threshold: float = 0.5,
        initial_capacity: int = 16,
    ) -> None:
        self.n_in = n_in
        self.n_out = n_out
        self.init_D = init_D
        self.init_alpha = init_alpha
        self.w_gen = w_gen
        self.w_prune = w_prune
        self.diag_only = diag_only
        self.update_D = update_D
        self.meta = meta
        self.meta_rate = meta_rate
        self.penalty = penalty
        self.init_lambda = init_lambda
        self.final_lambda = final_lambda
        self.tau_lambda = tau_lambda
        self.norm_in = norm_in
        self.norm_out = norm_out
        self.kernel = kernel
        self.init_S2 = init_S2
        self.add_threshold = add_threshold
        self.initial_capacity = initial_capacity
        self._configure()

    # ------------------------------------------------------------------ configuration
    _PARAM_NAMES = (
        "n_in", "n_out", "init_D", "init_alpha", "w_gen", "w_prune", "diag_only",
        "update_D", "meta", "meta_rate", "penalty", "init_lambda", "final_lambda",
        "tau_lambda", "norm_in", "norm_out", "kernel", "init_S2", "add_threshold",
        "initial_capacity",
    )  # fmt: skip

    def get_params(self, deep: bool = True) -> dict[str, Any]:
        """Constructor arguments as a dict (sklearn convention)."""
        return {name: getattr(self, name) for name in self._PARAM_NAMES}

    def _configure(self) -> None:
        """Validate the hyper-parameters and derive the arrays the kernels take.

        The checks run in a fixed order (sizes, scalars, switches, matrices, normalisers):
        of several bad arguments, the first in that order is reported.
        """
        for name in ("n_in", "n_out", "initial_capacity"):
            _check_positive_int(getattr(self, name), name)
        self.n_in = int(self.n_in)
        self.n_out = int(self.n_out)
        hp = self._hyper_parameter_vector()
        flags = self._flag_vector()
        init = self._initial_matrices()
        self._norm_in = self._norm("norm_in", self.n_in)
        self._norm_out = self._norm("norm_out", self.n_out)
        self._hp, self._flags, self._init = hp, flags, init

    def _hyper_parameter_vector(self) -> np.ndarray:
        """The scalar hyper-parameters, validated, as the kernels' ``hp`` (N_HP,)."""
        hp = np.empty(_k.N_HP)
        for name, index, upper, closed in _POSITIVE_SCALARS:
            hp[index] = _positive_real(getattr(self, name), name, upper=upper, closed=closed)
        hp[_k.HP_PENALTY] = _non_negative_real(self.penalty, "penalty")
        return hp

    def _flag_vector(self) -> np.ndarray:
        """The switches and the kernel, validated, as the kernels' ``flags`` (N_F,) int64."""
        for name in ("diag_only", "update_D", "meta"):
            if not isinstance(getattr(self, name), (bool, np.bool_)):
                raise ValueError(f"{name} must be a bool, got {getattr(self, name)!r}")
        if self.kernel not in _KERNELS:
            raise ValueError(f"kernel must be one of {sorted(_KERNELS)}, got {self.kernel!r}")
        flags = np.zeros(_k.N_F, dtype=np.int64)
        flags[_k.F_DIAG] = int(bool(self.diag_only))
        flags[_k.F_META] = int(bool(self.meta))
        flags[_k.F_UPDATE_D] = int(bool(self.update_D))
        flags[_k.F_KERNEL] = _KERNELS[self.kernel]
        return flags

    def _initial_matrices(self) -> np.ndarray:
        """init_D, its factor M and init_alpha, validated: the kernels' ``init`` (3, n, n)."""
        init_d, init_m = self._initial_metric()
        init_alpha = self._square("init_alpha", self.n_in, scalar_is_identity=False)
        if np.any(init_alpha <= 0.0):
            raise ValueError("init_alpha must be > 0")
        return np.ascontiguousarray(np.stack([init_d, init_m, init_alpha]))

    def _initial_metric(self) -> tuple[np.ndarray, np.ndarray]:
        """init_D (n, n) and its upper-triangular factor M with D = MᵀM (n, n)."""
        n = self.n_in
        init_d = self._square("init_D", n, scalar_is_identity=True)
        if not np.allclose(init_d, init_d.T, rtol=0.0, atol=0.0):
            raise ValueError("init_D must be symmetric")
        if self.diag_only and np.any(init_d[~np.eye(n, dtype=bool)] != 0.0):
            raise ValueError("init_D must be diagonal when diag_only=True")
        try:
            chol = np.linalg.cholesky(init_d)
        except np.linalg.LinAlgError as exc:
            raise ValueError("init_D must be positive definite") from exc
        if self.diag_only:
            return init_d, np.diag(np.sqrt(np.diag(init_d)))
        return init_d, np.ascontiguousarray(chol.T)

    def _square(self, name: str, n: int, *, scalar_is_identity: bool) -> np.ndarray:
        """Parameter ``name`` as an (n, n) array; a scalar s means s·I or, without
        ``scalar_is_identity``, every element s."""
        arr = _as_float_array(getattr(self, name), name)
        if arr.ndim == 0:
            arr = float(arr) * np.eye(n) if scalar_is_identity else np.full((n, n), float(arr))
        if arr.shape != (n, n):
            raise ValueError(f"{name} must be a scalar or of shape ({n}, {n}), got {arr.shape}")
        _check_finite(arr, name)
        return arr

    def _norm(self, name: str, size: int) -> np.ndarray:
        v = getattr(self, name)
        if v is None:
            return np.ones(size)
        arr = _as_float_array(v, name).reshape(-1) if np.ndim(v) <= 1 else None
        if arr is None or arr.shape != (size,):
            raise ValueError(f"{name} must have shape ({size},), got {np.shape(v)}")
        if not (np.isfinite(arr).all() and np.all(arr > 0.0)):
            raise ValueError(f"{name} must be finite and > 0, got {arr}")
        return arr

    # ------------------------------------------------------------------ input checks
    def _check_x(self, X: Any, name: str = "X") -> tuple[np.ndarray, bool]:
        x = np.asarray(X, dtype=np.float64)
        single = x.ndim == 1
        if single:
            x = x.reshape(1, -1)
        if x.ndim != 2 or x.shape[1] != self.n_in:
            raise ValueError(
                f"{name} must have shape ({self.n_in},) or (N, {self.n_in}) "
                f"(n_in={self.n_in} features), got shape {np.shape(X)}"
            )
        if not np.isfinite(x).all():
            _check_finite(x, name)
        return np.ascontiguousarray(x), single

    def _check_xy(self, X: Any, Y: Any) -> tuple[np.ndarray, np.ndarray]:
        """Shape-checked 2-D float64 views (N, n_in), (N, n_out); finiteness is checked later."""
        x = np.asarray(X, dtype=np.float64)
        if x.ndim == 1:
            single = True
            x = x.reshape(1, -1)
        else:
            single = False
        if x.ndim != 2 or x.shape[1] != self.n_in:
            raise ValueError(
                f"X must have shape ({self.n_in},) or (N, {self.n_in}) "
                f"(n_in={self.n_in} features), got shape {np.shape(X)}"
            )
        y = np.asarray(Y, dtype=np.float64)
        n_out = self.n_out
        if single:
            ok = y.shape == (n_out,) or y.shape == (1, n_out) or (n_out == 1 and y.ndim == 0)
            expected = f"({n_out},)"
        else:
            ok = y.shape == (x.shape[0], n_out) or (n_out == 1 and y.shape == (x.shape[0],))
            expected = f"({x.shape[0]}, {n_out})"
        if not ok:
            raise ValueError(
                f"Y must have shape {expected} to match X of shape {np.shape(X)} "
                f"(n_out={n_out}), got shape {np.shape(Y)}"
            )
        return np.ascontiguousarray(x), np.ascontiguousarray(y.reshape(x.shape[0], n_out))

    # ------------------------------------------------------------------ training
    def _init_state(self) -> None:
        self.n_samples_seen_ = 0
        self.mean_x_ = np.zeros(self.n_in)
        self.var_x_ = np.zeros(self.n_in)
        self._subs = [_SubModel(self.n_in, int(self.initial_capacity)) for _ in range(self.n_out)]

    @property
    def n_receptive_fields_(self) -> tuple[int, ...]:
        """Number of RFs per output (tuple of length n_out)."""
        if not self._fitted:
            raise AttributeError("n_receptive_fields_ exists only after partial_fit")
        return tuple(s.n_rf for s in self._subs)

    @property
    def n_pruned_(self) -> tuple[int, ...]:
        """Number of RFs pruned so far per output (tuple of length n_out)."""
        if not self._fitted:
            raise AttributeError("n_pruned_ exists only after partial_fit")
        return tuple(s.n_pruned for s in self._subs)

    @property
    def _fitted(self) -> bool:
        return hasattr(self, "n_samples_seen_")

    def partial_fit(self, X: np.ndarray, Y: np.ndarray) -> LWPR:
        """Update the model with one sample or a sequence of samples, in order.

        Parameters
        ----------
        X : array of shape (n_in,) or (N, n_in)
            Input(s), raw (unnormalised) units.
        Y : array of shape (n_out,) or (N, n_out)
            Target(s); for ``n_out == 1`` also a scalar or shape (N,).

        Returns
        -------
        self : LWPR
        """
        x, y = self._check_xy(X, Y)
        fitted = self._fitted
        n_seen = self.n_samples_seen_ if fitted else 0
        mean_x = self.mean_x_ if fitted else np.zeros(self.n_in)
        var_x = self.var_x_ if fitted else np.zeros(self.n_in)
        n_samples = x.shape[0]
        xn = np.empty((n_samples, self.n_in))
        yn = np.empty((self.n_out, n_samples))
        bad = _k.prepare_batch(
            x, y, self._norm_in, self._norm_out, mean_x, var_x, n_seen, xn, yn
        )  # fmt: skip
        if bad >= 0:  # nothing has been modified
            _check_finite(x, "X")
            _check_finite(y, "Y")
        if not fitted:
            self._init_state()
            self.mean_x_, self.var_x_ = mean_x, var_x
        hp, flags, init = self._hp, self._flags, self._init
        for d, sub in enumerate(self._subs):
            yd = yn[d]
            start = 0
            while True:
                stop, n_rf, n_pr = _k.update_submodel(
                    xn, yd, start, sub.n_rf, sub.arrays(), hp, flags, init
                )
                sub.n_rf = n_rf
                sub.n_pruned += n_pr
                if stop >= n_samples:
                    break
                # Capacity exhausted: grow and resume exactly where the kernel stopped.
                sub.resize(2 * sub.capacity)
                start = stop
        self.n_samples_seen_ += n_samples
        return self

    # ------------------------------------------------------------------ prediction
    def predict(
        self, X: np.ndarray, return_std: bool = False, cutoff: float = PREDICT_CUTOFF
    ) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """Predict the outputs, optionally with the LWPR confidence bound.

        Parameters
        ----------
        X : array of shape (n_in,) or (N, n_in)
            Query point(s), raw units.
        return_std : bool, default False
            Also return the reference library's confidence bound per output: the
            activation-weighted combination of the RFs' leave-one-out predictive variances
            and their disagreement, ``sqrt(Σw σ² + Σw ŷ² - (Σw ŷ)²/Σw) / Σw``. It grows as
            the total activation shrinks (away from the data) and with the local noise.
            Where no trustworthy RF is active above ``cutoff`` (or there are no RFs) it is
            ``NO_SUPPORT_STD * norm_out`` (1e20 * norm_out; large and finite) and the
            prediction is 0.
        cutoff : float, default 0.001
            Only RFs with activation above ``cutoff`` contribute.

        Returns
        -------
        y : ndarray of shape (n_out,) or (N, n_out)
        std : ndarray of the same shape, only if ``return_std``
        """
        x, single = self._check_x(X)
        cutoff = self._check_cutoff(cutoff)
        n_q = x.shape[0]
        out = np.zeros((self.n_out, n_q))
        conf = np.full((self.n_out, n_q), NO_SUPPORT_STD)
        if self._fitted and n_q:
            xn = x / self._norm_in
            wmax = np.empty(n_q)
            for d, sub in enumerate(self._subs):
                if sub.n_rf == 0:
                    continue
                _k.predict_submodel(
                    xn, sub.n_rf, sub.arrays(), self._flags, cutoff, bool(return_std),
                    out[d], conf[d], wmax,
                )  # fmt: skip
        y = np.multiply(out.T, self._norm_out, order="C")
        if single:
            y = y[0]
        if not return_std:
            return y
        std = np.multiply(conf.T, self._norm_out, order="C")
        return y, (std[0] if single else std)

    def predict_jacobian(
        self, X: np.ndarray, cutoff: float = PREDICT_CUTOFF
    ) -> tuple[np.ndarray, np.ndarray]:
        """Predict the outputs and their Jacobian with respect to the inputs.

        Parameters
        ----------
        X : array of shape (n_in,) or (N, n_in)
        cutoff : float, default 0.001

        Returns
        -------
        y : ndarray of shape (n_out,) or (N, n_out)
        J : ndarray of shape (n_out, n_in) or (N, n_out, n_in), ``J[..., i, j] = dy_i/dx_j``
            in raw units (zero where no RF is active).
        """
        x, single = self._check_x(X)
        cutoff = self._check_cutoff(cutoff)
        n_q = x.shape[0]
        out = np.zeros((self.n_out, n_q))
        jac = np.zeros((self.n_out, n_q, self.n_in))
        if self._fitted and n_q:
            xn = x / self._norm_in
            for d, sub in enumerate(self._subs):
                if sub.n_rf == 0:
                    continue
                _k.predict_jacobian_submodel(
                    xn, sub.n_rf, sub.arrays(), self._flags, cutoff, out[d], jac[d]
                )
        y = np.multiply(out.T, self._norm_out, order="C")
        J = np.transpose(jac, (1, 0, 2)) * (self._norm_out[:, None] / self._norm_in[None, :])
        J = np.ascontiguousarray(J)
        return (y[0], J[0]) if single else (y, J)

    @staticmethod
    def _check_cutoff(cutoff: float) -> float:
        c = float(cutoff)
        if not (math.isfinite(c) and 0.0 <= c < 1.0):
            raise ValueError(f"cutoff must be in [0, 1), got {cutoff!r}")
        return c

    def _prediction_view(self) -> tuple:
        """What a compiled caller of the prediction kernel needs (see
        :mod:`rompla.learning._model_kernels`): the sub-models' state tuples (a numba list),
        their RF counts, the flags and the input and output scales.  The arrays are the live
        state: valid until the next ``partial_fit``."""
        subs = List()
        for sub in self._subs:
            subs.append(sub.arrays())
        n_rfs = np.array([sub.n_rf for sub in self._subs], dtype=np.int64)
        return subs, n_rfs, self._flags, self._norm_in, self._norm_out

    def _local_form(self) -> tuple:
        """LWPR's prediction in its local-linear form (:mod:`rompla.learning._local_form`), at
        :data:`PREDICT_CUTOFF`; built once per state of the model (after a ``partial_fit``
        it is rebuilt)."""
        key = self.n_samples_seen_
        if getattr(self, "_form_key", None) != key:
            self._form = _local_form.build(
                self._subs,
                self.n_in,
                diag=bool(self._flags[_k.F_DIAG]),
                kernel=int(self._flags[_k.F_KERNEL]),
                cutoff=PREDICT_CUTOFF,
            )
            self._form_key = key
        return self._form

    # ------------------------------------------------------------------ introspection
    def receptive_fields(self, output: int = 0) -> dict[str, np.ndarray]:
        """Copies of the RF parameters of one output, for inspection and plotting.

        Returns
        -------
        dict with ``centers`` (K, n_in) raw units, ``D`` (K, n_in, n_in) normalised units,
        ``n_reg`` (K,), ``trustworthy`` (K,) bool, ``beta0`` (K,) normalised units,
        ``mean_x`` (K, n_in) raw units, ``n_data`` (K,) effective sample count.
        """
        if not self._fitted:
            raise ValueError("the model has not been trained yet (call partial_fit first)")
        if not 0 <= output < self.n_out:
            raise ValueError(f"output must be in [0, {self.n_out}), got {output}")
        s = self._subs[output]
        k = s.n_rf
        return {
            "centers": s.rf_vec[_k.V_C, :k] * self._norm_in,
            "D": s.rf_mat[_k.MAT_D, :k].copy(),
            "n_reg": s.rf_int[_k.I_NREG, :k].copy(),
            "trustworthy": s.rf_int[_k.I_TRUST, :k].astype(bool),
            "beta0": s.rf_scal[_k.S_BETA0, :k].copy(),
            "mean_x": s.rf_vec[_k.V_MEANX, :k] * self._norm_in,
            "n_data": s.rf_pvec[_k.PV_NDATA, :k, 0].copy(),
        }

    def __repr__(self) -> str:
        fitted = f", n_rf={list(self.n_receptive_fields_)}" if self._fitted else ""
        return f"LWPR(n_in={self.n_in}, n_out={self.n_out}{fitted})"

    # ------------------------------------------------------------------ persistence
    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the model to ``path``: an uncompressed NumPy ``.npz`` archive (no pickled
        objects; :meth:`load` reads it) with the entries

        - ``magic``: str, ``"rompla.learning.LWPR"``; ``format_version``: int, currently 1;
        - ``params_json``: str, JSON of :meth:`get_params` (arrays as nested lists; floats in
          ``repr`` precision, so they round-trip exactly);
        - ``fitted``: bool; if true also ``n_samples_seen`` (int), ``mean_x`` and ``var_x``
          ((n_in,) running input statistics), and for every output ``d``: ``out{d}_n_rf``,
          ``out{d}_n_pruned`` (int) and the RF state arrays ``out{d}_rf_mat``, ``_rf_pmat``,
          ``_rf_pvec``, ``_rf_vec``, ``_rf_scal``, ``_rf_int``, trimmed to the ``n_rf`` RFs in
          use (layout in :mod:`rompla.learning._lwpr_kernels`).
        """
        params = {}
        for name, v in self.get_params().items():
            params[name] = np.asarray(v).tolist() if isinstance(v, np.ndarray) else v
        data: dict[str, Any] = {
            "magic": np.array(_MAGIC),
            "format_version": np.array(_FORMAT_VERSION, dtype=np.int64),
            "params_json": np.array(json.dumps(params)),
            "fitted": np.array(self._fitted),
        }
        if self._fitted:
            data["n_samples_seen"] = np.array(self.n_samples_seen_, dtype=np.int64)
            data["mean_x"] = self.mean_x_
            data["var_x"] = self.var_x_
            for d, sub in enumerate(self._subs):
                data[f"out{d}_n_rf"] = np.array(sub.n_rf, dtype=np.int64)
                data[f"out{d}_n_pruned"] = np.array(sub.n_pruned, dtype=np.int64)
                for f in _STATE_FIELDS:
                    data[f"out{d}_{f}"] = getattr(sub, f)[:, : sub.n_rf]
        # Write through a file object so numpy does not append ".npz" to the name.
        with open(path, "wb") as fh:
            np.savez(fh, **data)

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> LWPR:
        """Read a model written by :meth:`save`.

        Raises
        ------
        FileNotFoundError
            If ``path`` does not exist.
        ValueError
            If the file is not a (complete, compatible) LWPR model file.
        """
        if not os.path.exists(path):
            raise FileNotFoundError(f"no such LWPR model file: {os.fspath(path)!r}")
        try:
            with np.load(path, allow_pickle=False) as z:
                data = {key: z[key] for key in z.files}
        except (OSError, ValueError, EOFError, zipfile.BadZipFile, KeyError) as exc:
            raise ValueError(
                f"{os.fspath(path)!r} is not a readable LWPR model file ({exc})"
            ) from exc
        try:
            return cls._from_dict(data)
        except (KeyError, TypeError, IndexError, json.JSONDecodeError) as exc:
            raise ValueError(
                f"{os.fspath(path)!r} is not a valid LWPR model file (bad or missing {exc})"
            ) from exc

    @classmethod
    def _from_dict(cls, data: dict[str, np.ndarray]) -> LWPR:
        if "magic" not in data or str(data["magic"]) != _MAGIC:
            raise ValueError("not an LWPR model file (missing or wrong 'magic' entry)")
        version = int(data["format_version"])
        if version != _FORMAT_VERSION:
            raise ValueError(
                f"unsupported LWPR file format_version {version} (expected {_FORMAT_VERSION})"
            )
        params = json.loads(str(data["params_json"]))
        for name in ("init_D", "init_alpha", "norm_in", "norm_out"):
            if isinstance(params.get(name), list):
                params[name] = np.array(params[name], dtype=np.float64)
        n_in, n_out = params.pop("n_in"), params.pop("n_out")
        model = cls(n_in, n_out, **params)
        if not bool(data["fitted"]):
            return model
        model.n_samples_seen_ = int(data["n_samples_seen"])
        model.mean_x_ = np.array(data["mean_x"], dtype=np.float64)
        model.var_x_ = np.array(data["var_x"], dtype=np.float64)
        if model.mean_x_.shape != (n_in,) or model.var_x_.shape != (n_in,):
            raise ValueError("inconsistent input statistics in LWPR model file")
        subs = []
        for d in range(n_out):
            n_rf = int(data[f"out{d}_n_rf"])
            sub = _SubModel(n_in, max(n_rf, int(model.initial_capacity)))
            sub.n_rf = n_rf
            sub.n_pruned = int(data[f"out{d}_n_pruned"])
            for f in _STATE_FIELDS:
                arr = data[f"out{d}_{f}"]
                target = getattr(sub, f)
                if arr.shape != (target.shape[0], n_rf, *target.shape[2:]):
                    raise ValueError(
                        f"entry out{d}_{f} has shape {arr.shape}, expected "
                        f"{(target.shape[0], n_rf, *target.shape[2:])}"
                    )
                target[:, :n_rf] = arr
            subs.append(sub)
        model._subs = subs
        return model
