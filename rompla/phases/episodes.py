"""Closed-loop episodes on a plant, what counts as their success, and evaluation over many."""

from __future__ import annotations

import copy
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from rompla.control.controller import Controller
from rompla.phases.evidence import success_interval
from rompla.plants.base import Plant
from rompla.sweeps.executor import Executor, in_order
from rompla.tasks.task import Task
from rompla.utils import as_rng, wrap_angles

__all__ = ["EpisodeRecord", "draw_start", "evaluate", "hold_spread", "run_episode"]


@dataclass
class EpisodeRecord:
    """One closed-loop episode.

    Attributes:
        times: (T+1,), s.
        states: (T+1, nx); ``states[t]`` is the state ``actions[t]`` was chosen for.
        actions: (T, nu), as applied (with ``run_episode``'s dither).
        reference_indices: (T,) the selected reference index at each step (-1 without one).
        reference_states: (T, nx) the selected reference states (NaN without one).
        tracking_mse: mean over steps of the squared task-weighted, angle-wrapped distance
            between the state and its selected reference (the paper's Fig. 15).
        reached_goal: the state entered the goal region.
        balanced: from its first entry into the goal region, for ``task.hold.seconds`` (or to
            the end), the held dimensions stayed near the goal (:meth:`Task.holds`).
        valid: the episode never left the valid region (the rail).
        success: ``reached_goal and balanced and valid``, over the full duration or until the
            outcome was decided (``run_episode``'s ``until_decided``).
        goal_time: time of the first entry into the goal region (NaN if never), s.
    """

    times: np.ndarray
    states: np.ndarray
    actions: np.ndarray
    reference_indices: np.ndarray
    reference_states: np.ndarray
    tracking_mse: float
    reached_goal: bool
    balanced: bool
    valid: bool
    success: bool
    goal_time: float = field(default=np.nan)


def run_episode(
    controller: object,
    plant: object,
    task: Task,
    *,
    seconds: float = 10.0,
    start: np.ndarray | None = None,
    until_decided: bool = False,
    dither: float | np.ndarray = 0.0,
    rng: np.random.Generator | int | None = None,
) -> EpisodeRecord:
    """Run ``controller`` (``reset(state)`` with the first state, ``act(state)``) on ``plant``
    from ``start``.

    Args:
        controller: e.g. a :class:`~rompla.control.controller.Controller`; the index and
            point its ``reference`` (a :class:`~rompla.control.reference.ReferenceTracker`)
            selected are recorded when it has one.
        plant: the plant (its noise applies).
        task: goal region, metric, and what must hold after the goal is reached
            (:attr:`~rompla.tasks.task.Task.hold`).
        seconds: episode length; stops early when the state leaves the valid region or the
            plant ends the run by itself (``plant.ended``; complete, if valid).
        start: start state (default ``task.start``).
        until_decided: stop as soon as the outcome is decided: the hold broken after the goal
            was reached is a failure; a hold kept for ``task.hold.seconds`` (at once when the
            task holds nothing) is a success, and what follows it is not judged.  A hold to the
            episode's end is decided at its end, so such an episode stops early only when it
            fails.
        dither: std of a Gaussian added to each of the controller's actions, a scalar or
            (nu,), in the action's units; the sum, clipped to the plant's action bounds, is
            applied and recorded: an excitation the record shows, unlike the plant's noise.
        rng: draws the dither.

    Returns:
        The :class:`EpisodeRecord`.
    """
    if not seconds > 0:
        raise ValueError(f"seconds must be > 0, got {seconds!r}")
    dither = np.asarray(dither, float)
    if dither.shape not in ((), (plant.action_dim,)) or not np.all(dither >= 0):
        raise ValueError(
            f"dither must be >= 0, a scalar or of shape ({plant.action_dim},), got {dither!r}"
        )
    dithering, draws = bool(np.any(dither > 0)), as_rng(rng)
    steps = round(seconds / plant.dt)
    decisive = _decisive_steps(task, plant.dt)
    state = plant.reset(task.start if start is None else start)
    if hasattr(controller, "reset"):
        controller.reset(state)
    reference = getattr(controller, "reference", None)
    no_point = np.full(task.state_dim, np.nan)
    states, actions, ref_idx, ref_states = [state], [], [], []
    valid, decided = True, False
    entry = 0 if until_decided and task.is_goal(state) else None
    for step in range(1, steps + 1):
        action = controller.act(state)
        if dithering:
            noisy = action + dither * draws.standard_normal(plant.action_dim)
            action = np.clip(noisy, plant.action_low, plant.action_high)
        ref_idx.append(-1 if reference is None else reference.index)
        ref_states.append(no_point if reference is None else reference.point)
        state, valid = plant.step(action)
        states.append(state)
        actions.append(np.asarray(action, float))
        if not valid or getattr(plant, "ended", False):
            break
        if until_decided:
            if entry is None and task.is_goal(state):
                entry = step
            if entry is not None:
                decided = not task.holds(state) or (
                    decisive is not None and step - entry >= decisive
                )
                if decided:
                    break
    states_a = np.asarray(states)
    ref_a = np.asarray(ref_states, float)
    err = task.difference(states_a[:-1], ref_a) * task.weights
    mse = float(np.nanmean(np.sum(err**2, axis=-1))) if np.isfinite(ref_a).all() else np.nan
    in_goal = np.asarray(task.is_goal(states_a))
    reached = bool(in_goal.any())
    first = int(np.argmax(in_goal)) if reached else None
    held = slice(first, None)
    if reached and task.hold.seconds is not None:
        held = slice(first, first + round(task.hold.seconds / plant.dt) + 1)
    balanced = bool(reached and np.all(task.holds(states_a[held])))
    complete = valid and (len(actions) == steps or decided or getattr(plant, "ended", False))
    return EpisodeRecord(
        times=plant.dt * np.arange(len(states_a)),
        states=states_a,
        actions=np.asarray(actions).reshape(len(actions), -1),
        reference_indices=np.asarray(ref_idx, int),
        reference_states=ref_a.reshape(len(ref_states), task.state_dim),
        tracking_mse=mse,
        reached_goal=reached,
        balanced=balanced,
        valid=bool(valid),
        success=bool(reached and balanced and complete),
        goal_time=float(first * plant.dt) if reached else np.nan,
    )


