"""Forward models ``(state, action) -> next state`` that planners and controllers plan with.

A :class:`ForwardModel` predicts, for a batch of states and actions, the state one control period
later and a per-dimension confidence ``std`` (zero for a true model).  :class:`TrueModel` wraps
known equations, so planner and controller behaviour can be separated from model error.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Protocol, runtime_checkable

import numpy as np

from rompla.learning import _model_kernels as _mk
from rompla.learning.lwpr import LWPR, PREDICT_CUTOFF
from rompla.persistence import write_json
from rompla.utils import check_finite, wrap_angles

__all__ = [
    "ForwardModel",
    "LWPRModel",
    "ModelStructure",
    "TrueModel",
    "check_model_inputs",
    "fast_predictions",
    "model_size",
    "predict_held",
    "rollout",
]


@runtime_checkable
class ForwardModel(Protocol):
    """What planners and controllers know of the system.

    Attributes:
        state_dim, action_dim: sizes of state and action.
        dt: the control period a prediction spans, s.
        periodic: bool array (nx,), the angle dimensions (wrapped into [-pi, pi)).
    """

    state_dim: int
    action_dim: int
    dt: float
    periodic: np.ndarray

    def predict_next(
        self, states: np.ndarray, actions: np.ndarray, *, return_std: bool = False
    ) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """Next states (N, nx) for states (N, nx) and actions (N, nu); with ``return_std`` also
        the confidence (N, nx) in state units."""
        ...

    def update(
        self, states: np.ndarray, actions: np.ndarray, next_states: np.ndarray
    ) -> ForwardModel:
        """Learn from real transitions: states (T, nx), actions (T, nu), next_states (T, nx)."""
        ...


def model_size(model: ForwardModel) -> int:
    """Receptive fields of a learned model; 0 for a model without them (a true model)."""
    return int(getattr(model, "total_receptive_fields", 0))


def rollout(
    model: ForwardModel,
    states: np.ndarray,
    actions: np.ndarray,
    *,
    return_std: bool = False,
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """The predicted states after each period of action sequences.

    A model with a ``rollout`` method of its own (:class:`LWPRModel`: one compiled call) is
    asked once; any other is stepped with ``predict_next``.  A branch the model drives to NaN or
    inf is NaN from there on (its widths inf), which callers treat as invalid.

    Args:
        states: shape (N, nx).
        actions: the action of each period, shape (T, N, nu).
        return_std: also return the confidence widths.

    Returns:
        Shape (T, N, nx); entry ``t`` is the state after ``t + 1`` periods (and the widths).
    """
    own = getattr(model, "rollout", None)
    if own is not None:
        return own(states, actions, return_std=return_std)
    return _stepped(model, states, actions, return_std)


def predict_held(
    model: ForwardModel, states: np.ndarray, actions: np.ndarray, steps: int
) -> np.ndarray:
    """The predicted states after each of ``steps`` control periods with each action held.

    A model with a ``predict_held(states, actions, steps)`` method of its own (a true model with a
    compiled kernel) is asked once; any other is rolled out (:func:`rollout`).

    Args:
        states: shape (N, nx).
        actions: shape (N, nu), each held for all ``steps``.
        steps: control periods, >= 1.

    Returns:
        Shape (steps, N, nx); entry ``t`` is the state after ``t + 1`` periods.
    """
    if int(steps) != steps or steps < 1:
        raise ValueError(f"steps must be an integer >= 1, got {steps!r}")
    own = getattr(model, "predict_held", None)
    if own is not None:
        return own(states, actions, int(steps))
    return rollout(model, states, _held(actions, int(steps)))


def _held(actions: np.ndarray, steps: int) -> np.ndarray:
    """Actions (N, nu) held for ``steps`` periods: a (steps, N, nu) view."""
    actions = np.asarray(actions, dtype=float)
    return np.broadcast_to(actions, (steps, *actions.shape))


def _stepped(
    model: ForwardModel, states: np.ndarray, actions: np.ndarray, return_std: bool
) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
    """:func:`rollout` by one ``model.predict_next`` call per period."""
    start = np.asarray(states, dtype=float)
    out = np.empty((actions.shape[0], *start.shape))
    std = np.empty_like(out) if return_std else None
    dead = np.zeros(start.shape[0], dtype=bool)
    x = start
    for t in range(actions.shape[0]):
        if return_std:
            x, std[t] = model.predict_next(x, actions[t], return_std=True)
        else:
            x = model.predict_next(x, actions[t])
        x = np.asarray(x, dtype=float)
        dead |= ~np.all(np.isfinite(x), axis=1)
        out[t] = x
        if np.any(dead):
            out[t, dead] = np.nan
            if return_std:
                std[t, dead] = np.inf
            # Only keeps the next batched call finite; the branch stays NaN.
            x = np.where(dead[:, None], start[0], x)
    return (out, std) if return_std else out


def check_model_inputs(
    model: ForwardModel, states: np.ndarray, actions: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``states`` (N, nx) and ``actions`` (N, nu) as float arrays; ValueError on bad shape/NaN."""
    states = np.asarray(states, dtype=float)
    actions = np.asarray(actions, dtype=float)
    if states.ndim != 2 or states.shape[1] != model.state_dim:
        raise ValueError(f"states must have shape (N, {model.state_dim}), got {states.shape}")
    if actions.ndim != 2 or actions.shape != (states.shape[0], model.action_dim):
        raise ValueError(
            f"actions must have shape ({states.shape[0]}, {model.action_dim}), got {actions.shape}"
        )
    check_finite(states, "states")
    check_finite(actions, "actions")
    return states, actions


