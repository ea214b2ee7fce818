"""GAL-MPC: genetic active-learning model-predictive control (section V-B-2, Fig. 7, eq. 4).

Every control period the controller

1. selects the reference state nearest the current state (task metric, angles wrapped), searching
   only a window ahead of the current reference index, which never decreases
   (:class:`~rompla.control.reference.ReferenceTracker`);
2. runs a few generations of a :class:`~rompla.control.genetic.GeneticOptimizer` against a forward
   model, evaluating the whole population in one rollout (one compiled call for an LWPR model),
   on the cost of eq. 4 (:class:`TrackingCost`);
3. applies the best first action.

The cost (eq. 4, per predicted state ``S`` against its reference ``R``)::

    J = ||R - S||_w  -  K * sigma(S) * D(S + 2 std(S), R)

``||.||_w`` is the task's weighted, angle-wrapped norm (``Task.distance``), ``std`` the model's
per-dimension confidence and ``sigma = ||std||_w``; ``D(x, R) = exp(-1/2 sum_j (x_j - R_j)^2 /
d_j)``, so ``K`` is what one unit of weighted model uncertainty near the reference is worth in
tracking error.  With a mature (or true) model ``std = 0`` and only tracking remains.

Modes (:class:`GALMPCConfig`): ``"one_step"`` (the paper's) searches one action against the
reference a period ahead; ``"horizon"`` searches ``horizon_blocks`` piecewise-constant blocks,
the cost summed along the rollout against the reference ahead (then the goal) plus a penalty
for leaving the valid region, the population carried from step to step; ``"hybrid"`` is
one-step while reference remains.  Only the horizon modes see a fall coming, and hold the goal.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from dataclasses import dataclass, field, fields

import numpy as np

from rompla.control import _cost_kernels
from rompla.control.genetic import GeneticConfig, GeneticOptimizer
from rompla.control.reference import ReferenceTracker
from rompla.control.tracking import GoalRegulator
from rompla.learning.model import ForwardModel, TrueModel, rollout
from rompla.plants.base import Bounds, Plant
from rompla.tasks.task import Task
from rompla.utils import as_rng, check_finite, wrap_angles

__all__ = ["GALMPC", "MODES", "GALMPCConfig", "TrackingCost"]

MODES = ("one_step", "horizon", "hybrid")


@dataclass(frozen=True)
class GALMPCConfig:
    """Hyper-parameters of :class:`GALMPC`.

    Attributes:
        mode: ``"one_step"`` (eq. 4 as in the paper), ``"horizon"`` or ``"hybrid"``.
        one_step_ga: the GA of one-step mode; ``max_generations`` of them run every control
            step (one model call each), the mutation shrinking by ``mutation_decay`` per
            generation for a finer search.
        horizon_ga: the GA of horizon mode; ``max_generations`` of them run every control step
            (each one batched model call per predicted control period), the population carried
            from step to step.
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
            one control period ahead, the index advances at least to it; default the weighted
            norm of ``task.tolerance``.
        finish_in_goal: once the state is in the goal region the reference counts as done (the
            index jumps to its end).
        latency_s: the time one control step may take, s: generations stop when the next
            would not fit by the longest one so far (at least one runs).  None: no limit, so
            the same seed gives the same actions whatever the machine.
        goal_feedback: in horizon mode, once the reference is done (the goal is the target),
            each step's first generation holds one more plan: the LQR feedback to the goal on
            the model's linearisation there, at the steady action the model says holds it
            (:class:`~rompla.control.tracking.GoalRegulator`, over the horizon, computed once
            per episode); the cost decides whether it wins.
        goal_feedback_steady: the feedback plan is offered only in an episode whose model
            says the goal needs a steady action of at least this fraction of the half-range
            (``GoalRegulator.steady_fraction_``: an arm held against gravity, not a pole
            balanced upright); 0: in every episode.
        goal_offset: in horizon mode, once the goal is the target and where the feedback plan
            would be offered (``goal_feedback_steady``, whether or not ``goal_feedback`` is
            on), the plans are predicted with an action offset that explains the model's
            one-step errors there: each error's least-squares action through the goal
            linearisation's ``B_``, added at a ``1 / horizon_steps`` share (an exponential
            average over the horizon), the offset kept within the half-range.  Integral
            action: a model a little wrong about the steady action holds the goal without a
            steady offset.
        goal_hold: in horizon mode, once the goal is the target and the state is inside the
            goal region, where the feedback plan would be offered (``goal_feedback_steady``)
            and the steady action less ``goal_offset``'s estimate needs that much too, the
            action is the LQR feedback's alone (less the offset) and the GA does not run; it
            searches again, from a cold start, once the state leaves the region or the
            offset says the goal needs less.  A search of random action blocks, whose best
            plan differs from step to step, shakes a hold that the feedback keeps still.
    """

    mode: str = "horizon"
    one_step_ga: GeneticConfig = field(
        default_factory=lambda: GeneticConfig(
            mutation_rate=1.0, mutation_decay=0.7, max_generations=10
        )
    )
    horizon_ga: GeneticConfig = field(default_factory=lambda: GeneticConfig(max_generations=1))
    K: float = 0.0
    d: tuple[float, ...] | None = None
    weights: tuple[float, ...] | None = None
    horizon_blocks: int = 10
    block_steps: int = 5
    rail_penalty: float = 10.0
    search_window: float = 0.5
    advance_tolerance: float | None = None
    finish_in_goal: bool = True
    latency_s: float | None = None
    goal_feedback: bool = False
    goal_feedback_steady: float = 0.0
    goal_offset: bool = False
    goal_hold: bool = False

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        for name in ("one_step_ga", "horizon_ga"):
            ga = getattr(self, name)
            if not isinstance(ga, GeneticConfig) or ga.max_generations is None:
                raise ValueError(
                    f"GALMPCConfig.{name} must be a GeneticConfig with max_generations (the "
                    f"generations per control step), got {ga!r}"
                )
        for name in ("horizon_blocks", "block_steps"):
            value = getattr(self, name)
            if int(value) != value or value < 1:
                raise ValueError(f"GALMPCConfig.{name} must be an integer >= 1, got {value!r}")
        for name in ("K", "rail_penalty", "search_window", "goal_feedback_steady"):
            value = getattr(self, name)
            if not (np.isfinite(value) and value >= 0):
                raise ValueError(f"GALMPCConfig.{name} must be finite and >= 0, got {value!r}")
        if self.advance_tolerance is not None and not self.advance_tolerance >= 0:
            raise ValueError(f"advance_tolerance must be >= 0, got {self.advance_tolerance!r}")
        if self.latency_s is not None and not self.latency_s > 0:
            raise ValueError(f"latency_s must be > 0 or None, got {self.latency_s!r}")

    @property
    def horizon_steps(self) -> int:
        """Control periods predicted in horizon mode."""
        return self.horizon_blocks * self.block_steps

    @classmethod
    def from_dict(cls, data: dict) -> GALMPCConfig:
        """Inverse of ``dataclasses.asdict`` (JSON lists back to tuples).

        Raises:
            ValueError: unknown or malformed fields.
        """
        known = {f.name for f in fields(cls)}
        unknown = set(data) - known
        if unknown:
            raise ValueError(f"unknown GALMPCConfig fields {sorted(unknown)}")
        values = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
        for name in ("one_step_ga", "horizon_ga"):
            if name in values:
                values[name] = GeneticConfig(**values[name])
        return cls(**values)


# The latency budget's clock (a test replaces it with one its fake model advances).
_clock = time.perf_counter


class TrackingCost:
    """Eq. 4 along predicted states, plus horizon mode's rail penalty.

    ``J = ||R - S||_w - K * sigma(S) * D(S + 2 std(S), R)`` per predicted state ``S`` against
    its reference ``R`` (see the module docstring).

    Args:
        task: metric and angle dimensions.
        bounds: the valid region the rail penalty applies to.
        weights: metric weights (nx,).
        d: D's covariance diagonal (nx,).
        K: the active-learning weight.
        rail_penalty: see :class:`GALMPCConfig`.
    """

    def __init__(
        self,
        task: Task,
        bounds: Bounds,
        *,
        weights: np.ndarray,
        d: np.ndarray,
        K: float,
        rail_penalty: float,
    ) -> None:
        # Writeable copies: a read-only array is another type to the compiled cost (see
        # GALMPC.population_cost), and a copied controller's arrays are writeable.
        self.task, self.weights, self.d, self.K = task, np.array(weights), np.array(d), K
        self.rail_penalty = rail_penalty
        self.state_low, self.state_high = np.array(bounds.state_low), np.array(bounds.state_high)
        self._periodic = np.array(task.periodic, bool)
        # The rail is checked on non-periodic, bounded dimensions only.
        self._rail = ~self._periodic & (np.isfinite(self.state_low) | np.isfinite(self.state_high))

    def stage(self, predicted: np.ndarray, std: np.ndarray, reference: np.ndarray) -> np.ndarray:
        """Eq. 4 for predicted states (..., nx) with confidence std (..., nx); shape (...,)."""
        cost = np.linalg.norm(self.task.difference(predicted, reference) * self.weights, axis=-1)
        if self.K > 0:
            sigma = np.linalg.norm(std * self.weights, axis=-1)
            shifted = self.task.difference(predicted + 2.0 * std, reference)
            density = np.exp(-0.5 * np.sum(shifted**2 / self.d, axis=-1))
            cost = cost - self.K * sigma * density
        return cost

    def rail(self, predicted: np.ndarray) -> np.ndarray:
        """The penalty of predicted states (..., nx) outside the valid region; shape (...,)."""
        if not np.any(self._rail) or self.rail_penalty == 0:
            return np.zeros(predicted.shape[:-1])
        p = predicted[..., self._rail]
        excess = np.maximum(self.state_low[self._rail] - p, 0.0) + np.maximum(
            p - self.state_high[self._rail], 0.0
        )
        weighted = np.sum(excess * self.weights[self._rail], axis=-1)
        return self.rail_penalty * ((weighted > 0) + weighted)

    def compiled(self, *, rail: bool) -> tuple:
        """The cost as :mod:`rompla.control._cost_kernels` takes it (with the rail penalty or
        without)."""
        return (
            self.weights, self.d, float(self.K), self._periodic, self._rail,
            self.state_low, self.state_high, float(self.rail_penalty) if rail else 0.0,
        )  # fmt: skip


class GALMPC:
    """Genetic active-learning MPC tracking a state reference with a forward model.

    Args:
        model: the forward model (``predict_next(states, actions, return_std=True)``).
        task: the task (metric, goal region, angle dimensions).
        reference_times: shape (K+1,), strictly increasing, s (e.g. ``dt * arange(K+1)``).
        reference_states: shape (K+1, nx), e.g. the smoothed phase-1 trajectory.
        bounds: the action bounds (``action_low < action_high``) and the valid region.
        config: hyper-parameters.
        rng: seed or generator of the GA; the controller is deterministic for a seed.

    Attributes:
        reference: the :class:`ReferenceTracker` (``index``, ``point``: the selected one).
        rng: the GA's generator (its state continues a checkpointed controller).
        cost: the :class:`TrackingCost`.
        target_state: the state the first predicted step is compared with, (nx,).
        last_cost: the best cost found in the last :meth:`act`.
        last_mode: ``"one_step"`` or ``"horizon"``, the mode the last :meth:`act` ran.
        last_prediction: predicted next state under the chosen action, (nx,).
        last_plan: in horizon mode, the best plan's action for each predicted period, (T, nu).
        offset: (nu,) the action offset ``config.goal_offset`` has estimated this episode
            (zeros before it acts).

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
        bounds: Bounds,
        config: GALMPCConfig | None = None,
        rng: np.random.Generator | int | None = None,
    ) -> None:
        self.model, self.task = model, task
        self.config = cfg = GALMPCConfig() if config is None else config
        nx, nu = int(model.state_dim), int(model.action_dim)
        if task.state_dim != nx:
            raise ValueError(f"task has {task.state_dim} state dimensions, the model {nx}")
        self.nx, self.nu, self.dt = nx, nu, float(model.dt)
        self.bounds = bounds.check(nx, nu)
        if not np.all(bounds.action_low < bounds.action_high):
            raise ValueError("action_low must be below action_high")
        weights = task.weights if cfg.weights is None else _vector(cfg.weights, nx, "weights")
        d = (2.0 * task.tolerance) ** 2 if cfg.d is None else _vector(cfg.d, nx, "d")
        if np.any(weights < 0) or np.any(d <= 0):
            raise ValueError("config.weights must be >= 0 and config.d > 0")
        advance = cfg.advance_tolerance
        if advance is None:
            advance = float(np.linalg.norm(task.weights * task.tolerance))
        self._tracking = {
            "dt": self.dt,
            "horizon_steps": cfg.horizon_steps,
            "weights": weights,
            "search_window": cfg.search_window,
            "advance_tolerance": float(advance),
            "finish_in_goal": cfg.finish_in_goal,
        }
        self.reference = ReferenceTracker(task, reference_times, reference_states, **self._tracking)
        self.cost = TrackingCost(
            task, bounds, weights=weights, d=d, K=cfg.K, rail_penalty=cfg.rail_penalty
        )
        self.rng = as_rng(rng)
        GALMPC.reset(self)  # a subclass's reset may need what its constructor sets up next

    @classmethod
    def for_plant(
        cls,
        model: ForwardModel | None,
        plant: Plant,
        task: Task,
        reference_times: np.ndarray | None = None,
        reference_states: np.ndarray | None = None,
        *,
        config: GALMPCConfig | None = None,
        rng: np.random.Generator | int | None = None,
        **options: object,
    ) -> GALMPC:
        """A controller with the plant's bounds.

        ``model=None`` plans with the plant's own noise-free dynamics
        (:meth:`TrueModel.of_plant`); no reference means "go for the goal" (a one-point
        reference at the goal).  ``options`` are the class's further keyword options (a
        :class:`~rompla.control.controller.Controller`'s ``replan`` and ``library``).
        """
        if model is None:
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
            bounds=Bounds.of(plant),
            config=config,
            rng=rng,
            **options,
        )

    @property
    def reference_times(self) -> np.ndarray:
        return self.reference.times

    @property
    def reference_states(self) -> np.ndarray:
        return self.reference.states

    def track(self, times: np.ndarray, states: np.ndarray, *, index: int = 0) -> GALMPC:
        """Track another reference (times (K+1,), states (K+1, nx)) from its point ``index``;
        warm starts are forgotten, as at a :meth:`reset`.

        Raises:
            ValueError: as for the constructor's reference, or an index outside it.
        """
        tracker = ReferenceTracker(self.task, times, states, **self._tracking)
        self._forget()
        tracker.reset(index=index)
        self.reference = tracker
        self.target_state = tracker.point.copy()
        return self

    # -- episode state ---------------------------------------------------------------------------
    def reset(self, state: np.ndarray | None = None) -> GALMPC:
        """Start of an episode: reference index back to 0, warm starts forgotten.

        ``state``, the episode's first state, is not needed here (a re-planning
        :class:`~rompla.control.controller.Controller` chooses its reference by it).
        """
        self.reference.reset()
        self.target_state = self.reference.states[0].copy()
        self._forget()
        return self

    def _forget(self) -> None:
        """Forget what the last steps knew: warm starts, the last action and the budget counts."""
        self.last_cost = np.nan
        self.last_mode: str | None = None
        self.last_prediction: np.ndarray | None = None
        self.last_plan: np.ndarray | None = None  # horizon mode: the best plan's actions (T, nu)
        self._last_action = 0.5 * (self.bounds.action_low + self.bounds.action_high)
        self._plan: np.ndarray | None = None  # horizon population (P, H, nu)
        self._plan_costs: np.ndarray | None = None
        self._phase = 0  # control periods already spent in the first (time-anchored) block
        # goal_feedback's law, once per episode (False: the model could not give one)
        self._regulator: GoalRegulator | bool | None = None
        # goal_offset's estimate, and the state the model expected after the last action
        self.offset = np.zeros(self.nu)
        self._offset_prediction: np.ndarray | None = None
        # Fresh optimizers too: an episode then depends only on the generator's state, so a
        # controller saved or checkpointed between episodes continues identically.
        self._opt_one: GeneticOptimizer | None = None
        self._opt_horizon: GeneticOptimizer | None = None
        # What the latency budget did this episode (see GALMPCConfig.latency_s).
        self.last_generations = 0
        self.budget_cuts = 0  # steps whose generations the budget cut short
        self.late_steps = 0  # steps whose generations took longer than the budget

    def _generations(self, ga: GeneticConfig) -> Iterator[int]:
        """The generations of one control step: ``ga.max_generations`` of them, fewer when the
        next would overrun ``config.latency_s`` (anytime: the best so far is acted on)."""
        budget = self.config.latency_s
        start = _clock()
        longest = 0.0
        ran = 0
        for g in range(ga.max_generations):
            if budget is not None and g and _clock() - start + longest > budget:
                self.budget_cuts += 1
                break
            t = _clock()
            yield g
            longest = max(longest, _clock() - t)
            ran += 1
        self.last_generations = ran
        if budget is not None and _clock() - start > budget:
            self.late_steps += 1

    def act(self, state: np.ndarray) -> np.ndarray:
        """The action (nu,) for ``state`` (nx,)."""
        s = np.asarray(state, dtype=float)
        if s.shape != (self.nx,):
            raise ValueError(f"state must have shape ({self.nx},), got {s.shape}")
        check_finite(s, "state")
        index = self.reference.select(s)
        targets = self.reference.targets(index)
        mode = self.config.mode
        if mode == "hybrid":
            mode = "horizon" if index == self.reference.last else "one_step"
        if mode == "one_step":
            action = self._act_one_step(s, targets[0])
            self._plan = self.last_plan = None  # a later horizon phase starts fresh
        else:
            action = self._act_horizon(s, targets)
        self.last_mode = mode
        self.target_state = targets[0].copy()
        self._last_action = action
        return action.copy()

    def _optimizer(self, ga: GeneticConfig, shape: tuple[int, ...]) -> GeneticOptimizer:
        low = np.broadcast_to(self.bounds.action_low, shape)
        high = np.broadcast_to(self.bounds.action_high, shape)
        return GeneticOptimizer(low, high, config=ga, rng=self.rng)

    # -- one-step mode -----------------------------------------------------------------------
    def _act_one_step(self, state: np.ndarray, target: np.ndarray) -> np.ndarray:
        ga = self.config.one_step_ga
        if self._opt_one is None:
            self._opt_one = self._optimizer(ga, (self.nu,))
        opt = self._opt_one
        opt.reset(candidates=self._last_action[None])
        best_prediction = None
        for _ in self._generations(ga):
            actions = opt.ask()
            costs, predicted = self.population_cost(
                state, actions[:, None], target[None], rail=False
            )
            f_before = opt.result.f_best
            opt.tell(actions, costs)
            if opt.result.f_best < f_before:
                best_prediction = predicted[int(np.argmin(costs))]
        result = opt.result
        self.last_cost = result.f_best
        self.last_prediction = None if best_prediction is None else best_prediction.copy()
        return result.x_best

    # -- horizon mode ------------------------------------------------------------------------
    def _block_of_step(self) -> np.ndarray:
        """Block index of each predicted control period, (T,): blocks anchored in time."""
        cfg = self.config
        lengths = np.full(cfg.horizon_blocks, cfg.block_steps)
        lengths[0] -= self._phase
        lengths[-1] += self._phase
        return np.repeat(np.arange(cfg.horizon_blocks), lengths)

    def population_cost(
        self, state: np.ndarray, plans: np.ndarray, targets: np.ndarray, *, rail: bool = True
    ) -> tuple[np.ndarray, np.ndarray]:
        """Summed cost (eq. 4, plus the rail penalty if ``rail``) of action plans (P, H, nu)
        from ``state`` (nx,) against targets (T, nx), period ``t`` applying the block the
        horizon's time-anchored blocks give it (the one block if H = 1).

        For a model with a compiled form (:meth:`LWPRModel.compiled`) the whole population's
        rollout and cost are one compiled call; any other model is rolled out
        (:func:`~rompla.learning.model.rollout`) and costed by :attr:`cost`.  A plan the model
        cannot predict (NaN) costs inf.

        Returns:
            ``(costs (P,), each plan's first predicted state (P, nx))``.
        """
        blocks = self._block_of_step() if plans.shape[1] > 1 else np.zeros(len(targets), int)
        compiled = getattr(self.model, "compiled", None)
        view = None if compiled is None else compiled(local=True)
        if view is not None:
            costs = np.empty(plans.shape[0])
            first = np.empty((plans.shape[0], self.nx))
            kernel = (
                _cost_kernels.population_costs_std
                if self.cost.K > 0
                else _cost_kernels.population_costs
            )
            # Writeable C arrays always: a read-only array is another type to numba, whose
            # variant of the kernel would be compiled (and loaded) apart.
            state, plans, targets = (np.require(a, float, "CW") for a in (state, plans, targets))
            kernel(state, plans, blocks, targets, view, self.cost.compiled(rail=rail), costs, first)
            return costs, first
        starts = np.broadcast_to(state, (plans.shape[0], self.nx))
        predicted, std = rollout(
            self.model, starts, np.moveaxis(plans[:, blocks], 1, 0), return_std=True
        )
        costs = self.cost.stage(predicted, std, targets[:, None])
        if rail:
            costs = costs + self.cost.rail(predicted)
        total = costs.sum(axis=0)
        return np.where(np.isfinite(total), total, np.inf), predicted[0]

    def _act_horizon(self, state: np.ndarray, targets: np.ndarray) -> np.ndarray:
        cfg, ga = self.config, self.config.horizon_ga
        if self._opt_horizon is None:
            self._opt_horizon = self._optimizer(ga, (cfg.horizon_blocks, self.nu))
        opt = self._opt_horizon
        if self._plan is None:
            # Cold start: constant plans spread over the action range, plus random ones.
            self._phase = 0
            opt.reset(
                mean=np.broadcast_to(self._last_action, (cfg.horizon_blocks, self.nu)), spread=0.5
            )
        else:
            opt.reset(candidates=self._plan, costs=self._plan_costs)
        at_goal = self.reference.index == self.reference.last
        offset = self._goal_offset(state) if cfg.goal_offset and at_goal else None
        if cfg.goal_hold and at_goal and self.task.is_goal(state):
            held = self._hold(state, offset)
            if held is not None:
                return held
        best_predicted = None
        for g in self._generations(ga):
            plans = opt.ask()
            if g == 0 and cfg.goal_feedback and at_goal:
                feedback = self._goal_feedback_plan(state)
                if feedback is not None:
                    if offset is not None:
                        low, high = self.bounds.action_low, self.bounds.action_high
                        feedback = np.clip(feedback - offset, low, high)
                    plans[-1] = feedback  # the last is never an elite
            inputs = plans if offset is None else plans + offset
            costs, predicted = self.population_cost(state, inputs, targets)
            f_before = opt.result.f_best
            opt.tell(plans, costs)
            if opt.result.f_best < f_before:
                best_predicted = predicted[int(np.argmin(costs))]
        result = opt.result
        self.last_cost = result.f_best
        self.last_prediction = None if best_predicted is None else best_predicted.copy()
        self.last_plan = result.x_best[self._block_of_step()]
        action = result.x_best[0].copy()
        self._offset_prediction = None
        if offset is not None:
            inputs = (action + offset)[None]
            self._offset_prediction = self.model.predict_next(state[None], inputs)[0]
        # Warm start of the next step: the last generation, shifted by one control period.
        plans, costs = opt.last_generation
        self._phase += 1
        if self._phase == cfg.block_steps:
            self._phase = 0
            plans = np.concatenate([plans[:, 1:], plans[:, -1:]], axis=1)
        self._plan, self._plan_costs = plans, costs
        return action

    def _hold(self, state: np.ndarray, offset: np.ndarray | None) -> np.ndarray | None:
        """``config.goal_hold``'s action (nu,) at ``state``: the steady regulator's, less the
        ``offset``; None where the goal needs no steady action, as the model says or as the
        offset corrects it.  The GA's population is dropped, so that the search resumes from
        a cold start."""
        regulator = self._steady_regulator()
        if regulator is None:
            return None
        shift = np.zeros(self.nu) if offset is None else offset
        # the plant's steady action, as the offset corrects the model's
        steady = regulator.fraction(regulator.action_star_ - shift)
        if steady < self.config.goal_feedback_steady:
            return None
        low, high = self.bounds.action_low, self.bounds.action_high
        plan = np.clip(regulator.plan(state, self.config.horizon_steps) - shift, low, high)
        action = plan[0].copy()
        predicted = self.model.predict_next(state[None], (action + shift)[None])[0]
        self.last_cost, self.last_plan, self.last_prediction = np.nan, plan, predicted
        self._offset_prediction = None if offset is None else predicted
        self._plan, self.last_generations = None, 0
        return action

    def goal_regulator(self) -> GoalRegulator | None:
        """The LQR feedback to the goal on the model's linearisation there
        (:class:`~rompla.control.tracking.GoalRegulator`, over the horizon, in the cost's
        metric), computed once per episode; None where the model cannot say (its prediction
        at the goal not finite)."""
        if self._regulator is None:
            try:
                self._regulator = GoalRegulator(
                    self.model,
                    self.task.goal,
                    weights=self.cost.weights,
                    action_low=self.bounds.action_low,
                    action_high=self.bounds.action_high,
                    periods=self.config.horizon_steps,
                )
            except ValueError:
                self._regulator = False
        return self._regulator or None

    def _steady_regulator(self) -> GoalRegulator | None:
        """The :meth:`goal_regulator` where the model says the goal needs a steady action of at
        least ``config.goal_feedback_steady``, else None."""
        regulator = self.goal_regulator()
        if regulator is None or regulator.steady_fraction_ < self.config.goal_feedback_steady:
            return None
        return regulator

    def _goal_offset(self, state: np.ndarray) -> np.ndarray | None:
        """``config.goal_offset``'s estimate (nu,), updated by the error of the model's last
        prediction at ``state``; None where the goal needs no steady action."""
        regulator = self._steady_regulator()
        if regulator is None:
            return None
        if self._offset_prediction is not None:
            w = self.cost.weights
            error = wrap_angles(state - self._offset_prediction, regulator.periodic) * w
            step = np.linalg.lstsq(w[:, None] * regulator.B_, error, rcond=None)[0]
            half = 0.5 * (self.bounds.action_high - self.bounds.action_low)
            self.offset = np.clip(self.offset + step / self.config.horizon_steps, -half, half)
        return self.offset

    def _goal_feedback_plan(self, state: np.ndarray) -> np.ndarray | None:
        """The goal regulator's plan as blocks (H, nu): its action now for the first block
        (the action applied if it wins), the mean of its later actions for the others.  None
        when the model cannot say (no :meth:`goal_regulator`) or says the goal needs less
        steady action than ``config.goal_feedback_steady``: the search goes on alone this
        episode."""
        regulator = self._steady_regulator()
        if regulator is None:
            return None
        steps = self.config.horizon_steps
        actions = regulator.plan(state, steps)
        blocks = self._block_of_step()
        plan = np.stack(
            [actions[blocks == b].mean(axis=0) for b in range(self.config.horizon_blocks)]
        )
        plan[0] = actions[0]
        return plan


def _vector(value: object, n: int, what: str) -> np.ndarray:
    v = np.asarray(value, dtype=float)
    try:
        v = np.broadcast_to(v, (n,)).copy()
    except ValueError:
        raise ValueError(f"config.{what} must have shape ({n},), got {v.shape}") from None
    check_finite(v, f"config.{what}")
    return v