def hold_spread(record: EpisodeRecord, task: Task, seconds: float | None = None) -> float:
    """How far from the goal a hold kept the held dimensions: the root mean square, over the
    states from the goal's first entry to ``seconds`` after it (None: the record's end) and
    over :attr:`Task.hold`'s dimensions, of each one's distance from the goal as a fraction of
    its bound (``hold.scale`` times its tolerance); NaN if the goal was never reached or the
    task holds nothing.  A hold the state kept is below 1."""
    if seconds is not None and not seconds > 0:
        raise ValueError(f"seconds must be > 0 or None, got {seconds!r}")
    in_goal = np.asarray(task.is_goal(record.states))
    if not task.hold.names or not in_goal.any():
        return float("nan")
    first = int(np.argmax(in_goal))
    last = len(record.states)
    if seconds is not None:
        dt = record.times[1] - record.times[0] if len(record.times) > 1 else 1.0
        last = min(last, first + round(seconds / dt) + 1)
    index, bound = task.hold_bounds
    gaps = task.difference(record.states[first:last], task.goal)[:, index] / bound
    return float(np.sqrt(np.mean(gaps**2)))


def draw_start(task: Task, plant: Plant, rng: np.random.Generator | int | None) -> np.ndarray:
    """An episode's start (nx,) as ``task`` says: the plant's own initial-state draw for a
    :attr:`Task.plant_start` task (``plant.reset(None, seed=...)``, seeded from ``rng``), else
    :meth:`Task.draw_start` (its box, or its start without a draw)."""
    if not task.plant_start:
        return task.draw_start(rng)
    drawn = plant.reset(None, seed=int(as_rng(rng).integers(2**31)))
    return np.array(drawn, dtype=float)


def _decisive_steps(task: Task, dt: float) -> int | None:
    """Control periods after the goal's first entry that decide a success (None: the end)."""
    if not task.hold.names:
        return 0
    return None if task.hold.seconds is None else round(task.hold.seconds / dt)