class TrueModel:
    """Known equations as a :class:`ForwardModel` (zero confidence width, learns nothing).

    Args:
        transition: batched ``(states (N, nx), actions (N, nu)) -> next states (N, nx)``.
        state_dim, action_dim: sizes.
        dt: control period, s.
        periodic: angle dimensions, shape (nx,).
        held: optionally, ``(states (N, nx), actions (N, nu), steps) -> states (steps, N, nx)``
            with the actions held: the same predictions as ``steps`` calls of ``transition``, in
            one (compiled) call.
    """

    def __init__(
        self,
        transition: Callable[[np.ndarray, np.ndarray], np.ndarray],
        *,
        state_dim: int,
        action_dim: int,
        dt: float,
        periodic: np.ndarray,
        held: Callable[[np.ndarray, np.ndarray, int], np.ndarray] | None = None,
    ) -> None:
        self.transition = transition
        self.held = held
        self.state_dim = int(state_dim)
        self.action_dim = int(action_dim)
        self.dt = float(dt)
        self.periodic = np.array(periodic, bool)  # writeable: read-only is another numba type

    @classmethod
    def cartpole(cls, plant: object) -> TrueModel:
        """Eqs. 5-6 (RK4) with the constants of a MuJoCo cart-pole plant."""
        from rompla.plants.cartpole import CartPoleEquations, CartPoleParams

        equations = CartPoleEquations(
            CartPoleParams.from_model(plant.model), dt=plant.dt, substeps=plant.frame_skip
        )
        return cls(
            equations.next_state,
            state_dim=4,
            action_dim=1,
            dt=plant.dt,
            periodic=plant.periodic,
            held=equations.held_states,
        )

    @classmethod
    def of_plant(cls, plant: object) -> TrueModel:
        """A plant's own noise-free dynamics: one ``rollout`` step per prediction, and one
        ``rollout`` of all the periods for a held action (angles wrapped only at the end, which
        the dynamics do not see)."""

        def transition(states: np.ndarray, actions: np.ndarray) -> np.ndarray:
            trajectories, _ = plant.rollout(states, actions[:, None, :])
            return trajectories[:, 1]

        def held(states: np.ndarray, actions: np.ndarray, steps: int) -> np.ndarray:
            trajectories, _ = plant.rollout(states, np.repeat(actions[:, None, :], steps, axis=1))
            return np.moveaxis(trajectories[:, 1:], 1, 0)

        return cls(
            transition,
            state_dim=plant.state_dim,
            action_dim=plant.action_dim,
            dt=plant.dt,
            periodic=plant.periodic,
            held=held,
        )

    def predict_next(
        self, states: np.ndarray, actions: np.ndarray, *, return_std: bool = False
    ) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        states, actions = check_model_inputs(self, states, actions)
        nxt = wrap_angles(self.transition(states, actions), self.periodic)
        return (nxt, np.zeros_like(nxt)) if return_std else nxt

    def predict_held(self, states: np.ndarray, actions: np.ndarray, steps: int) -> np.ndarray:
        """States after each of ``steps`` periods with the actions held, shape (steps, N, nx)."""
        if self.held is None:
            return _stepped(self, states, _held(actions, steps), False)
        states, actions = check_model_inputs(self, states, actions)
        return wrap_angles(
            np.asarray(self.held(states, actions, steps), dtype=float), self.periodic
        )

    def update(self, states: np.ndarray, actions: np.ndarray, next_states: np.ndarray) -> TrueModel:
        return self


