"""KiPLA, phase 1 of RoMPLA: plan with the learned model, execute the plan, learn, repeat.

Each iteration plans from the task's start with the current (at first untrained) forward model,
executes the plan on the plant until it ends or the plant leaves its valid region, adds every
valid transition to the model and records what happened.  The paper executes the plan's actions
open loop; :attr:`KiPLAConfig.execution` ``"feedback"`` adds a time-varying LQR around the plan
from the same model's linearisation, so that a system which amplifies small errors (a double
pendulum) can still follow a plan its model got nearly right.  Learning is finished when the
plan reaches the goal in the model, the execution ends in the goal region too, and the executed
trajectory matches the planned one.  Exploration is not explicit: it is what executing an
immature model's plans does (paper, section V-A).

An execution that matches its plan but ends just outside the goal region (the plan ends on the
region's edge, and a matched execution may be off by the match tolerance) can be *finished*
(:attr:`KiPLAConfig.finishes`): the model, taught the run, plans again from where the plant
stands, and the plant goes on from there.  Plan and execution are then the two joined:
one continuous run from the start, executed as planned, which must match and reach the goal as
any other.  A whole iteration from the start would cost the swing-up again.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from rompla.control.tracking import PlanTracker, TrackingConfig
from rompla.learning.data import TransitionBuffer, learn_from_run
from rompla.learning.model import ForwardModel, LWPRModel, fast_predictions, model_size
from rompla.persistence import load_checkpoint, save_checkpoint
from rompla.planning.blind_rrt import BlindRRT, BlindRRTConfig, PlanResult
from rompla.plants.base import Plant
from rompla.tasks.task import Task
from rompla.utils import as_rng

__all__ = [
    "Execution",
    "IterationRecord",
    "KiPLA",
    "KiPLAConfig",
    "TransitionBuffer",
    "execute_open_loop",
    "execute_tracked",
    "learn_from_run",
]


PLAN_SELECTIONS = ("shortest", "confident")
EXECUTIONS = ("open_loop", "feedback")


@dataclass(frozen=True)
class KiPLAConfig:
    """Options of the KiPLA loop.

    Attributes:
        max_iterations: give up after this many plan-execute-learn cycles.
        match_tolerance: the largest task-metric distance between a planned and an executed
            state, along the whole run, for the execution to "match" the plan.
        replay_passes: extra passes of the model over all stored transitions per iteration
            (0 is the paper's purely online learning).
        plan_goal_scale: the planner aims at the goal region shrunk by this factor (1 = the
            task's own); a margin lets a plan whose model is a little off still land the
            execution inside the task's region.
        plans_per_iteration: independent Blind-RRT trees grown per iteration; of the plans that
            reach the goal the one ``plan_selection`` prefers is executed (if none does, the one
            ending nearest the goal).  Blind-RRT stops at its first goal branch, so one tree
            gives whatever swing-up it happened on.
        plan_selection: ``"shortest"``, the plan of fewest steps; or ``"confident"``, the plan
            along which the model's confidence widths, in the task metric, sum to the least:
            short, and through where the model has data, so the likeliest to execute as
            planned.
        finishes: plans from where a matched execution ended outside the goal region, each
            executed on from there, tried before the next iteration (0: the paper's loop; see
            the module docstring).
        execution: how a plan is executed: ``"open_loop"``, its actions as planned (the
            paper's); or ``"feedback"``, with a time-varying LQR around it from the model's
            linearisation (:class:`~rompla.control.tracking.PlanTracker`), which keeps a
            system that amplifies small errors near its plan.
        tracking: the feedback's options.
        stop_diverged: an execution stops once a state is farther from its planned one than
            this many match tolerances (None: it runs to the plan's end, as the paper's).
            At 1 it stops once it can no longer match; what it ran still teaches the model.
        planner: Blind-RRT options.
    """

    max_iterations: int = 100
    match_tolerance: float = 0.15
    replay_passes: int = 0
    plan_goal_scale: float = 1.0
    plans_per_iteration: int = 1
    plan_selection: str = "shortest"
    finishes: int = 0
    execution: str = "open_loop"
    tracking: TrackingConfig = field(default_factory=TrackingConfig)
    stop_diverged: float | None = None
    planner: BlindRRTConfig = field(default_factory=BlindRRTConfig)

    def __post_init__(self) -> None:
        if self.max_iterations < 1:
            raise ValueError(f"max_iterations must be >= 1, got {self.max_iterations}")
        if not self.match_tolerance > 0:
            raise ValueError(f"match_tolerance must be > 0, got {self.match_tolerance}")
        if self.replay_passes < 0:
            raise ValueError(f"replay_passes must be >= 0, got {self.replay_passes}")
        if self.plans_per_iteration < 1:
            raise ValueError(f"plans_per_iteration must be >= 1, got {self.plans_per_iteration}")
        if int(self.finishes) != self.finishes or self.finishes < 0:
            raise ValueError(f"finishes must be an integer >= 0, got {self.finishes!r}")
        if self.plan_selection not in PLAN_SELECTIONS:
            raise ValueError(
                f"plan_selection must be one of {PLAN_SELECTIONS}, got {self.plan_selection!r}"
            )
        if self.execution not in EXECUTIONS:
            raise ValueError(f"execution must be one of {EXECUTIONS}, got {self.execution!r}")
        if self.stop_diverged is not None and not self.stop_diverged >= 1:
            raise ValueError(f"stop_diverged must be >= 1 or None, got {self.stop_diverged!r}")
        if not 0 < self.plan_goal_scale <= 1:
            raise ValueError(f"plan_goal_scale must be in (0, 1], got {self.plan_goal_scale}")


@dataclass
class Execution:
    """An open-loop run on the plant: states (T+1, nx), actions (T, nu), all states valid but
    perhaps the last (``valid`` is False when the run ended by leaving the valid region)."""

    states: np.ndarray
    actions: np.ndarray
    valid: bool

    @property
    def n_steps(self) -> int:
        return len(self.actions)


StopRule = Callable[[int, np.ndarray], bool]


def execute_open_loop(
    plant: Plant,
    start: np.ndarray,
    actions: np.ndarray,
    *,
    reset: bool = True,
    stop: StopRule | None = None,
) -> Execution:
    """Apply ``actions`` (T, nu) from ``start`` until they end, the plant becomes invalid, it
    ends the run by itself (``plant.ended``, e.g. an environment terminated at its goal) or
    ``stop(t, state)`` is true of the state after ``t + 1`` actions.

    With ``reset=False`` the plant goes on from where it stands, ``start`` being the state it
    last reported."""
    actions = np.asarray(actions)
    return _execute(plant, start, len(actions), lambda t, _: actions[t], reset=reset, stop=stop)


def execute_tracked(
    plant: Plant,
    start: np.ndarray,
    tracker: PlanTracker,
    *,
    reset: bool = True,
    stop: StopRule | None = None,
) -> Execution:
    """Run ``tracker``'s feedback around its plan from ``start``, ending as
    :func:`execute_open_loop` does; the execution holds the actions applied."""
    return _execute(plant, start, len(tracker), tracker.action, reset=reset, stop=stop)


def _execute(
    plant: Plant,
    start: np.ndarray,
    steps: int,
    policy: Callable[[int, np.ndarray], np.ndarray],
    *,
    reset: bool,
    stop: StopRule | None,
) -> Execution:
    states = [plant.reset(start) if reset else np.asarray(start, dtype=float)]
    actions: list[np.ndarray] = []
    valid = True
    for t in range(steps):
        actions.append(np.asarray(policy(t, states[-1]), dtype=float))
        state, valid = plant.step(actions[-1])
        states.append(state)
        if not valid or getattr(plant, "ended", False):
            break
        if stop is not None and stop(t, state):
            break
    actions_array = np.array(actions).reshape(len(actions), plant.action_dim)
    return Execution(np.array(states), actions_array, valid)


@dataclass
class IterationRecord:
    """What one KiPLA iteration did; all times in seconds."""

    iteration: int
    success: bool
    plan_reached_goal: bool
    executed_in_goal: bool
    explored_randomly: bool
    final_error: float  # task distance of the executed final state to the goal
    divergence: float  # largest task distance between planned and executed states
    plan_steps: int
    executed_steps: int
    execution_valid: bool
    real_interaction_s: float  # cumulative, all iterations so far
    planning_s: float
    learning_s: float
    tree_nodes: int
    model_rfs: int
    finishes: int = 0  # plans executed on from where a matched execution ended (see finishes)


IterationCallback = Callable[["KiPLA", IterationRecord, PlanResult, Execution], None]


class KiPLA:
    """The kinodynamic planning and model learning loop.

    Args:
        plant: the real system; only ``reset`` and ``step`` are used.
        task: start, goal and metric.
        model: the forward model to plan with and to teach (e.g. an untrained
            :class:`~rompla.learning.model.LWPRModel`).
        config: loop and planner options.
        rng: seed or generator; planning and exploration draw from it.
        callback: called after every iteration with ``(kipla, record, plan, execution)``.
        checkpoint_dir: where to save the model, the data and the RNG after every iteration, so
            that :meth:`resume` continues an interrupted run.
    """

    def __init__(
        self,
        plant: Plant,
        task: Task,
        model: ForwardModel,
        *,
        config: KiPLAConfig | None = None,
        rng: np.random.Generator | int | None = None,
        callback: IterationCallback | None = None,
        checkpoint_dir: str | os.PathLike | None = None,
    ) -> None:
        if model.state_dim != plant.state_dim or model.action_dim != plant.action_dim:
            raise ValueError(
                f"model is for {model.state_dim} states/{model.action_dim} actions, the plant has "
                f"{plant.state_dim}/{plant.action_dim}"
            )
        self.plant = plant
        self.task = task
        self.model = model
        self.config = config or KiPLAConfig()
        self.rng = as_rng(rng)
        self.callback = callback
        self.checkpoint_dir = None if checkpoint_dir is None else Path(checkpoint_dir)
        self.plan_task = replace(task, tolerance=task.tolerance * self.config.plan_goal_scale)
        self.data = TransitionBuffer.empty(plant.state_dim, plant.action_dim)
        self.history: list[IterationRecord] = []
        self.last_plan: PlanResult | None = None
        self.last_execution: Execution | None = None

    # -- the loop ---------------------------------------------------------------------------
    @property
    def solved(self) -> bool:
        return bool(self.history) and self.history[-1].success

    @property
    def real_interaction_s(self) -> float:
        return self.history[-1].real_interaction_s if self.history else 0.0

    def run(self) -> list[IterationRecord]:
        """Iterate until solved or ``config.max_iterations`` iterations have been made."""
        while not self.solved and len(self.history) < self.config.max_iterations:
            self.iteration()
        return self.history

    def iteration(self) -> IterationRecord:
        """One plan → execute → learn cycle; checkpoints afterwards when asked to."""
        start_plan = time.perf_counter()
        plan = self._plan()
        planning_s = time.perf_counter() - start_plan

        explored = plan.actions.shape[0] == 0
        # An untrained model predicts no motion, so its tree never leaves the start: then the
        # run is random pushes held like the planner's, which is what teaches the model first.
        if explored:
            execution = execute_open_loop(self.plant, self.task.start, self._random_actions())
        else:
            execution = self._execute(plan, self.task.start)

        start_learn = time.perf_counter()
        self._learn(execution)
        learning_s = time.perf_counter() - start_learn
        finishes = 0
        while finishes < self.config.finishes and self._finishable(plan, execution):
            start_plan = time.perf_counter()
            more = self._plan(execution.states[-1])
            planning_s += time.perf_counter() - start_plan
            if not more.reached_goal:
                break
            rest = self._execute(more, execution.states[-1], reset=False)
            start_learn = time.perf_counter()
            self._learn(rest)
            learning_s += time.perf_counter() - start_learn
            plan, execution = _joined(plan, more), _joined_execution(execution, rest)
            finishes += 1

        record = self._record(plan, execution, explored, planning_s, learning_s, finishes)
        self.history.append(record)
        self.last_plan, self.last_execution = plan, execution
        if self.checkpoint_dir is not None:
            self.save_checkpoint(self.checkpoint_dir)
        if self.callback is not None:
            self.callback(self, record, plan, execution)
        return record

    def _plan(self, start: np.ndarray | None = None) -> PlanResult:
        # LWPR's local-linear form: equal to its own prediction up to rounding, and the trees
        # grow twice as fast, planning being most of phase 1's wall clock.
        planner = BlindRRT.for_plant(
            fast_predictions(self.model),
            self.plant,
            self.plan_task,
            config=self.config.planner,
            rng=self.rng,
        )
        start = self.task.start if start is None else start
        plans = [planner.plan(start) for _ in range(self.config.plans_per_iteration)]
        return min(plans, key=self._plan_rank)

    def _execute(self, plan: PlanResult, start: np.ndarray, *, reset: bool = True) -> Execution:
        stop = self._stop_rule(plan)
        if self.config.execution == "open_loop":
            return execute_open_loop(self.plant, start, plan.actions, reset=reset, stop=stop)
        tracker = PlanTracker(
            fast_predictions(self.model),
            plan.states,
            plan.actions,
            weights=self.task.weights,
            action_low=self.plant.action_low,
            action_high=self.plant.action_high,
            config=self.config.tracking,
        )
        return execute_tracked(self.plant, start, tracker, reset=reset, stop=stop)

    def _stop_rule(self, plan: PlanResult) -> StopRule | None:
        """``config.stop_diverged`` as a test of the state after ``t + 1`` of ``plan``'s
        actions."""
        if self.config.stop_diverged is None:
            return None
        bound = self.config.stop_diverged * self.config.match_tolerance

        def diverged(t: int, state: np.ndarray) -> bool:
            return bool(self.task.distance(state, plan.states[t + 1]) > bound)

        return diverged

    def _finishable(self, plan: PlanResult, execution: Execution) -> bool:
        """Whether ``execution`` matched ``plan`` to the goal but ended outside the region,
        in a state the plant may go on from."""
        end = execution.states[-1]
        if not (plan.reached_goal and execution.valid) or self.task.is_goal(end):
            return False
        if getattr(self.plant, "ended", False):
            return False
        return self._divergence(plan, execution) <= self.config.match_tolerance

    def _divergence(self, plan: PlanResult, execution: Execution) -> float:
        """The largest task distance between planned and executed states; inf for a run that
        ended early within the match tolerance (it left the valid region, or the plant ended
        it), which cannot match its plan either."""
        k = len(execution.states)
        largest = float(np.max(self.task.distance(execution.states, plan.states[:k])))
        if k < len(plan.states) and largest <= self.config.match_tolerance:
            return float("inf")
        return largest

    def _plan_rank(self, plan: PlanResult) -> tuple[int, float, float]:
        """Sort key of plans: those reaching the goal first, in ``config.plan_selection``'s
        order; the others by how near the goal they end."""
        if not plan.reached_goal:
            return (1, plan.final_distance, 0.0)
        if self.config.plan_selection == "shortest" or plan.actions.shape[0] == 0:
            return (0, plan.duration_s, 0.0)
        _, std = self.model.predict_next(plan.states[:-1], plan.actions, return_std=True)
        doubt = float(np.sum(np.linalg.norm(std * self.task.weights, axis=1)))
        return (0, doubt, plan.duration_s)

    def _random_actions(self) -> np.ndarray:
        hold = max(self.config.planner.holds)
        blocks = max(1, round(self.task.horizon / self.plant.dt / hold))
        pushes = self.rng.uniform(
            self.plant.action_low, self.plant.action_high, (blocks, self.plant.action_dim)
        )
        return np.repeat(pushes, hold, axis=0)

    def _learn(self, execution: Execution) -> None:
        learn_from_run(
            self.model,
            self.data,
            execution.states,
            execution.actions,
            valid=execution.valid,
            replay_passes=self.config.replay_passes,
            rng=self.rng,
        )

    def _record(
        self,
        plan: PlanResult,
        execution: Execution,
        explored: bool,
        planning_s: float,
        learning_s: float,
        finishes: int,
    ) -> IterationRecord:
        final = execution.states[-1]
        divergence = float("inf") if explored else self._divergence(plan, execution)
        in_goal = bool(self.task.is_goal(final))
        matched = divergence <= self.config.match_tolerance
        return IterationRecord(
            iteration=len(self.history) + 1,
            success=bool(plan.reached_goal and in_goal and matched and execution.valid),
            plan_reached_goal=bool(plan.reached_goal),
            executed_in_goal=in_goal,
            explored_randomly=explored,
            final_error=float(self.task.distance(final)),
            divergence=divergence,
            plan_steps=int(plan.actions.shape[0]),
            executed_steps=execution.n_steps,
            execution_valid=execution.valid,
            real_interaction_s=self.real_interaction_s + execution.n_steps * self.plant.dt,
            planning_s=planning_s,
            learning_s=learning_s,
            tree_nodes=int(plan.n_nodes),
            model_rfs=model_size(self.model),
            finishes=finishes,
        )

    # -- results ----------------------------------------------------------------------------
    def summary(self) -> dict:
        """A JSON-ready summary: success, iterations, interaction and compute time, per-iteration
        records (``inf`` divergences are written as null)."""
        return {
            "task": self.task.name,
            "success": self.solved,
            "iterations": len(self.history),
            "real_interaction_s": self.real_interaction_s,
            "wall_s": sum(r.planning_s + r.learning_s for r in self.history),
            "planning_s_per_iteration": float(np.mean([r.planning_s for r in self.history]))
            if self.history
            else 0.0,
            "model_rfs": model_size(self.model),
            "transitions": len(self.data),
            "per_iteration": [_json_record(r) for r in self.history],
        }

    # -- checkpoints --------------------------------------------------------------------------
    def save_checkpoint(self, directory: str | os.PathLike) -> None:
        """Save model, data, history, RNG and the last execution (phase 2 starts from it) after
        the last completed iteration."""
        arrays = self.data.arrays()
        payload: dict = {"history": [asdict(r) for r in self.history]}
        if self.last_execution is not None:
            arrays |= {
                "last_states": self.last_execution.states,
                "last_actions": self.last_execution.actions,
            }
            payload["last_valid"] = self.last_execution.valid
        save_checkpoint(
            directory,
            kind="kipla",
            task=self.task.name,
            step=len(self.history),
            model=self.model,
            arrays=arrays,
            rng=self.rng,
            payload=payload,
        )

    @classmethod
    def resume(
        cls,
        directory: str | os.PathLike,
        plant: Plant,
        task: Task,
        model: ForwardModel,
        *,
        config: KiPLAConfig | None = None,
        callback: IterationCallback | None = None,
    ) -> KiPLA:
        """Continue the run checkpointed in ``directory``.

        ``model`` is used as is when the checkpoint holds no learned model (a run interrupted
        before any data, or a true model); otherwise it is replaced by the saved one.

        Raises:
            FileNotFoundError: no checkpoint in ``directory``.
            ValueError: the checkpoint is of another task or format.
        """
        saved = load_checkpoint(directory, kind="kipla", task=task.name, load_model=LWPRModel.load)
        kipla = cls(
            plant,
            task,
            saved.model or model,
            config=config,
            rng=0,
            callback=callback,
            checkpoint_dir=directory,
        )
        kipla.rng.bit_generator.state = saved.rng_state
        kipla.data = TransitionBuffer.from_arrays(saved.arrays)
        kipla.history = [IterationRecord(**r) for r in saved.payload["history"]]
        if "last_states" in saved.arrays:
            kipla.last_execution = Execution(
                saved.arrays["last_states"],
                saved.arrays["last_actions"],
                bool(saved.payload["last_valid"]),
            )
        return kipla


def _json_record(record: IterationRecord) -> dict:
    out = asdict(record)
    return {k: (None if isinstance(v, float) and not np.isfinite(v) else v) for k, v in out.items()}


def _joined(plan: PlanResult, more: PlanResult) -> PlanResult:
    """``plan`` followed by ``more``, planned from where ``plan``'s execution ended: the first
    tree, both budgets."""
    return replace(
        plan,
        reached_goal=more.reached_goal,
        states=np.vstack([plan.states, more.states[1:]]),
        actions=np.vstack([plan.actions, more.actions]),
        n_nodes=plan.n_nodes + more.n_nodes,
        iterations=plan.iterations + more.iterations,
        wall_s=plan.wall_s + more.wall_s,
        final_distance=more.final_distance,
    )


def _joined_execution(execution: Execution, rest: Execution) -> Execution:
    return Execution(
        np.vstack([execution.states, rest.states[1:]]),
        np.vstack([execution.actions, rest.actions]),
        rest.valid,
    )
