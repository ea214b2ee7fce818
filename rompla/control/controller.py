"""The controller RoMPLA learns: GAL-MPC with its learned model and references, saved and loaded.

It starts from anywhere (:mod:`rompla.control.replanning`): at a reset in a state its references
do not pass near, it regulates to the goal or plans a new reference on its learned model, and
keeps what it planned for later starts.
"""

from __future__ import annotations

import copy
import json
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from rompla.control.galmpc import GALMPC, GALMPCConfig
from rompla.control.replanning import (
    Reference,
    ReplanConfig,
    StartChoice,
    nearest_reference,
    plan_reference,
    references_from_arrays,
    references_to_arrays,
    replanner,
)
from rompla.learning.model import ForwardModel, LWPRModel, rollout
from rompla.persistence import write_json
from rompla.planning.blind_rrt import Growth, PlanResult
from rompla.plants.base import Bounds
from rompla.tasks.task import Task
from rompla.utils import check_finite

__all__ = ["Controller", "load_controller"]


CONTROLLER_VERSION = 3
# Version 2 wrote one reference and did not re-plan; it is read as such.
READABLE_VERSIONS = (2, 3)


class Controller(GALMPC):
    """The output of RoMPLA: a :class:`GALMPC` with its learned model and references that starts
    from any state (``reset(state)``), saves itself (:meth:`save`) and is read back
    (:meth:`load`) to act identically, its generator's state included.

    Args:
        model, task, reference_times, reference_states, bounds, config, rng: as
            :class:`GALMPC`; the reference is the library's first.
        replan: how a reset in a state away from every reference begins
            (:class:`~rompla.control.replanning.ReplanConfig`); None: always track the first
            reference from its start, as GAL-MPC does.
        library: further references already planned, kept and reused.

    Attributes:
        library: the references, the first one given first.
        last_start: how the last ``reset(state)`` began (a
            :class:`~rompla.control.replanning.StartChoice`), None before one.
        episode_diverged: whether, since the last reset, the state has been farther than
            ``replan.diverge_tolerance`` from where it should be: the selected reference point
            (which re-plans ahead), or, regulating from a reset, the closed loop the model
            predicted for it (which does not: GAL-MPC recovers from that better than an
            open-loop lead and a fresh plan did).  Phase 2 reads it as a part of the state
            space the model does not know yet.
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
        replan: ReplanConfig | None = None,
        library: list[Reference] = (),
    ) -> None:
        super().__init__(
            model, task, reference_times, reference_states, bounds=bounds, config=config, rng=rng
        )
        self.replan = replan
        self.library = [Reference(self.reference.times, self.reference.states)]
        for ref in library:
            self.track(ref.times, ref.states)  # checks it
            self.library.append(Reference(self.reference.times, self.reference.states))
        # library index of self.reference (-1: the goal alone, -2: a reference not kept); it
        # tracks the last reference checked, not the first
        self._tracked = -2
        self._use(0, 0)
        self.last_start: StartChoice | None = None
        self._ahead: _Ahead | None = None
        self.episode_replans: list[PlanResult] = []
        self.episode_diverged = False
        # regulating from a reset: the closed loop the model predicted, and the steps taken
        self._expected: np.ndarray | None = None
        self._regulated_steps = 0

    @property
    def fit_tolerance(self) -> float:
        """Distance within which a reference fits a start (the task's weighted metric)."""
        fit = None if self.replan is None else self.replan.fit_tolerance
        return self._tracking["advance_tolerance"] if fit is None else fit

    def _use(self, reference: int, index: int) -> None:
        """Track library reference ``reference`` from point ``index`` (-1: the goal alone)."""
        if reference == self._tracked and reference >= 0:
            self.reference.reset(index=index)
            self.target_state = self.reference.point.copy()
            self._forget()
        elif reference >= 0:
            self.track(self.library[reference].times, self.library[reference].states, index=index)
        else:
            self.track(np.zeros(1), np.asarray(self.task.goal, float)[None])
        self._tracked = reference

    def reset(self, state: np.ndarray | None = None) -> Controller:
        """Start of an episode in ``state`` (nx,): track the reference that fits it, regulate to
        the goal, or plan a reference (:mod:`rompla.control.replanning`); without a state, or
        without ``replan``, track the first reference from its start.

        Raises:
            ValueError: a state of the wrong shape or not finite.
        """
        self._ahead, self.episode_replans, self.episode_diverged = None, [], False
        self._expected = None
        if state is None or self.replan is None:
            self._use(0, 0)
            return self
        t0 = time.perf_counter()
        s = np.asarray(state, dtype=float)
        if s.shape != (self.nx,):
            raise ValueError(f"state must have shape ({self.nx},), got {s.shape}")
        check_finite(s, "state")
        s = self.task.difference(s, 0.0)
        reference, index, distance = nearest_reference(
            self.library, s, self.task, self._tracking["weights"]
        )
        if distance <= self.fit_tolerance:
            choice = StartChoice("reference", reference, index, distance)
            self._use(reference, index)
        elif (expected := self._regulation(s)) is not None:
            choice = StartChoice("regulate", -1, 0, distance)
            self._use(-1, 0)
            self._expected, self._regulated_steps = expected, 0
        else:
            planned, result = plan_reference(
                self.model, self.task, self.bounds, s, self.replan, self.rng
            )
            if result.reached_goal:
                self.library.append(planned)
                choice = StartChoice("plan", len(self.library) - 1, 0, distance, plan=result)
                self._use(choice.reference, 0)
            else:  # tracked, not kept
                choice = StartChoice("no_plan", -2, 0, distance, plan=result)
                self.track(planned.times, planned.states)
                self._tracked = -2
        choice.plan_s = time.perf_counter() - t0
        self.last_start = choice
        return self

    def warm_up(self) -> Controller:
        """Load every compiled kernel a control step can reach; returns ``self``, unchanged.

        In a new process numba loads each kernel from its cache at its first call: most of a
        second for GAL-MPC's population cost, tens of milliseconds for a re-plan ahead, so
        the first steps of a control loop would overrun their period.  Call this before the
        loop.  It steps a copy of the controller from the task's start and re-plans ahead from
        there, so nothing of this one moves: not its generator, library or episode.
        """
        twin = copy.deepcopy(self)
        start = np.asarray(self.task.start, dtype=float)
        twin.reset()
        action = twin.act(start)
        twin.model.predict_next(start[None], action[None], return_std=True)  # a reset's path
        if twin.replan is not None and twin.last_plan is not None:
            twin._plan_ahead(start)
            if twin._ahead is not None:
                twin._act_ahead(start)
        return self

    @property
    def planning_ahead(self) -> bool:
        """Whether the next :meth:`act` is a step of a re-plan's lead: the committed action,
        and the tree grown by ``replan.lead_batches`` (or ``step_budget_s``)."""
        return self._ahead is not None and bool(self._ahead.actions)

    def act(self, state: np.ndarray) -> np.ndarray:
        """The action (nu,) for ``state`` (nx,); re-plans ahead when tracking has diverged
        (:mod:`rompla.control.replanning`)."""
        state = np.asarray(state, dtype=float)
        if self._ahead is not None:
            return self._act_ahead(state)
        action = super().act(state)
        if self._diverged(state):
            self.episode_diverged = True
            self._plan_ahead(state)
        elif self._expected is not None:  # regulating from a reset: it never re-plans
            self._watch_regulation(state)
        return action

    def _watch_regulation(self, state: np.ndarray) -> None:
        k = self._regulated_steps
        self._regulated_steps += 1
        tolerance = self.replan.diverge_tolerance
        if tolerance is None or k >= len(self._expected):
            return
        if self.reference.distance(self._expected[k], state) > tolerance:
            self.episode_diverged = True

    def _diverged(self, state: np.ndarray) -> bool:
        replan = self.replan
        if replan is None or replan.diverge_tolerance is None or self.last_plan is None:
            return False
        if self._tracked == -1 or len(self.episode_replans) >= replan.max_replans:
            return False  # regulating to the goal, or out of re-plans
        return bool(self.reference.distance(self.reference.point, state) > replan.diverge_tolerance)

    def _plan_ahead(self, state: np.ndarray) -> None:
        """Commit to the next actions of the horizon plan and grow a tree from where the model
        says they lead.  The lead is predicted as the tree grows, by the planner's fast
        predictions: the model's exact path views LWPR's state in a numba typed list, whose
        methods compile in every new process, and the first re-plan then took over a second."""
        periods = self.replan.lead_periods
        if self.reference.index >= self.reference.last:
            # Past the reference's end the target is the goal, and near an unstable goal a
            # whole horizon run open loop lets the system fall: on dm_control's cart-pole a
            # pole that overshot upright fell during the leads (return 682, against 861-868).
            block = self.config.block_steps
            periods = block if periods is None else min(periods, block)
        actions = self.last_plan[:periods]
        planner = replanner(self.model, self.task, self.bounds, self.replan.planner, self.rng)
        root = rollout(planner.model, state[None], actions[:, None])[-1, 0]
        if not (np.all(np.isfinite(root)) and self.bounds.contains(root)):
            return
        self._ahead = _Ahead(planner.growth(root), list(actions[1:]), root)

    def _act_ahead(self, state: np.ndarray) -> np.ndarray:
        """A control step of the lead: its committed action, and planning in the time left.
        At the lead's end the new reference is tracked; without one, the goal, and with
        re-plans left the controller plans ahead again from there."""
        start = time.perf_counter()
        ahead = self._ahead
        if ahead.actions:
            budget = self.replan.step_budget_s
            if budget is not None:
                ahead.growth.grow(until=start + budget)
            else:
                for _ in range(self.replan.lead_batches):
                    ahead.growth.grow()
            return ahead.actions.pop(0).copy()
        self._ahead = None
        result = ahead.growth.result()
        self.episode_replans.append(result)
        weights = self._tracking["weights"]
        on_time = np.linalg.norm(self.task.difference(state, ahead.root) * weights)
        if result.reached_goal and on_time <= self.fit_tolerance:
            # The path as planned: the model's own noise-free prediction.  Smoothing it (tens
            # of ms for 150 points) would take longer than a control period.
            times = result.dt * np.arange(len(result.states))
            self.library.append(Reference(times, self.task.difference(result.states, 0.0)))
            _, index, _ = nearest_reference(self.library[-1:], state, self.task, weights)
            self._use(len(self.library) - 1, index)
            return super().act(state)
        # no reference yet: go for the goal, and plan ahead again while re-plans are left
        self._use(-1, 0)
        action = super().act(state)
        if len(self.episode_replans) < self.replan.max_replans:
            self._plan_ahead(state)
        return action

    def _regulation(self, state: np.ndarray) -> np.ndarray | None:
        """The closed loop (T+1, nx) the learned model predicts when GAL-MPC tracks the goal
        alone from ``state``, if it reaches and holds the goal: it enters the goal region
        within ``replan.regulate_periods`` (noise-free), holds it to the end and stays in the
        valid region; from inside the goal region, the state alone.  None: it does not.
        The closed loop imagined is the controller's own, so its generator moves on."""
        if self.task.is_goal(state):
            return state[None].copy()
        periods = self.replan.regulate_periods
        if periods is None:
            periods = 2 * self.config.horizon_steps
        self._use(-1, 0)
        states = [state]
        for _ in range(periods):
            action = super().act(states[-1])
            states.append(self.model.predict_next(states[-1][None], action[None])[0])
        predicted = np.asarray(states)
        if not periods or not np.all(self.bounds.contains(predicted[1:])):
            return None
        in_goal = self.task.is_goal(predicted[1:])
        holds = in_goal.any() and np.all(self.task.holds(predicted[1 + int(np.argmax(in_goal)) :]))
        return predicted if holds else None

    def save(self, directory: str | os.PathLike) -> None:
        """Write the controller to ``directory``: ``controller.json``, ``reference.npz`` (the
        first reference), ``library.npz`` (the others) and the model (``model.npz`` +
        ``model.json``)."""
        directory = Path(directory)
        directory.mkdir(parents=True, exist_ok=True)
        if not isinstance(self.model, LWPRModel):
            raise ValueError("only controllers with a learned LWPRModel can be saved")
        self.model.save(directory / "model.npz")
        first, *others = self.library
        np.savez(directory / "reference.npz", times=first.times, states=first.states)
        np.savez(directory / "library.npz", **references_to_arrays(others))
        meta = {
            "format_version": CONTROLLER_VERSION,
            "kind": "rompla-controller",
            "task": self.task.to_dict(),
            "config": asdict(self.config),
            "replan": None if self.replan is None else asdict(self.replan),
            "library_size": len(others),
            "bounds": self.bounds.to_dict(),
            "rng_state": self.rng.bit_generator.state,
        }
        write_json(directory / "controller.json", meta)

    @classmethod
    def load(cls, directory: str | os.PathLike) -> Controller:
        """Read a controller written by :meth:`save`.

        Raises:
            FileNotFoundError: no controller in ``directory``.
            ValueError: the files are not a rompla controller's of a readable format.
        """
        directory = Path(directory)
        path = directory / "controller.json"
        if not path.is_file():
            raise FileNotFoundError(f"no controller (controller.json) in {directory}")
        try:
            meta = json.loads(path.read_text())
            version = meta.get("format_version")
            if meta.get("kind") != "rompla-controller" or version not in READABLE_VERSIONS:
                raise ValueError(
                    f"not a rompla controller of format {READABLE_VERSIONS} (format {version}; "
                    "a controller of an older rompla must be learned again)"
                )
            task = Task.from_dict(meta["task"])
            config = GALMPCConfig.from_dict(meta["config"])
            replan = meta.get("replan")
            replan = None if replan is None else ReplanConfig.from_dict(replan)
            bounds = Bounds(**meta["bounds"])
            size = int(meta.get("library_size", 0))
        except (json.JSONDecodeError, KeyError, TypeError) as err:
            raise ValueError(f"{path} is not a rompla controller: {err}") from err
        model = LWPRModel.load(directory / "model.npz")
        with np.load(directory / "reference.npz") as ref:
            times, states = ref["times"], ref["states"]
        library = []
        if size:
            with np.load(directory / "library.npz") as lib:
                library = references_from_arrays(lib)
            if len(library) != size:
                raise ValueError(
                    f"{directory / 'library.npz'} holds {len(library)} references, "
                    f"controller.json says {size}"
                )
        rng = np.random.default_rng()
        rng.bit_generator.state = meta["rng_state"]
        return cls(
            model, task, times, states, bounds=bounds, config=config, rng=rng, replan=replan,
            library=library,
        )  # fmt: skip


@dataclass
class _Ahead:
    """A re-plan under way during an episode: the tree, the committed actions still to apply,
    and the state the model predicts at their end (the tree's root)."""

    growth: Growth
    actions: list[np.ndarray]
    root: np.ndarray


def load_controller(directory: str | os.PathLike) -> Controller:
    """The controller a ``rompla learn`` run wrote: ``DIR/controller`` or ``DIR`` itself."""
    directory = Path(directory)
    inner = directory / "controller"
    return Controller.load(inner if (inner / "controller.json").is_file() else directory)