def evaluate(
    controller: Controller,
    make_plant: Callable[[int], Plant],
    task: Task,
    *,
    episodes: int,
    seconds: float = 10.0,
    start_noise: np.ndarray | None = None,
    rng: np.random.Generator | int | None = 0,
    executor: Executor | None = None,
) -> dict:
    """Success rate of ``controller`` over noisy episodes, learning nothing.

    Each episode runs a copy of the controller (:func:`seeded_copy`) on a plant of its own;
    every episode's seeds (its plant's, its start's, its controller copy's) are drawn first, in
    order, so the result is the same wherever and however many at a time the episodes run.

    Args:
        controller: the controller (its model is not updated).
        make_plant: ``seed -> plant`` with the noise to evaluate under; with an ``executor``
            it must pickle (a module-level function, or a ``functools.partial`` of one).
        task: the task; an episode succeeds when it reaches the goal region and then holds the
            pole (``run_episode``'s definition) without touching the rail.  Episodes start as
            the task says (:func:`draw_start`: its box, the plant's own draw, or its start).
        episodes: how many.
        seconds: episode length.
        start_noise: std of a Gaussian perturbation of the start state (nx,), or None.
        rng: seeds the plants, the starts and the controller's copies.
        executor: where the episodes run, as many at once as it has workers (None: here,
            one after another).

    Returns:
        ``success_rate``, ``success_interval`` (its Wilson 95 % interval, ``[low, high]``:
        :func:`~rompla.phases.evidence.success_interval`), ``episodes``,
        ``mean_tracking_mse``, ``reached_goal_rate``,
        ``mean_act_ms`` (the control steps alone), and for a controller that chooses how to
        begin (:attr:`Controller.last_start`): ``start_kinds`` (how many episodes began each
        way), ``start_s_median`` and ``start_s_max`` (its wall clock before the first step),
        ``success_by_kind``, and ``replans`` (re-plans during episodes, after tracking
        diverged).
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    seeds = as_rng(rng).integers(2**31, size=(episodes, 3))
    jobs = [(controller, make_plant, task, seconds, start_noise, *map(int, s)) for s in seeds]
    results = list(in_order(executor, _evaluated, jobs))
    choices = [r.choice for r in results if r.choice is not None]
    act_s = sum(r.act_s for r in results)
    steps = sum(r.steps for r in results)
    mse = [r.tracking_mse for r in results if np.isfinite(r.tracking_mse)]
    wins = sum(r.success for r in results)
    out = {
        "episodes": episodes,
        "success_rate": wins / episodes,
        "success_interval": list(success_interval(wins, episodes)),
        "reached_goal_rate": float(np.mean([r.reached_goal for r in results])),
        "mean_tracking_mse": float(np.mean(mse)) if mse else float("nan"),
        "mean_act_ms": 1e3 * act_s / max(steps, 1),
    }
    if choices:
        kinds = [kind for kind, _, _ in choices]
        start_s = np.array([s for _, s, _ in choices])
        out["replans"] = sum(n for _, _, n in choices)
        out["start_kinds"] = {k: kinds.count(k) for k in sorted(set(kinds))}
        out["start_s_median"] = float(np.median(start_s))
        out["start_s_max"] = float(np.max(start_s))
        out["success_by_kind"] = {
            k: float(np.mean([r.success for r, c in zip(results, kinds, strict=True) if c == k]))
            for k in out["start_kinds"]
        }
    return out


def seeded_copy(controller: Controller, seed: int) -> Controller:
    """A deep copy of ``controller`` whose GA draws from a generator seeded with ``seed`` (a
    controller without a generator ``rng``: a plain copy)."""
    twin = copy.deepcopy(controller)
    rng = getattr(twin, "rng", None)
    if isinstance(rng, np.random.Generator):
        # in place: the GA's optimizers share the controller's generator
        rng.bit_generator.state = as_rng(seed).bit_generator.state
    return twin


@dataclass(frozen=True)
class _Outcome:
    """What :func:`evaluate` keeps of an episode."""

    success: bool
    reached_goal: bool
    tracking_mse: float
    steps: int
    act_s: float  # the control steps' wall clock, without a start's planning
    choice: tuple[str, float, int] | None  # how it began, its planning s, its re-plans


def _evaluated(
    controller: Controller,
    make_plant: Callable[[int], Plant],
    task: Task,
    seconds: float,
    start_noise: np.ndarray | None,
    plant_seed: int,
    start_seed: int,
    controller_seed: int,
) -> _Outcome:
    """One of :func:`evaluate`'s episodes (a job: all it needs comes in its arguments)."""
    controller = seeded_copy(controller, controller_seed)
    plant = make_plant(plant_seed)
    rng = as_rng(start_seed)
    start = draw_start(task, plant, rng)
    if start_noise is not None:
        start = wrap_angles(start + rng.normal(0.0, 1.0, start.shape) * start_noise, plant.periodic)
        start = np.clip(start, plant.state_low, plant.state_high)
    t0 = time.perf_counter()
    record = run_episode(controller, plant, task, seconds=seconds, start=start)
    act_s = time.perf_counter() - t0
    began, choice = getattr(controller, "last_start", None), None
    if getattr(controller, "replan", None) is not None and began is not None:
        choice = (began.kind, began.plan_s, len(controller.episode_replans))
        act_s -= began.plan_s
    return _Outcome(
        bool(record.success),
        bool(record.reached_goal),
        float(record.tracking_mse),
        len(record.actions),
        act_s,
        choice,
    )
