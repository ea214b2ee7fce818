"""Starting anywhere: which reference an episode tracks, and new ones planned on the learned model.

A learned controller knows a library of references, the smoothed phase-1 swing-up first.  When
an episode starts, :func:`choose_start` decides how to begin from the state it starts in:

1. ``"reference"``: a reference of the library passes within ``fit_tolerance`` (the task's
   weighted metric) of the state: track it from its nearest point.  The phase-1 start is on the
   first reference, so a controller reset where it learned does what it always did.
2. ``"regulate"``: the state is in the goal region, or GAL-MPC tracking the goal alone brings
   it there and holds it in the learned model (a short closed loop imagined in the model):
   track the goal, no reference needed.
3. ``"plan"``: Blind-RRT grows a tree from the state on the learned model, the path is smoothed as
   in phase 2, tracked, and kept in the library for later starts.  Fresh trees are tried up to
   ``attempts`` times (a planner's time to a solution is heavy-tailed, so restarts cut the
   median), all of them within ``max_time_s``.
4. ``"no_plan"``: no tree reached the goal; the path to the node nearest the goal is tracked, and
   the controller's horizon goes for the goal after it.  It is not kept.

During an episode, when the state has diverged from the selected reference point by more than
``diverge_tolerance``, the controller re-plans *ahead* without missing its period: it commits to
the next ``lead_periods`` actions of its horizon plan (one block of it past the reference's end,
where a second of open loop near an unstable goal lets the system fall), grows a tree from the
state the model predicts at their end, ``lead_batches`` batches of expansions per period (or
what ``step_budget_s`` of wall clock leaves), and then tracks the path found if the state is
where the model said; else it regulates and plans ahead again while ``max_replans`` allow.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np

from rompla.control.smoothing import make_reference
from rompla.learning.model import ForwardModel, fast_predictions
from rompla.planning.blind_rrt import BlindRRT, BlindRRTConfig, PlanResult
from rompla.plants.base import Bounds
from rompla.tasks.task import Task

__all__ = [
    "KINDS",
    "Reference",
    "ReplanConfig",
    "StartChoice",
    "nearest_reference",
    "plan_reference",
    "references_from_arrays",
    "references_to_arrays",
    "replanner",
]

KINDS = ("reference", "regulate", "plan", "no_plan")


@dataclass(frozen=True)
class ReplanConfig:
    """How a controller begins from a start its references do not pass near.

    Attributes:
        planner: Blind-RRT's options (the derived settings use phase 1's).
        attempts: fresh trees tried before giving up.
        max_time_s: wall clock of all attempts together, s (None: the node budgets only).
        fit_tolerance: a reference fits a start it passes within this distance of (the task's
            weighted metric); default the controller's ``advance_tolerance``.
        regulate_periods: control periods of the closed loop imagined in the model that asks
            whether GAL-MPC reaches and holds the goal from the start without a reference
            (None: twice the controller's horizon; 0: regulate only inside the goal region).
        smoothing_order: order of the planned path's smoothing (default the paper's rule).
        diverge_tolerance: re-plan during an episode when the state is farther than this from
            the selected reference point (the task's weighted metric); None: never.  Horizon
            mode only.
        lead_periods: control periods between the divergence and the new reference's start
            (None: the controller's whole horizon plan); past the reference's end, one
            block of the plan at most.
        lead_batches: batches of expansions (``planner.batch_size`` each) grown per control
            period of the lead: a fixed share, so that the same seed gives the same run on any
            machine (3 x 16 nodes took a median of 4.8 ms with the main job's controller here).
        step_budget_s: instead of ``lead_batches``, the wall clock a control step of the lead
            may take, s: anytime slices for a real robot, which then depend on the machine.
        max_replans: re-plans during one episode at most.
    """

    planner: BlindRRTConfig = field(default_factory=BlindRRTConfig)
    attempts: int = 3
    max_time_s: float | None = None
    fit_tolerance: float | None = None
    regulate_periods: int | None = None
    smoothing_order: int | None = None
    diverge_tolerance: float | None = None
    lead_periods: int | None = None
    lead_batches: int = 3
    step_budget_s: float | None = None
    max_replans: int = 3

    def __post_init__(self) -> None:
        if not isinstance(self.planner, BlindRRTConfig):
            raise ValueError(f"ReplanConfig.planner must be a BlindRRTConfig, got {self.planner!r}")
        if int(self.attempts) != self.attempts or self.attempts < 1:
            raise ValueError(
                f"ReplanConfig.attempts must be an integer >= 1, got {self.attempts!r}"
            )
        if self.max_time_s is not None and not self.max_time_s > 0:
            raise ValueError(f"ReplanConfig.max_time_s must be > 0 or None, got {self.max_time_s}")
        if self.fit_tolerance is not None and not self.fit_tolerance >= 0:
            raise ValueError(f"ReplanConfig.fit_tolerance must be >= 0, got {self.fit_tolerance}")
        for name in ("lead_periods", "max_replans", "lead_batches"):
            value = getattr(self, name)
            if value is not None and (int(value) != value or value < 1):
                raise ValueError(f"ReplanConfig.{name} must be an integer >= 1, got {value!r}")
        for name in ("diverge_tolerance", "step_budget_s"):
            value = getattr(self, name)
            if value is not None and not value > 0:
                raise ValueError(f"ReplanConfig.{name} must be > 0 or None, got {value!r}")
        periods = self.regulate_periods
        if periods is not None and (int(periods) != periods or periods < 0):
            raise ValueError(
                f"ReplanConfig.regulate_periods must be an integer >= 0 or None, got {periods!r}"
            )

    @classmethod
    def from_dict(cls, data: dict) -> ReplanConfig:
        """Inverse of ``dataclasses.asdict``.

        Raises:
            ValueError: unknown or malformed fields.
        """
        values = dict(data)
        if isinstance(values.get("planner"), dict):
            planner = {
                k: tuple(v) if isinstance(v, list) else v for k, v in values["planner"].items()
            }
            values["planner"] = BlindRRTConfig(**planner)
        try:
            return cls(**values)
        except TypeError as err:
            raise ValueError(f"not a ReplanConfig: {err}") from err


@dataclass(frozen=True)
class Reference:
    """A state reference: times (K+1,), s, and states (K+1, nx)."""

    times: np.ndarray
    states: np.ndarray


@dataclass
class StartChoice:
    """How an episode began.

    Attributes:
        kind: one of :data:`KINDS`.
        reference: the library index of the reference tracked (-1: the goal alone).
        index: the reference point tracking starts from.
        distance: weighted distance of the start to the nearest reference point.
        plan_s: wall clock spent deciding, planning included, s.
        plan: the planner's last result (its tree), for ``"plan"`` and ``"no_plan"``.
    """

    kind: str
    reference: int
    index: int
    distance: float
    plan_s: float = 0.0
    plan: PlanResult | None = None


def references_to_arrays(references: list[Reference]) -> dict[str, np.ndarray]:
    """References as named arrays (``library_times_<i>``, ``library_states_<i>``), for an
    ``.npz`` file; :func:`references_from_arrays` inverts it."""
    out = {}
    for i, ref in enumerate(references):
        out[f"library_times_{i}"], out[f"library_states_{i}"] = ref.times, ref.states
    return out


def references_from_arrays(arrays: object) -> list[Reference]:
    """The references :func:`references_to_arrays` wrote (a dict or an open ``.npz``)."""
    out = []
    while f"library_times_{len(out)}" in arrays:
        i = len(out)
        out.append(Reference(arrays[f"library_times_{i}"], arrays[f"library_states_{i}"]))
    return out


def nearest_reference(
    library: list[Reference], state: np.ndarray, task: Task, weights: np.ndarray
) -> tuple[int, int, float]:
    """The reference point of ``library`` nearest ``state`` (nx,) in the task's metric with
    ``weights``, angles wrapped: ``(reference, index, distance)``."""
    best = (0, 0, np.inf)
    for r, ref in enumerate(library):
        dist = np.linalg.norm(task.difference(ref.states, state) * weights, axis=-1)
        i = int(np.argmin(dist))
        if dist[i] < best[2]:
            best = (r, i, float(dist[i]))
    return best


def replanner(
    model: ForwardModel,
    task: Task,
    bounds: Bounds,
    config: BlindRRTConfig,
    rng: np.random.Generator,
) -> BlindRRT:
    """The planner a controller re-plans with: Blind-RRT on ``model``'s fast predictions
    (:func:`~rompla.learning.model.fast_predictions`)."""
    return BlindRRT(fast_predictions(model), task, bounds=bounds, config=config, rng=rng)


def plan_reference(
    model: ForwardModel,
    task: Task,
    bounds: Bounds,
    start: np.ndarray,
    config: ReplanConfig,
    rng: np.random.Generator,
) -> tuple[Reference, PlanResult]:
    """A smoothed path from ``start`` (nx,) to the goal, planned by :func:`replanner`.

    Fresh trees are grown until one reaches the goal, ``config.attempts`` of them at most,
    within ``config.max_time_s`` together; without success the path goes to the node nearest
    the goal of the last tree.

    Returns:
        The reference and the last :class:`PlanResult` (``reached_goal``, the tree).
    """
    deadline = None if config.max_time_s is None else time.perf_counter() + config.max_time_s
    for _ in range(config.attempts):
        options = config.planner
        if deadline is not None:
            left = max(deadline - time.perf_counter(), 1e-3)
            own = options.max_time_s
            options = replace(options, max_time_s=left if own is None else min(left, own))
        result = replanner(model, task, bounds, options, rng).plan(start)
        if result.reached_goal or (deadline is not None and time.perf_counter() >= deadline):
            break
    times = result.dt * np.arange(len(result.states))
    states = make_reference(times, result.states, task, order=config.smoothing_order)
    return Reference(times, states), result
