"""GAL-MPC: genetic active-learning model-predictive control (section V-B-2, Fig. 7, eq. 4).

Every control period the controller

1. selects the reference state nearest the current state (task metric, angles wrapped), searching
   only a window ahead of the current reference index, which never decreases;
2. runs a few generations of a :class:`~rompla.control.genetic.GeneticOptimizer` against a forward
   model, evaluating the whole population in one batched ``predict_next`` call per predicted
   control period;
3. applies the best first action.

The cost (eq. 4, per predicted state ``S`` against its reference ``R``)::

    J = ||R - S||_w  -  K * sigma(S) * D(S + 2 std(S), R)

``||.||_w`` is the task's weighted, angle-wrapped norm (``Task.distance``); ``std`` is the model's
per-dimension confidence; ``sigma = ||std||_w`` is that confidence combined into a scalar in the
same weighted units as the tracking error; ``D`` is the density of ``N(R, diag(d_1..d_n))``
normalised to peak 1, ``D(x, R) = exp(-1/2 sum_j (x_j - R_j)^2 / d_j)``, so ``K`` is "how much
tracking error one unit of (weighted) model uncertainty near the reference is worth".  With a
mature (or true) model ``std = 0`` and only tracking remains.

Modes (:class:`GALMPCConfig`):

- ``"one_step"``, the paper's: the GA searches the action ``u`` (nu,) minimising eq. 4 for
  ``S = f(S_t, u)`` against the reference one control period ahead of the selected one.
- ``"horizon"``: the GA searches ``horizon_blocks`` piecewise-constant action blocks of
  ``block_steps`` control periods each; the cost is summed along the predicted rollout against
  the reference ahead (the goal once the reference runs out), plus a rail penalty for predicted
  states outside ``[valid_low, valid_high]``.  Blocks are anchored in time and the population is
  carried from step to step, shifted by one control period (exact for the previous plan).
- ``"hybrid"``: one-step while reference remains, horizon once the selected index is the last.

Measured with the true cart-pole model (``examples/galmpc_true_model.py``, a smoothed 2 s swing-up
reference ending inside the goal box, 10 s episodes, 10 per level): the one-step cost tracks the
swing-up into the goal box but cannot hold the pole there (a one-period look-ahead does not see
the fall coming), 0/10 at force noise 0, 1 and 2 N; horizon and hybrid modes 10/10 at each level.
A step costs about ``generations`` (one-step) or ``horizon_blocks * block_steps *
horizon_generations`` (horizon) batched model calls plus ~1.5 ms of GA and cost arithmetic.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rompla.control.genetic import GeneticOptimizer
from rompla.learning.model import ForwardModel
from rompla.plants.base import plant_bounds
from rompla.tasks.task import Task
from rompla.utils import as_rng, check_finite

__all__ = ["GALMPC", "MODES", "GALMPCConfig"]

MODES = ("one_step", "horizon", "hybrid")


@dataclass(frozen=True)
class GALMPCConfig:
    """Hyper-parameters of :class:`GALMPC`.

    Attributes:
        mode: ``"one_step"`` (eq. 4 as in the paper), ``"horizon"`` or ``"hybrid"``.
        population: GA candidates per generation.
        generations: GA generations per control step in one-step mode (one model call each).
        horizon_generations: GA generations per control step in horizon mode (each one batched
            model call per predicted control period); the population is carried over steps.
        elite: candidates kept unchanged between generations.
        mutation_scale: GA mutation std as a fraction of the action range.
        mutation_decay: one-step mode's per-generation mutation-scale factor (finer search).
        K: active-learning weight of eq. 4 (0: pure tracking).
        d: diagonal of D's covariance, one value per state dimension, in squared state units;
            default ``(2 * task.tolerance) ** 2``.
        weights: tracking-metric weights (nx,); default ``task.weights``.
        horizon_blocks: action blocks in horizon mode.
        block_steps: control periods per block (10 x 5 x 20 ms = 1 s on the cart-pole).
        rail_penalty: cost per predicted state outside the valid region, plus this times its
            weighted excess; horizon mode.
        search_window: how far ahead of the current reference index the nearest reference point
            is searched, s.
        advance_tolerance: when the state is within this (task metric) of the reference point
            one control period ahead, the index advances at least to it, so that selection
            cannot stall short of the end on a reference the state follows; default the
            weighted norm of ``task.tolerance``.
        finish_in_goal: once the state is in the goal region the reference counts as done (the
            index jumps to its end).
    """

    mode: str = "horizon"
    population: int = 24
    generations: int = 10
    horizon_generations: int = 1
    elite: int = 2
    mutation_scale: float = 0.1
    mutation_decay: float = 0.7
    K: float = 0.0
    d: tuple[float, ...] | None = None
    weights: tuple[float, ...] | None = None
    horizon_blocks: int = 10
    block_steps: int = 5
    rail_penalty: float = 10.0
    search_window: float = 0.5
    advance_tolerance: float | None = None
    finish_in_goal: bool = True

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        for name in (
            "population",
            "generations",
            "horizon_generations",
            "horizon_blocks",
            "block_steps",
        ):
            value = getattr(self, name)
            if int(value) != value or value < 1:
                raise ValueError(f"GALMPCConfig.{name} must be an integer >= 1, got {value!r}")
        if self.population < 2 or not 0 <= self.elite < self.population:
            raise ValueError(
                f"need population >= 2 and 0 <= elite < population, got {self.population}, "
                f"{self.elite}"
            )
        for name in ("K", "rail_penalty", "search_window", "mutation_scale"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"GALMPCConfig.{name} must be finite and >= 0, got {value!r}")
        if self.advance_tolerance is not None and not self.advance_tolerance >= 0:
            raise ValueError(f"advance_tolerance must be >= 0, got {self.advance_tolerance!r}")


class GALMPC:
    """Genetic active-learning MPC tracking a state reference with a forward model.

    Args:
        model: the forward model (``predict_next(states, actions, return_std=True)``).
        task: the task (metric, goal region, angle dimensions).
        reference_times: shape (K+1,), strictly increasing, s (e.g. ``dt * arange(K+1)``).
        reference_states: shape (K+1, nx), e.g. the smoothed phase-1 trajectory.
        action_low, action_high: action bounds, shape (nu,).
        valid_low, valid_high: the valid region (the rail), shape (nx,), ``±inf`` if unbounded.
        config: hyper-parameters.
        rng: seed or generator of the GA; the controller is deterministic for a seed.

    Attributes:
        reference_index_: index of the selected reference point.
        reference_state_: the selected reference point, (nx,).
        target_state_: the state the first predicted step is compared with, (nx,).
        last_cost_: the best cost found in the last :meth:`act`.
        last_mode_: ``"one_step"`` or ``"horizon"``, the mode the last :meth:`act` ran.
        last_prediction_: predicted next state under the chosen action, (nx,).

    Raises:
        ValueError: shapes that do not match the model, bad bounds or references.
    """

    def __init__(
        self,
        model: ForwardModel,
        task: Task,
        reference_times: np.ndarray,
        reference_states: np.ndarray,
        *,
        action_low: np.ndarray,
        action_high: np.ndarray,
        valid_low: np.ndarray | None = None,
        valid_high: np.ndarray | None = None,
        config: GALMPCConfig | None = None,
        rng: np.random.Generator | int | None = None,
    ) -> None:
        self.model, self.task = model, task
        self.config = cfg = GALMPCConfig() if config is None else config
        nx, nu = int(model.state_dim), int(model.action_dim)
        if task.state_dim != nx:
            raise ValueError(f"task has {task.state_dim} state dimensions, the model {nx}")
        self.nx, self.nu, self.dt = nx, nu, float(model.dt)

        times = np.asarray(reference_times, dtype=float)
        ref = np.asarray(reference_states, dtype=float)
        if times.ndim != 1 or times.size < 1:
            raise ValueError(f"reference_times must have shape (K+1,), got {times.shape}")
        if ref.shape != (times.size, nx):
            raise ValueError(
                f"reference_states must have shape ({times.size}, {nx}), got {ref.shape}"
            )
        check_finite(times, "reference_times")
        check_finite(ref, "reference_states")
        if np.any(np.diff(times) <= 0):
            raise ValueError("reference_times must be strictly increasing")
        self.reference_times, self.reference_states = times, task.difference(ref, 0.0)

        self.action_low = self._vector(action_low, nu, "action_low")
        self.action_high = self._vector(action_high, nu, "action_high")
        if not np.all(self.action_low < self.action_high):
            raise ValueError("action_low must be below action_high")
        self.valid_low = self._vector(
            -np.inf if valid_low is None else valid_low, nx, "valid_low", finite=False
        )
        self.valid_high = self._vector(
            np.inf if valid_high is None else valid_high, nx, "valid_high", finite=False
        )
        if np.any(np.isnan(self.valid_low)) or np.any(np.isnan(self.valid_high)):
            raise ValueError("valid_low/valid_high must not be NaN")
        self.weights = (
            task.weights if cfg.weights is None else self._vector(cfg.weights, nx, "config.weights")
        )
        self.d = (
            (2.0 * task.tolerance) ** 2 if cfg.d is None else self._vector(cfg.d, nx, "config.d")
        )
        if np.any(self.weights < 0) or np.any(self.d <= 0):
            raise ValueError("config.weights must be >= 0 and config.d > 0")
        self.advance_tolerance = (
            float(np.linalg.norm(task.weights * task.tolerance))
            if cfg.advance_tolerance is None
            else float(cfg.advance_tolerance)
        )
        # The rail is checked on non-periodic, bounded dimensions only.
        self._rail = ~np.asarray(task.periodic, bool) & (
            np.isfinite(self.valid_low) | np.isfinite(self.valid_high)
        )
        self._rng = as_rng(rng)
        self._precompute_reference()
        self.reset()

    @classmethod
    def for_plant(
        cls,
        model: ForwardModel | None,
        plant: object,
        task: Task,
        reference_times: np.ndarray | None = None,
        reference_states: np.ndarray | None = None,
        *,
        config: GALMPCConfig | None = None,
        rng: np.random.Generator | int | None = None,
    ) -> GALMPC:
        """A controller with the plant's action bounds and valid region.

        ``model=None`` plans with the plant's own noise-free dynamics
        (:meth:`TrueModel.of_plant`); no reference means "go for the goal" (a one-point
        reference at the goal).
        """
        if model is None:
            from rompla.learning.model import TrueModel

            model = TrueModel.of_plant(plant)
        if reference_states is None:
            reference_states = np.asarray(task.goal, float)[None]
            reference_times = np.zeros(1)
        elif reference_times is None:
            reference_times = plant.dt * np.arange(len(reference_states))
        return cls(
            model,
            task,
            reference_times,
            reference_states,
            config=config,
            rng=rng,
            **plant_bounds(plant),
        )

    # -- episode state ---------------------------------------------------------------------------
    def reset(self) -> GALMPC:
        """Start of an episode: reference index back to 0, warm starts forgotten."""
        self.reference_index_ = 0
        self.reference_state_ = self.reference_states[0].copy()
        self.target_state_ = self.reference_states[0].copy()
        self.last_cost_ = np.nan
        self.last_mode_: str | None = None
        self.last_prediction_: np.ndarray | None = None
        self._last_action = 0.5 * (self.action_low + self.action_high)
        self._plan: np.ndarray | None = None  # horizon population (P, H, nu)
        self._plan_costs: np.ndarray | None = None
        self._phase = 0  # control periods already spent in the first (time-anchored) block
        self._selected = False  # no selection yet in this episode
        # Fresh optimizers too: an episode then depends only on the generator's state, so a
        # controller saved or checkpointed between episodes continues identically.
        self._opt_one: GeneticOptimizer | None = None
        self._opt_horizon: GeneticOptimizer | None = None
        return self

    def act(self, state: np.ndarray) -> np.ndarray:
        """The action (nu,) for ``state`` (nx,)."""
        s = np.asarray(state, dtype=float)
        if s.shape != (self.nx,):
            raise ValueError(f"state must have shape ({self.nx},), got {s.shape}")
        check_finite(s, "state")
        index = self._select_reference(s)
        targets = self._targets[index]  # (T, nx) reference ahead, then the goal
        mode = self.config.mode
        if mode == "hybrid":
            mode = "horizon" if index == self._last else "one_step"
        if mode == "one_step":
            action = self._act_one_step(s, targets[0])
            self._plan = None  # a later horizon phase starts fresh
        else:
            action = self._act_horizon(s, targets)
        self.last_mode_ = mode
        self.target_state_ = targets[0].copy()
        self._last_action = action
        return action.copy()

    # -- reference ---------------------------------------------------------------------------
    def _precompute_reference(self) -> None:
        times, n = self.reference_times, self.reference_times.size
        self._last = n - 1
        eps = 1e-9 * self.dt
        nxt = np.searchsorted(times, times + self.dt - eps, side="left")
        self._next_index = np.clip(np.maximum(nxt, np.arange(n) + 1), 0, n - 1)
        end = np.searchsorted(times, times + self.config.search_window + eps, side="right")
        self._window_end = np.maximum(end, self._next_index + 1)  # exclusive
        horizon = self.config.horizon_blocks * self.config.block_steps
        ahead = times[:, None] + self.dt * np.arange(1, horizon + 1)[None]  # (n, T)
        idx = np.clip(np.searchsorted(times, ahead - eps, side="left"), 0, n - 1)
        targets = self.reference_states[idx]  # (n, T, nx)
        targets[ahead > times[-1] + eps] = np.asarray(self.task.goal, float)
        self._targets = targets

    def _select_reference(self, state: np.ndarray) -> int:
        i = self.reference_index_
        if i < self._last:
            if self.config.finish_in_goal and self.task.is_goal(state):
                j = self._last
            else:
                window = self.reference_states[i : self._window_end[i]]
                dist = self._distance(window, state)
                j = i + int(np.argmin(dist))
                # Time has passed since the last selection: on a reference the state follows
                # (within advance_tolerance of the next point) advance at least to it.
                ahead = self._next_index[i]
                if self._selected and dist[ahead - i] <= self.advance_tolerance:
                    j = max(j, ahead)
            self.reference_index_ = i = j
            self.reference_state_ = self.reference_states[i].copy()
        self._selected = True
        return i

    def _distance(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return np.linalg.norm(self.task.difference(a, b) * self.weights, axis=-1)

    # -- cost --------------------------------------------------------------------------------
    def stage_cost(
        self, predicted: np.ndarray, std: np.ndarray, reference: np.ndarray
    ) -> np.ndarray:
        """Eq. 4 for predicted states (..., nx) with confidence std (..., nx); shape (...,)."""
        cost = self._distance(predicted, reference)
        if self.config.K > 0:
            sigma = np.linalg.norm(std * self.weights, axis=-1)
            shifted = self.task.difference(predicted + 2.0 * std, reference)
            density = np.exp(-0.5 * np.sum(shifted**2 / self.d, axis=-1))
            cost = cost - self.config.K * sigma * density
        return cost

    def _rail_cost(self, predicted: np.ndarray) -> np.ndarray:
        if not np.any(self._rail) or self.config.rail_penalty == 0:
            return np.zeros(predicted.shape[:-1])
        p = predicted[..., self._rail]
        excess = np.maximum(self.valid_low[self._rail] - p, 0.0) + np.maximum(
            p - self.valid_high[self._rail], 0.0
        )
        weighted = np.sum(excess * self.weights[self._rail], axis=-1)
        return self.config.rail_penalty * ((weighted > 0) + weighted)

    def _predict(self, states: np.ndarray, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        nxt, std = self.model.predict_next(states, actions, return_std=True)
        nxt, std = np.asarray(nxt, float), np.asarray(std, float)
        if not np.all(np.isfinite(nxt)):  # a diverging model: keep going, flagged by the cost
            bad = ~np.all(np.isfinite(nxt), axis=-1)
            nxt[bad], std[bad] = states[bad], np.inf
        return nxt, std

    # -- one-step mode -----------------------------------------------------------------------
    def _act_one_step(self, state: np.ndarray, target: np.ndarray) -> np.ndarray:
        cfg = self.config
        opt = self._one_step_optimizer()
        opt.reset()
        opt.seed_population(np.clip(self._last_action, self.action_low, self.action_high))
        starts = np.broadcast_to(state, (cfg.population, self.nx))
        best_prediction = None
        for _ in range(cfg.generations):
            actions = opt.ask()
            predicted, std = self._predict(starts, actions)
            costs = self.stage_cost(predicted, std, target)
            costs = np.where(np.isfinite(costs), costs, np.inf)
            f_before = opt.result.f_best
            opt.tell(actions, costs)
            if opt.result.f_best < f_before:
                best_prediction = predicted[int(np.argmin(costs))]
        result = opt.result
        self.last_cost_ = result.f_best
        self.last_prediction_ = None if best_prediction is None else best_prediction.copy()
        return result.x_best

    def _one_step_optimizer(self) -> GeneticOptimizer:
        if self._opt_one is None:
            cfg = self.config
            self._opt_one = GeneticOptimizer(
                self.action_low,
                self.action_high,
                population=cfg.population,
                elite=cfg.elite,
                mutation_scale=cfg.mutation_scale,
                mutation_rate=1.0,
                mutation_decay=cfg.mutation_decay,
                rng=self._rng,
            )
        return self._opt_one

    # -- horizon mode ------------------------------------------------------------------------
    def _horizon_optimizer(self) -> GeneticOptimizer:
        if self._opt_horizon is None:
            cfg = self.config
            h = cfg.horizon_blocks
            self._opt_horizon = GeneticOptimizer(
                np.broadcast_to(self.action_low, (h, self.nu)),
                np.broadcast_to(self.action_high, (h, self.nu)),
                population=cfg.population,
                elite=cfg.elite,
                mutation_scale=cfg.mutation_scale,
                mutation_rate=0.5,
                rng=self._rng,
            )
        return self._opt_horizon

    def _block_of_step(self) -> np.ndarray:
        """Block index of each predicted control period, (T,): blocks anchored in time."""
        cfg = self.config
        lengths = np.full(cfg.horizon_blocks, cfg.block_steps)
        lengths[0] -= self._phase
        lengths[-1] += self._phase
        return np.repeat(np.arange(cfg.horizon_blocks), lengths)

    def horizon_cost(
        self, state: np.ndarray, plans: np.ndarray, targets: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """Summed cost of action plans (P, H, nu) from ``state`` against targets (T, nx).

        One batched ``predict_next`` call per control period for the whole population.

        Returns:
            ``(costs (P,), predicted states (T, P, nx))``.
        """
        blocks = self._block_of_step()
        n = plans.shape[0]
        states = np.broadcast_to(state, (n, self.nx))
        predicted = np.empty((blocks.size, n, self.nx))
        std = np.empty_like(predicted)
        for k, b in enumerate(blocks):
            states, std[k] = self._predict(states, plans[:, b])
            predicted[k] = states
        costs = self.stage_cost(predicted, std, targets[:, None]) + self._rail_cost(predicted)
        total = costs.sum(axis=0)
        return np.where(np.isfinite(total), total, np.inf), predicted

    def _act_horizon(self, state: np.ndarray, targets: np.ndarray) -> np.ndarray:
        cfg = self.config
        opt = self._horizon_optimizer()
        if self._plan is None:
            # Cold start: constant plans spread over the action range, plus random ones.
            self._phase = 0
            opt.reset(
                mean=np.broadcast_to(self._last_action, (cfg.horizon_blocks, self.nu)), spread=0.5
            )
        else:
            opt.reset(population=self._plan, costs=self._plan_costs)
        best_predicted = None
        for _ in range(cfg.horizon_generations):
            plans = opt.ask()
            costs, predicted = self.horizon_cost(state, plans, targets)
            f_before = opt.result.f_best
            opt.tell(plans, costs)
            if opt.result.f_best < f_before:
                best_predicted = predicted[0, int(np.argmin(costs))]
        result = opt.result
        self.last_cost_ = result.f_best
        self.last_prediction_ = None if best_predicted is None else best_predicted.copy()
        action = result.x_best[0].copy()
        # Warm start of the next step: the last generation, shifted by one control period.
        plans, costs = opt.last_generation
        self._phase += 1
        if self._phase == cfg.block_steps:
            self._phase = 0
            plans = np.concatenate([plans[:, 1:], plans[:, -1:]], axis=1)
        self._plan, self._plan_costs = plans, costs
        return action

    @staticmethod
    def _vector(value: object, n: int, what: str, *, finite: bool = True) -> np.ndarray:
        v = np.asarray(value, dtype=float)
        try:
            v = np.broadcast_to(v, (n,)).copy()
        except ValueError:
            raise ValueError(f"{what} must have shape ({n},), got {v.shape}") from None
        if finite:
            check_finite(v, what)
        return v