@dataclass(frozen=True)
class ModelStructure:
    """Structure assumed beyond the paper's plain model, by state names; the default assumes none.

    :func:`rompla.learning.structure.derive_structure` reads it from an MJCF plant.

    Attributes:
        inputs: the state dimensions the model sees, besides the action (default: all).
            Dropping, e.g., the cart's position and velocity encodes that the cart-pole's
            accelerations do not depend on where the cart is.
        kinematic: ``(position, velocity)`` name pairs whose position is not learned but
            integrated from the velocity, ``p' = p + dt (v + v') / 2`` (exact for constant
            acceleration); only the other dimensions' rates are learned.
        circular: input angles (periodic state dimensions) the model sees as their sine and
            cosine: a function of a wrapped angle is then continuous across its wrap (the
            cart-pole's swing-up starts on it, at -pi), and gravity's pull, ``sin(theta)``, is
            linear in a receptive field however wide it is.  ``derive_structure`` names the
            angles this holds for, and the derived settings use it (see
            :mod:`rompla.phases.settings` for what it did).
    """

    inputs: tuple[str, ...] | None = None
    kinematic: tuple[tuple[str, str], ...] = ()
    circular: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if self.inputs is not None:
            object.__setattr__(self, "inputs", tuple(self.inputs))
        object.__setattr__(self, "kinematic", tuple(tuple(p) for p in self.kinematic))
        object.__setattr__(self, "circular", tuple(self.circular))
        if any(len(pair) != 2 for pair in self.kinematic):
            raise ValueError(f"ModelStructure.kinematic pairs are (position, velocity): {self}")

    def indices(self, state_names: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(inputs, learned, kinematic)`` as indices into ``state_names``: input dimensions
        (k,), learned output dimensions (m,) and (position, velocity) pairs (p, 2).

        Raises:
            ValueError: a name that is not a state name, or nothing left to learn.
        """
        names = list(state_names)
        used = [*(self.inputs or ()), *(n for pair in self.kinematic for n in pair), *self.circular]
        unknown = [n for n in used if n not in names]
        if unknown:
            raise ValueError(f"ModelStructure names {unknown} are not state names {names}")
        inputs = (
            np.arange(len(names)) if self.inputs is None else [names.index(n) for n in self.inputs]
        )
        kinematic = np.array(
            [[names.index(p), names.index(v)] for p, v in self.kinematic], dtype=int
        ).reshape(-1, 2)
        learned = np.array([i for i in range(len(names)) if i not in kinematic[:, 0]], dtype=int)
        if learned.size == 0:
            raise ValueError(f"ModelStructure {self} leaves no state rate to learn")
        return np.asarray(inputs, dtype=int), learned, kinematic


class LWPRModel:
    """The paper's forward model: LWPR learns the state rate from (state, action).

    Inputs are ``(state, action)``, normalised by the half-widths of the task's sampling box and
    the action bounds (LWPR's ``norm_in``), so that ``init_D`` is in those units.  The output is
    the state rate ``(x_{t+1} - x_t) / dt`` with angle differences wrapped; a prediction is
    ``wrap(x + dt * rate)``.  LWPR's ``norm_out`` is set from the first batch of data (the largest
    absolute rate per dimension), since rates have no a-priori scale.  ``structure`` optionally
    drops inputs, integrates positions kinematically and gives angles as their sine and cosine
    (:class:`ModelStructure`).

    Confidence: LWPR's per-output bound times ``dt``, in state units, capped at the sampling
    box's width (where no receptive field is active LWPR returns a huge value; a capped
    "knows nothing" keeps costs that multiply by it finite).  Integrated positions take their
    velocity's confidence times ``dt / 2``.

    Args:
        state_scale: half-widths of the state box, shape (nx,) (e.g. of the task's sampling box).
        action_scale: half-widths of the action box, shape (nu,).
        dt: control period, s.
        periodic: angle dimensions, shape (nx,).
        state_names: names of the state dimensions (nx,), which ``structure`` refers to.
        structure: assumed structure (default: none, the paper's model).
        lwpr_options: keyword arguments of :class:`~rompla.learning.lwpr.LWPR` (``init_D`` etc.).
    """

    def __init__(
        self,
        *,
        state_scale: np.ndarray,
        action_scale: np.ndarray,
        dt: float,
        periodic: np.ndarray,
        state_names: tuple[str, ...],
        structure: ModelStructure | None = None,
        lwpr_options: dict | None = None,
    ) -> None:
        self.state_scale = np.asarray(state_scale, dtype=float)
        self.action_scale = np.asarray(action_scale, dtype=float)
        for name, scale in (("state_scale", self.state_scale), ("action_scale", self.action_scale)):
            if scale.ndim != 1 or np.any(~np.isfinite(scale)) or np.any(scale <= 0):
                raise ValueError(f"{name} must be a finite vector > 0, got {scale}")
        self.state_dim = self.state_scale.size
        self.action_dim = self.action_scale.size
        self.dt = float(dt)
        self.periodic = np.array(periodic, bool)  # writeable: read-only is another numba type
        self.state_names = tuple(state_names)
        if len(self.state_names) != self.state_dim:
            raise ValueError(
                f"{len(self.state_names)} state names for {self.state_dim} state dimensions"
            )
        self.structure = structure or ModelStructure()
        self.lwpr_options = dict(lwpr_options or {})
        self._inputs_idx, self._learned, self._kin = self.structure.indices(self.state_names)
        names = [self.state_names[i] for i in self._inputs_idx]
        self._circular = np.array([n in self.structure.circular for n in names], bool)
        stray = [n for n in self.structure.circular if n not in names]
        flat = [n for n in self.structure.circular if not self.periodic[self.state_names.index(n)]]
        if stray or flat:
            raise ValueError(
                f"ModelStructure.circular must name periodic model inputs: {stray + flat} "
                f"are not (inputs {names}, periodic {self.periodic.tolist()})"
            )
        self.lwpr_: LWPR | None = None

    @classmethod
    def for_task(
        cls,
        plant: object,
        task: object,
        *,
        structure: ModelStructure | None = None,
        **lwpr_options: object,
    ) -> LWPRModel:
        """A model scaled by ``task``'s sampling box and ``plant``'s action bounds."""
        return cls(
            state_scale=(task.sample_high - task.sample_low) / 2,
            action_scale=(plant.action_high - plant.action_low) / 2,
            dt=plant.dt,
            periodic=plant.periodic,
            state_names=plant.state_names,
            structure=structure,
            lwpr_options=lwpr_options,
        )

    def unfitted(self) -> LWPRModel:
        """A model of the same construction that has learned nothing (as sklearn's ``clone``)."""
        return type(self)(
            state_scale=self.state_scale,
            action_scale=self.action_scale,
            dt=self.dt,
            periodic=self.periodic,
            state_names=self.state_names,
            structure=self.structure,
            lwpr_options=self.lwpr_options,
        )

    @property
    def total_receptive_fields(self) -> int:
        """Total receptive fields over all outputs (0 before any data)."""
        return 0 if self.lwpr_ is None else int(sum(self.lwpr_.n_receptive_fields_))

    @property
    def n_samples_seen(self) -> int:
        return 0 if self.lwpr_ is None else int(self.lwpr_.n_samples_seen_)

    def _x(self, states: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """LWPR's input (N, n_in): each input dimension, a circular one as (sin, cos), then
        the action."""
        columns = []
        for i, circular in zip(self._inputs_idx, self._circular):
            columns += [np.sin(states[:, i]), np.cos(states[:, i])] if circular else [states[:, i]]
        return np.column_stack([*columns, actions])

    def _input_scale(self) -> np.ndarray:
        """LWPR's ``norm_in``: the sampling box's half-widths, and 1, their half-range, for a
        sine or cosine.  (The angle's half-width for them, so that a receptive field spans
        the angles it spans without the features, was tried: see :mod:`rompla.phases.settings`.)"""
        scale = []
        for i, circular in zip(self._inputs_idx, self._circular):
            scale += [1.0, 1.0] if circular else [self.state_scale[i]]
        return np.concatenate([scale, self.action_scale])

    def update(self, states: np.ndarray, actions: np.ndarray, next_states: np.ndarray) -> LWPRModel:
        """Learn from transitions, in order: states (T, nx), actions (T, nu), next (T, nx)."""
        states, actions = check_model_inputs(self, states, actions)
        next_states = np.asarray(next_states, dtype=float)
        if next_states.shape != states.shape:
            raise ValueError(f"next_states must have shape {states.shape}, got {next_states.shape}")
        check_finite(next_states, "next_states")
        if states.shape[0] == 0:
            return self
        rates = (wrap_angles(next_states - states, self.periodic) / self.dt)[:, self._learned]
        if self.lwpr_ is None:
            norm_in = self._input_scale()
            self.lwpr_ = LWPR(
                norm_in.size,
                self._learned.size,
                norm_in=norm_in,
                norm_out=np.maximum(np.abs(rates).max(axis=0), 1e-6),
                **self.lwpr_options,
            )
        self.lwpr_.partial_fit(self._x(states, actions), rates)
        return self

    def predict_next(
        self, states: np.ndarray, actions: np.ndarray, *, return_std: bool = False
    ) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        states, actions = check_model_inputs(self, states, actions)
        cap = 2 * self.state_scale
        if self.lwpr_ is None:  # knows nothing: predicts no change, with no confidence
            nxt = wrap_angles(states, self.periodic)
            return (nxt, np.broadcast_to(cap, states.shape).copy()) if return_std else nxt
        rate, rate_std = self.lwpr_.predict(self._x(states, actions), return_std=True)
        nxt = states.copy()
        std = np.empty_like(states)
        nxt[:, self._learned] += self.dt * rate
        std[:, self._learned] = self.dt * rate_std
        if self._kin.size:
            pos, vel = self._kin[:, 0], self._kin[:, 1]
            nxt[:, pos] += 0.5 * self.dt * (states[:, vel] + nxt[:, vel])
            std[:, pos] = 0.5 * self.dt * std[:, vel]
        nxt = wrap_angles(nxt, self.periodic)
        return (nxt, np.minimum(std, cap)) if return_std else nxt

    def rollout(
        self,
        states: np.ndarray,
        actions: np.ndarray,
        *,
        return_std: bool = False,
        local: bool = False,
    ) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        """The predicted states after each period of action sequences, in one compiled call.

        Equal, bit for bit, to feeding each prediction of :meth:`predict_next` back to it.

        Args:
            states: start states, shape (N, nx).
            actions: the action of each period, shape (T, N, nu).
            return_std: also return the confidence widths of each prediction.
            local: predict with LWPR's local-linear form (:meth:`compiled`): equal up to
                rounding, not bit for bit, and several times faster.

        Returns:
            Shape (T, N, nx): entry ``t`` is the state after ``t + 1`` periods (and the widths,
            of the same shape, with ``return_std``).
        """
        actions = np.asarray(actions, dtype=float)
        if actions.ndim != 3 or actions.shape[0] < 1:
            raise ValueError(
                f"actions must have shape (T >= 1, N, {self.action_dim}), got {actions.shape}"
            )
        states, _ = check_model_inputs(self, states, actions[0])
        check_finite(actions, "actions")
        cap = 2 * self.state_scale
        shape = (actions.shape[0], *states.shape)
        if self.lwpr_ is None:  # knows nothing: predicts no change, with no confidence
            out = np.broadcast_to(wrap_angles(states, self.periodic), shape).copy()
            return (out, np.broadcast_to(cap, shape).copy()) if return_std else out
        out, std = np.empty(shape), np.empty(shape if return_std else (0, 0, 0))
        kernel = _mk.local_rollout if local else _mk.rollout
        kernel(
            states, np.ascontiguousarray(actions), self.compiled(local=local), return_std, out, std
        )
        return (out, std) if return_std else out

    def compiled(self, *, local: bool = False) -> tuple | None:
        """The model as compiled kernels take it (see :mod:`rompla.learning._model_kernels`);
        None before any data.

        Args:
            local: with LWPR's prediction in its local-linear form (equal to rounding, several
                times faster; what GAL-MPC's cost uses) instead of bit for bit
                :meth:`predict_next`'s.

        The arrays are LWPR's live state or built from it: valid until the next :meth:`update`.
        """
        if self.lwpr_ is None:
            return None
        if local:
            prediction = self.lwpr_._local_form()
        else:
            subs, n_rfs, flags, _, _ = self.lwpr_._prediction_view()
            prediction = (subs, n_rfs, flags, PREDICT_CUTOFF)
        return (
            self._inputs_idx, self._circular, self._learned, self._kin, self.dt, self.periodic,
            self.lwpr_._norm_in, self.lwpr_._norm_out, 2 * self.state_scale, prediction,
        )  # fmt: skip

    def predict_held(
        self, states: np.ndarray, actions: np.ndarray, steps: int, *, local: bool = False
    ) -> np.ndarray:
        """States after each of ``steps`` periods with the actions (N, nu) held, shape
        (steps, N, nx): one :meth:`rollout` (``local`` as there)."""
        return self.rollout(states, _held(actions, int(steps)), local=local)

    def save(self, path: str | os.PathLike) -> None:
        """Write the model: LWPR's state to ``path`` (``.npz``) and this wrapper's settings to
        ``path`` with the suffix ``.json``."""
        if self.lwpr_ is None:
            raise ValueError("cannot save an LWPRModel that has seen no data")
        path = Path(path)
        self.lwpr_.save(path)
        meta = {
            "format_version": 2,
            "kind": "LWPRModel",
            "state_scale": self.state_scale.tolist(),
            "action_scale": self.action_scale.tolist(),
            "dt": self.dt,
            "periodic": self.periodic.tolist(),
            "state_names": list(self.state_names),
            "inputs": None if self.structure.inputs is None else list(self.structure.inputs),
            "kinematic": [list(p) for p in self.structure.kinematic],
            "circular": list(self.structure.circular),
            "lwpr_options": {k: _plain(v) for k, v in self.lwpr_options.items()},
        }
        write_json(path.with_suffix(".json"), meta)

    @classmethod
    def load(cls, path: str | os.PathLike) -> LWPRModel:
        """Restore a model written by :meth:`save`.

        Raises:
            FileNotFoundError: either file is missing.
            ValueError: the files are not an LWPRModel's.
        """
        path = Path(path)
        meta_path = path.with_suffix(".json")
        if not meta_path.is_file():
            raise FileNotFoundError(f"LWPRModel settings file not found: {meta_path}")
        try:
            meta = json.loads(meta_path.read_text())
            if meta.get("kind") != "LWPRModel" or meta.get("format_version") != 2:
                raise ValueError("not an LWPRModel settings file of format 2")
            structure = ModelStructure(
                inputs=None if meta["inputs"] is None else tuple(meta["inputs"]),
                kinematic=tuple(tuple(p) for p in meta["kinematic"]),
                circular=tuple(meta.get("circular", ())),  # saved before it existed: none
            )
            model = cls(
                state_scale=np.array(meta["state_scale"]),
                action_scale=np.array(meta["action_scale"]),
                dt=meta["dt"],
                periodic=np.array(meta["periodic"], bool),
                state_names=tuple(meta["state_names"]),
                structure=structure,
                lwpr_options=meta["lwpr_options"],
            )
        except (json.JSONDecodeError, KeyError, TypeError) as err:
            raise ValueError(f"{meta_path} is not an LWPRModel settings file: {err}") from err
        model.lwpr_ = LWPR.load(path)
        return model


class _LocalPredictions:
    """An :class:`LWPRModel` predicting through its local-linear form (see
    :func:`fast_predictions`); everything else is the model's own."""

    def __init__(self, model: LWPRModel) -> None:
        self._model = model

    def __getattr__(self, name: str) -> object:
        if name.startswith("_"):  # copy and pickle probe a half-built object (no _model yet)
            raise AttributeError(name)
        return getattr(self._model, name)

    def predict_next(
        self, states: np.ndarray, actions: np.ndarray, *, return_std: bool = False
    ) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        out = self.rollout(states, np.asarray(actions, float)[None], return_std=return_std)
        return (out[0][0], out[1][0]) if return_std else out[0]

    def rollout(
        self, states: np.ndarray, actions: np.ndarray, *, return_std: bool = False
    ) -> np.ndarray | tuple[np.ndarray, np.ndarray]:
        return self._model.rollout(states, actions, return_std=return_std, local=True)

    def predict_held(self, states: np.ndarray, actions: np.ndarray, steps: int) -> np.ndarray:
        return self._model.predict_held(states, actions, steps, local=True)


def fast_predictions(model: ForwardModel) -> ForwardModel:
    """``model`` for a planner that needs speed more than bit-for-bit predictions: an
    :class:`LWPRModel` predicts through LWPR's local-linear form (equal up to rounding, several
    times faster, no Python-side view of LWPR's state per call); any other model as it is."""
    return _LocalPredictions(model) if isinstance(model, LWPRModel) else model


def _plain(value: object) -> object:
    return value.tolist() if isinstance(value, np.ndarray) else value
