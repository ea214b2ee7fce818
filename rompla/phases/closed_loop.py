"""Phase 2 of RoMPLA: a closed-loop controller learned around the phase-1 solution.

The phase-1 state trajectory is smoothed (:func:`~rompla.control.smoothing.smooth`) into a
reference that GAL-MPC tracks with the learned forward model; every episode's transitions update the
model online, so the model learns where the controller goes — near the reference and, after it,
while balancing at the goal.  Episodes repeat until the stop rule passes: a run of real successes
(reaching the goal and holding it, with a stable tracking error; a longer run once an episode has
failed), confirmed by noisy episodes imagined in the learned model that also face its measured
errors (:mod:`rompla.phases.evidence`).  :meth:`ClosedLoopLearner.evidence` says what it saw.

A task with a start box (:attr:`Task.start_low`, :attr:`Task.start_high`) is practised from starts
drawn in it: the controller re-plans on its model where its references do not reach
(:mod:`rompla.control.replanning`), the model learns where those swing-ups go, and the stop
rule judges successes from the drawn starts.  The tracking MSE, which compares episodes of one
reference, is not asked to be stable then; instead, no success may have diverged from where the
controller meant to go (:attr:`Controller.episode_diverged`: a reference, or the closed loop
the model predicted for a regulation): that shows a part of the distribution the model does
not know yet.
A task whose plant draws its starts (:attr:`Task.plant_start`: a suite's or Gymnasium
environment's own draw) is practised from those draws.
"""

from __future__ import annotations

import copy
import math
import os
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np

from rompla.control.controller import Controller
from rompla.control.galmpc import GALMPCConfig
from rompla.control.replanning import (
    Reference,
    ReplanConfig,
    references_from_arrays,
    references_to_arrays,
)
from rompla.learning.data import TransitionBuffer, learn_transitions, run_transitions
from rompla.learning.model import ForwardModel, LWPRModel, model_size
from rompla.persistence import load_checkpoint, save_checkpoint
from rompla.phases.episodes import (
    EpisodeRecord,
    draw_start,
    hold_spread,
    run_episode,
    seeded_copy,
)
from rompla.phases.evidence import model_errors, success_interval
from rompla.plants.base import Plant, ProcessNoise
from rompla.plants.model_plant import ModelErrors, ModelPlant
from rompla.sweeps.executor import Executor, in_order
from rompla.tasks.task import Task
from rompla.utils import as_rng

__all__ = [
    "ClosedLoopLearner",
    "Dreams",
    "EpisodeSummary",
    "Phase2Config",
]

PENDING = "pending_"  # checkpoint arrays of the held-back transitions


@dataclass(frozen=True)
class Phase2Config:
    """Options of closed-loop learning.

    Attributes:
        max_episodes: give up after this many episodes.
        episode_seconds: length of an episode, s.
        until_decided: an episode ends once its outcome is decided (``run_episode``'s
            ``until_decided``): a pole that fell, or a flag reached.  What would follow teaches
            the model little about tracking the reference.
        success_hold: with ``until_decided``, a learning episode whose goal was reached ends
            once the task's held dimensions have held this long, s (None: the task's own
            :attr:`~rompla.tasks.task.Hold.seconds`, or to the episode's end).  A success is
            then judged over that hold; :func:`~rompla.phases.episodes.evaluate` still judges
            the task's.  Balancing a pole the controller already holds teaches the model little.
            With ``full_hold_stop``, the episode after ``stable_episodes - 1`` successes in a
            row is judged on the task's own hold, and the stop rule's last success must be
            such an episode.
        full_hold_stop: see ``success_hold``; False: every learning episode is judged on
            ``success_hold``, the stop rule's too, and only its imagined episodes (on the
            task's own hold) show the whole hold.
        stable_episodes: learning ends after this many consecutive successful episodes whose
            tracking MSE is stable: each within ``mse_rtol * mean + mse_atol`` of their mean.
            With a start box, successes none of which diverged
            (:attr:`Controller.episode_diverged`) instead.
        stable_after_failure: the successes in a row the stop rule asks for once any phase-2
            episode has failed (None: ``stable_episodes``; never fewer than it).  A controller
            whose model has just been wrong has more to show.
        verify_frozen: the stop rule's successes must all run one model: a success's
            transitions are held back, not learned, while the successes in a row since the
            model last learned are fewer than ``stable_episodes``; a failure, or a full window
            that does not pass, learns them all (in order, before its own); the episode
            that ends learning is not learned from (its transitions stay in
            :attr:`ClosedLoopLearner.pending`).  The window's last episode is judged on the
            task's own hold (see ``success_hold``).  The controller the stop rule passes is
            then the one its successes ran, and it held the goal as long as the task asks:
            learning from successes can spoil a controller that held, and a short hold
            shows little of a long one.
        mse_rtol, mse_atol: see ``stable_episodes``; ``mse_atol`` (squared task-metric units)
            keeps differences among MSEs near zero from counting as instability.
        imagined_episodes: with > 0, the stable successes must also be confirmed in the model:
            after them a copy of the controller, with the model learning would stop with (the
            one that learned the last success; with ``verify_frozen``, the one they ran), runs
            this many episodes in that model
            (:class:`~rompla.plants.model_plant.ModelPlant`) under the learning noise, and
            learning ends only if at least ``imagined_success`` of them succeed: many noisy
            episodes at no cost in real interaction.  The model judges its own controller, and
            is optimistic where it is biased (it may underrate an instability it has seen
            little of): ``imagined_errors`` confronts it with its measured errors.  The
            imagined episodes end early once so many have failed that the rule cannot pass.
        imagined_success: see ``imagined_episodes``.
        imagined_errors: the imagined episodes add the model's local bias, estimated from its
            one-step errors on every real transition it has (phase 1's, which are noise-free,
            and phase 2's, held-back ones included), each episode drawn from that estimate's
            uncertainty (:class:`~rompla.plants.model_plant.ModelErrors`): the model is judged
            with what it still gets wrong, not only under the learning noise.
        imagined_siblings: after the imagined episodes pass, as many again run each in a
            model of its own (:meth:`ClosedLoopLearner.sibling`: the forward model's
            construction taught a bootstrap resample of every real transition), while the
            controller plans with its own model; they must pass too.  Where the data pin
            the dynamics down the siblings agree with the model; off the data they differ,
            and a controller that holds only in its own model's guess fails in them.
        imagined_calibration: after the imagined episodes pass, the model that ran the last
            real success (before it learned it) must hold no tighter than the real system
            did: the controller as it ran that success runs episodes in that model under the
            learning noise alone (up to ``imagined_episodes`` of them), until one fails or
            holds at least as wide (:func:`~rompla.phases.episodes.hold_spread`, over the
            learning hold) as the real success; if none does, learning goes on.  A model
            that is wrong off its data (on the states the real system wanders to under
            noise) shows its controller a tighter hold than the real system does, and its
            dreams then vouch for a controller that does not hold.  In a model that is right,
            the first of these episodes holds wider than the real one half the time, and
            none of ``n`` once in ``n + 1``.
        learning_noise: noise std during learning episodes (the plant's units), a scalar or
            one value per actuator; 0 learns in the nominal system.  It pushes the plant as a
            force disturbance the model never sees, or with ``learning_dither`` it is added to
            the controller's action.  The imagined episodes push their model with it.
        learning_dither: the learning noise is a dither of the controller's action (clipped
            to the bounds, :func:`~rompla.phases.episodes.run_episode`'s ``dither``), so that
            the transitions learned hold the action the plant got; it needs no ``set_noise``.
        dither_steady: the learning noise is a dither (as with ``learning_dither``) in an
            episode whose controller's model says the goal needs a steady action of at least
            this fraction of the half-range (:meth:`~rompla.control.galmpc.GALMPC.goal_regulator`'s
            ``steady_fraction_``: an arm held against gravity); None: ``learning_dither``
            alone decides.  An unseen push is in the model's errors on its transitions, which
            the stop rule's dreams add to their own push: they count it twice, which a hold
            near a motor's limit does not bear.
        replay_passes: extra passes of the model over all its transitions (phase 2's, and
            the learner's ``learned``) after each episode (LWPR's local regressions converge
            over several passes).
        smoothing_order: polynomial order of the reference (default: the paper's 80 % rule).
        max_goal_lag: an episode succeeds only if it enters the goal region at most this many
            seconds after the reference ends (None: at any time).  A controller that falls short
            of the top and swings up once more still ends balanced, but it has not tracked the
            reference; with a lag bound such an episode is a failure and learning goes on.
        mpc: GAL-MPC options.
        replan: how the controller begins an episode away from its references (None: it
            always tracks the phase-1 reference from its start).
    """

    max_episodes: int = 20
    episode_seconds: float = 10.0
    until_decided: bool = False
    success_hold: float | None = None
    full_hold_stop: bool = True
    stable_episodes: int = 3
    stable_after_failure: int | None = None
    verify_frozen: bool = False
    mse_rtol: float = 0.5
    mse_atol: float = 0.0
    imagined_episodes: int = 0
    imagined_success: float = 0.95
    imagined_errors: bool = False
    imagined_siblings: bool = False
    imagined_calibration: bool = False
    learning_noise: float | tuple[float, ...] = 0.0
    learning_dither: bool = False
    dither_steady: float | None = None
    replay_passes: int = 0
    smoothing_order: int | None = None
    max_goal_lag: float | None = None
    mpc: GALMPCConfig = field(default_factory=GALMPCConfig)
    replan: ReplanConfig | None = None

    def __post_init__(self) -> None:
        if self.max_episodes < 1 or self.stable_episodes < 1:
            raise ValueError("max_episodes and stable_episodes must be >= 1")
        if self.stable_after_failure is not None and self.stable_after_failure < 1:
            raise ValueError(
                f"stable_after_failure must be >= 1 or None, got {self.stable_after_failure}"
            )
        noisy = np.asarray(self.learning_noise, dtype=float)
        if not self.episode_seconds > 0 or not self.mse_rtol > 0 or np.any(noisy < 0):
            raise ValueError("need episode_seconds > 0, mse_rtol > 0 and learning_noise >= 0")
        if self.mse_atol < 0:
            raise ValueError(f"mse_atol must be >= 0, got {self.mse_atol}")
        if self.imagined_episodes < 0 or not 0 < self.imagined_success <= 1:
            raise ValueError(
                "need imagined_episodes >= 0 and 0 < imagined_success <= 1, got "
                f"{self.imagined_episodes} and {self.imagined_success}"
            )
        if self.replay_passes < 0:
            raise ValueError(f"replay_passes must be >= 0, got {self.replay_passes}")
        if self.success_hold is not None and not self.success_hold > 0:
            raise ValueError(f"success_hold must be > 0 or None, got {self.success_hold}")
        if self.dither_steady is not None and not self.dither_steady >= 0:
            raise ValueError(f"dither_steady must be >= 0 or None, got {self.dither_steady}")
        if self.max_goal_lag is not None and not self.max_goal_lag >= 0:
            raise ValueError(f"max_goal_lag must be >= 0 or None, got {self.max_goal_lag}")


@dataclass
class EpisodeSummary:
    """One phase-2 episode; times in seconds."""

    episode: int
    success: bool
    reached_goal: bool
    balanced: bool
    valid: bool
    tracking_mse: float
    steps: int
    real_interaction_s: float  # cumulative over phase-2 episodes
    wall_s: float
    act_ms: float  # mean controller latency per step
    model_rfs: int
    # the stop rule after this episode: successes in a row so far and how many it asked for,
    # the episodes imagined in the model (None: none were run; they end early once the rule
    # cannot pass), and whether it stopped
    successes_in_a_row: int = 0
    imagined_success: float | None = None
    stop: bool = False
    required_in_a_row: int = 1
    imagined_run: int = 0
    imagined_wins: int = 0
    # the episodes imagined in sibling models after those (Phase2Config.imagined_siblings)
    sibling_run: int = 0
    sibling_wins: int = 0
    # hold_spread of this episode over the learning hold (None: the goal was not reached),
    # and the calibration's episodes in the model (Phase2Config.imagined_calibration): how
    # many ran, succeeded, and the widest spread among them
    hold_spread: float | None = None
    calibration_run: int = 0
    calibration_wins: int = 0
    calibration_spread: float | None = None
    # RMS per state dimension of the dreaming model's one-step errors on all its real
    # transitions (Phase2Config.imagined_errors), state units
    model_error_rms: list[float] | None = None
    # how the episode began (a StartChoice's kind, None without re-planning) and the wall
    # clock the controller spent on it before the first step
    start_kind: str | None = None
    start_s: float = 0.0
    replans: int = 0  # re-plans during the episode, after tracking diverged
    # the state left where it should be (:attr:`Controller.episode_diverged`), re-planned or not
    diverged: bool = False
    # transitions held back after it, not learned yet (Phase2Config.verify_frozen)
    pending_steps: int = 0
    # judged on the task's own hold, not Phase2Config.success_hold's
    full_hold: bool = True
    # the learning noise was a dither of the actions, not a push (Phase2Config.dither_steady)
    dithered: bool = False


@dataclass(frozen=True)
class Dreams:
    """What :meth:`ClosedLoopLearner.imagine` saw: its successes among the episodes it ran,
    and the widest :func:`~rompla.phases.episodes.hold_spread` among them over the learning
    hold (None: none reached the goal, or the task holds nothing)."""

    successes: int
    episodes: int
    widest_spread: float | None = None

    @property
    def failures(self) -> int:
        return self.episodes - self.successes


EpisodeCallback = Callable[["ClosedLoopLearner", EpisodeSummary, EpisodeRecord], None]


class ClosedLoopLearner:
    """Phase 2: GAL-MPC episodes on the plant, the model learning from each.

    Args:
        plant: the real system.
        task: the task.
        controller: the controller to run and teach (its model is updated online).
        config: options.
        rng: seeds the learning noise.
        callback: called after every episode with ``(learner, summary, record)``.
        checkpoint_dir: checkpoint after every episode there, for :meth:`resume`.
        learned: the transitions the model learned before phase 2 (phase 1's): replayed
            with phase 2's own (``config.replay_passes``), since both shape the receptive
            fields phase 2 refines.  Replaying phase 2's alone left a controller that held
            83 % at 1 N where replaying all held 100 % (tuning seed 12).
        executor: where the stop rule's imagined episodes run, as many at once as it has
            workers (:class:`~rompla.sweeps.executor.LocalExecutor`); None runs them here,
            one after another.  The result is the same.
    """

    def __init__(
        self,
        plant: Plant,
        task: Task,
        controller: Controller,
        *,
        config: Phase2Config | None = None,
        rng: np.random.Generator | int | None = None,
        callback: EpisodeCallback | None = None,
        checkpoint_dir: str | os.PathLike | None = None,
        learned: TransitionBuffer | None = None,
        executor: Executor | None = None,
    ) -> None:
        self.plant, self.task, self.controller = plant, task, controller
        self.executor = executor
        self.config = config or Phase2Config()
        pushed = ProcessNoise(force_std=self.config.learning_noise).forced
        if pushed and not self.config.learning_dither and not hasattr(plant, "set_noise"):
            raise ValueError(
                "Phase2Config.learning_noise > 0 needs a plant with set_noise(ProcessNoise) "
                f"(as rompla's plants have); {type(plant).__name__} has none: use 0, or "
                "learning_dither=True"
            )
        self.rng = as_rng(rng)
        self.callback = callback
        self.checkpoint_dir = None if checkpoint_dir is None else Path(checkpoint_dir)
        self.history: list[EpisodeSummary] = []
        self.last_record: EpisodeRecord | None = None
        # every transition the model has learned, replayed after each episode
        self.data = TransitionBuffer.empty(plant.state_dim, plant.action_dim)
        if learned is not None:
            self.data.extend(learned.states, learned.actions, learned.next_states)
        # successes' transitions held back while they go on in a row (config.verify_frozen),
        # and the episodes before the first that ran the model as it is
        self.pending = TransitionBuffer.empty(plant.state_dim, plant.action_dim)
        self.model_episode = 0
        self.learning_task = _learning_task(task, self.config)

    @property
    def model(self) -> ForwardModel:
        return self.controller.model

    @property
    def real_interaction_s(self) -> float:
        return self.history[-1].real_interaction_s if self.history else 0.0

    @property
    def solved(self) -> bool:
        if not self._stable():
            return False
        if self.config.imagined_episodes == 0:
            return True
        last, needed = self.history[-1], self._imagined_needed()
        if not (last.imagined_run > 0 and last.imagined_wins >= needed):
            return False
        if self.config.imagined_siblings and last.sibling_wins < needed:
            return False
        return not self.config.imagined_calibration or self._calibrated(last)

    @staticmethod
    def _calibrated(last: EpisodeSummary) -> bool:
        """A calibration episode failed or held at least as wide as the real success (a task
        that holds nothing has no spread to compare)."""
        if last.hold_spread is None:
            return True
        if last.calibration_wins < last.calibration_run:
            return True
        widest = last.calibration_spread
        return widest is not None and widest >= last.hold_spread

    @property
    def verdict(self) -> str:
        """``"solved"`` (the stop rule passed), ``"not verified"`` (successes, but the rule
        never passed) or ``"not solved"``."""
        if self.solved:
            return "solved"
        return "not verified" if any(e.success for e in self.history) else "not solved"

    def required_in_a_row(self) -> int:
        """The real successes in a row the stop rule asks for now."""
        k, after = self.config.stable_episodes, self.config.stable_after_failure
        if after is not None and any(not e.success for e in self.history):
            return max(k, after)
        return k

    def _imagined_needed(self) -> int:
        n = self.config.imagined_episodes
        return math.ceil(self.config.imagined_success * n - 1e-9)

    def _stable(self) -> bool:
        """The last :meth:`required_in_a_row` real episodes succeeded and tracked well: with a
        stable tracking MSE, or from a start box without diverging."""
        k = self.required_in_a_row()
        recent = self.history[-k:]
        if len(recent) < k or not all(e.success for e in recent):
            return False
        if self.config.verify_frozen and len(self.history) - self.model_episode < k:
            return False  # not all of them ran the model as it is
        if self.config.full_hold_stop and not recent[-1].full_hold:
            return False  # a stop is decided on the task's own hold
        if self.task.has_start_box:
            return not any(e.diverged for e in recent)
        mse = np.array([e.tracking_mse for e in recent])
        bound = self.config.mse_rtol * mse.mean() + self.config.mse_atol
        return bool(np.all(np.abs(mse - mse.mean()) <= bound))

    def imagine(
        self,
        episodes: int,
        *,
        errors: ModelErrors | None = None,
        allowed_failures: int | None = None,
        siblings: bool = False,
        until_wider: float | None = None,
        controller: Controller | None = None,
    ) -> Dreams:
        """Copies of the controller run episodes in the learned model, under the learning noise
        and ``errors`` (nothing is learned, nothing real is run).

        Every episode's draws (its noise, start, the copy's GA generator and its sibling) are
        made first, in order, so the result is the same wherever and however many at a time
        the episodes run (the learner's ``executor``).

        Args:
            episodes: how many to run.
            errors: the model's measured errors, whose local estimate is added to its
                predictions (None: none).
            allowed_failures: stop once more than this many have failed (None: run all).
            siblings: each episode runs in a new :meth:`sibling` instead, with the sibling's
                own errors (:meth:`dream_errors`) when ``errors`` are given.
            until_wider: stop once an episode failed or held at least this wide
                (:func:`~rompla.phases.episodes.hold_spread` over the learning hold; None:
                run all).
            controller: dream with this controller, in its own model (default: the
                learner's); ``siblings`` and ``errors`` are then the learner's model's.

        Returns:
            The :class:`Dreams`.
        """
        draws = [
            (draw_start(self.task, self.plant, self.rng), *self.rng.integers(2**31, size=3))
            for _ in range(episodes)
        ]
        wins = run = 0
        widest = None
        jobs = self._dream_jobs(draws, errors, siblings, controller or self.controller)
        for success, spread in in_order(self.executor, _dream, jobs):
            run += 1
            wins += success
            if spread is not None:
                widest = spread if widest is None else max(widest, spread)
            if allowed_failures is not None and run - wins > allowed_failures:
                break
            if until_wider is not None and (not success or (widest or 0.0) >= until_wider):
                break
        return Dreams(wins, run, widest)

    def _dream_jobs(
        self,
        draws: list[tuple],
        errors: ModelErrors | None,
        siblings: bool,
        controller: Controller,
    ) -> Iterator[tuple]:
        """The arguments of :func:`_dream` for each of ``draws``, made as they are needed (a
        sibling model takes a while to learn)."""
        noise = ProcessNoise(force_std=self.config.learning_noise)
        for start, noise_seed, controller_seed, sibling_seed in draws:
            world, world_errors = controller.model, errors
            if siblings:
                world = self.sibling(rng=int(sibling_seed))
                world_errors = None if errors is None else self.dream_errors(world)
            dream = ModelPlant(
                world, self.plant, noise=noise, rng=int(noise_seed), errors=world_errors
            )
            yield (
                controller,
                dream,
                self.task,  # they test the stop: on the task's own hold
                self.config,
                start,
                int(controller_seed),
                self.learning_task.hold.seconds,
            )

    def run(self) -> list[EpisodeSummary]:
        """Episodes until :attr:`solved` or ``config.max_episodes``."""
        while not self.solved and len(self.history) < self.config.max_episodes:
            self.episode()
        return self.history

    def episode(self) -> EpisodeSummary:
        """One closed-loop episode, then the model learns its transitions."""
        noise_seed = int(self.rng.integers(2**31))
        first = draw_start(self.task, self.plant, self.rng)
        noise = self.config.learning_noise
        dithered = self._dithered()
        push, dither = (0.0, noise) if dithered else (noise, 0.0)
        with _learning_noise(self.plant, push):
            self.plant.reset(first, seed=noise_seed)
            start = time.perf_counter()
            judge = self._episode_task()
            record = run_episode(
                self.controller,
                self.plant,
                judge,
                seconds=self.config.episode_seconds,
                start=first,
                until_decided=self.config.until_decided,
                dither=dither,
                rng=noise_seed,
            )
            control_s = time.perf_counter() - start
        lag = self.config.max_goal_lag
        on_time = lag is None or record.goal_time <= self.controller.reference_times[-1] + lag
        choice = getattr(self.controller, "last_start", None)
        choice_s = 0.0 if choice is None else choice.plan_s
        summary = EpisodeSummary(
            episode=len(self.history) + 1,
            success=bool(record.success and on_time),
            reached_goal=record.reached_goal,
            balanced=record.balanced,
            valid=record.valid,
            tracking_mse=record.tracking_mse,
            steps=len(record.actions),
            real_interaction_s=self.real_interaction_s + len(record.actions) * self.plant.dt,
            wall_s=0.0,
            act_ms=1e3 * (control_s - choice_s) / max(len(record.actions), 1),
            model_rfs=0,
            start_kind=None if choice is None else choice.kind,
            start_s=choice_s,
            replans=len(getattr(self.controller, "episode_replans", ())),
            diverged=bool(getattr(self.controller, "episode_diverged", False)),
            full_hold=judge is self.task,
            dithered=dithered,
            hold_spread=_finite(hold_spread(record, self.task, self.learning_task.hold.seconds)),
        )
        self.history.append(summary)
        previous = self.history[-2].successes_in_a_row if len(self.history) > 1 else 0
        summary.successes_in_a_row = previous + 1 if summary.success else 0
        summary.required_in_a_row = self.required_in_a_row()
        new = run_transitions(record.states, record.actions, valid=record.valid)
        # The imagined episodes judge the controller learning would return: its model has
        # learned this episode, or, holding a stop's window back (verify_frozen), not.
        if self.config.verify_frozen:
            self._confirm(summary, self.controller)
            self._learn(new)
        else:
            # the calibration dreams with the controller that ran the success, as it ran it
            # (copied only when the stop rule is about to dream)
            ran = self.controller
            if self.config.imagined_calibration and self._stable():
                ran = copy.deepcopy(self.controller)
            self._learn(new)
            self._confirm(summary, ran)
        summary.model_rfs = model_size(self.model)
        summary.pending_steps = len(self.pending)
        summary.wall_s = time.perf_counter() - start
        summary.stop = self.solved
        self.last_record = record
        if self.checkpoint_dir is not None:
            self.save_checkpoint(self.checkpoint_dir)
        if self.callback is not None:
            self.callback(self, summary, record)
        return summary

    def _dithered(self) -> bool:
        """Whether this episode's learning noise is a dither (``config.learning_dither``, or
        ``config.dither_steady`` and the steady action the model says the goal needs)."""
        threshold = self.config.dither_steady
        if self.config.learning_dither or threshold is None:
            return self.config.learning_dither
        regulator = self.controller.goal_regulator()
        return regulator is not None and regulator.steady_fraction_ >= threshold

    def _real(self) -> TransitionBuffer:
        """Every real transition the learner holds, learned or held back."""
        real = TransitionBuffer.empty(*self.data.dims)
        for part in (self.data, self.pending):
            real.extend(part.states, part.actions, part.next_states)
        return real

    def sibling(self, rng: np.random.Generator | int | None = None) -> ForwardModel:
        """Another model the real transitions allow: the model's construction (its
        ``unfitted()``) taught a bootstrap resample of every real transition, then replayed
        ``config.replay_passes`` times, as the model is.  A model that cannot be rebuilt (one
        without ``unfitted``, e.g. a true model) is its own sibling.  ``rng`` draws the
        resample and the replays' order (default: the learner's generator)."""
        rng = self.rng if rng is None else as_rng(rng)
        real = self._real()
        unfitted = getattr(self.model, "unfitted", None)
        if unfitted is None or not len(real):
            return self.model
        pick = rng.integers(len(real), size=len(real))
        sample = TransitionBuffer(real.states[pick], real.actions[pick], real.next_states[pick])
        model = unfitted()
        learn_transitions(
            model,
            TransitionBuffer.empty(*real.dims),
            sample,
            replay_passes=self.config.replay_passes,
            rng=rng,
        )
        return model

    def dream_errors(self, model: ForwardModel | None = None) -> ModelErrors | None:
        """The errors the imagined episodes add (``config.imagined_errors``): those of
        ``model`` (default: the controller's) on every real transition, learned or held back."""
        if not self.config.imagined_errors:
            return None
        real = self._real()
        if not len(real):
            return None
        model = self.model if model is None else model
        errors = model_errors(model, real.states, real.actions, real.next_states)
        half_range = (np.asarray(self.plant.action_high) - self.plant.action_low) / 2
        return ModelErrors(
            states=real.states,
            actions=real.actions,
            errors=errors,
            weights=self.task.weights,
            action_weights=1.0 / half_range,
        )

    def _confirm(self, summary: EpisodeSummary, ran: Controller) -> None:
        """Run the stop rule's imagined episodes after a stable run of successes (``ran``:
        the controller, with its model, that ran the last episode)."""
        n = self.config.imagined_episodes
        if n and self._stable():
            allowed = n - self._imagined_needed()
            errors = self.dream_errors()
            if errors is not None:
                summary.model_error_rms = np.sqrt(np.mean(errors.errors**2, axis=0)).tolist()
            dreams = self.imagine(n, errors=errors, allowed_failures=allowed)
            summary.imagined_success = dreams.successes / dreams.episodes
            summary.imagined_run, summary.imagined_wins = dreams.episodes, dreams.successes
            passed = dreams.failures <= allowed
            if self.config.imagined_siblings and passed:
                dreams = self.imagine(n, allowed_failures=allowed, siblings=True)
                summary.sibling_run, summary.sibling_wins = dreams.episodes, dreams.successes
                passed = dreams.failures <= allowed
            if self.config.imagined_calibration and passed and summary.hold_spread is not None:
                dreams = self.imagine(n, until_wider=summary.hold_spread, controller=ran)
                summary.calibration_run = dreams.episodes
                summary.calibration_wins = dreams.successes
                summary.calibration_spread = dreams.widest_spread

    def _episode_task(self) -> Task:
        """The task the next episode is judged by: the learning task, but (``full_hold_stop``)
        the task itself once the successes in a row (on the model as it is, with
        ``verify_frozen``) are one short of those the stop rule asks for, so that a stop is
        decided on the task's own hold."""
        if self.config.verify_frozen:
            streak = len(self.history) - self.model_episode
        else:
            streak = self.history[-1].successes_in_a_row if self.history else 0
        if self.config.full_hold_stop and streak >= self.required_in_a_row() - 1:
            return self.task
        return self.learning_task

    def _learn(self, new: TransitionBuffer) -> None:
        """The model learns the last episode's transitions, or (``config.verify_frozen``) holds
        them back: a success's while its window is not full, and those of the episode that
        stopped learning (the controller that stops is the one that passed)."""
        self.pending.extend(new.states, new.actions, new.next_states)
        window_open = len(self.history) - self.model_episode < self.required_in_a_row()
        passing = self.history[-1].success and window_open
        if self.config.verify_frozen and (passing or self.solved):
            return
        held, self.pending = self.pending, TransitionBuffer.empty(*self.pending.dims)
        learn_transitions(
            self.model, self.data, held, replay_passes=self.config.replay_passes, rng=self.rng
        )
        self.model_episode = len(self.history)

    def evidence(self) -> dict:
        """What the stop rule saw: the real episodes, the successes in a row it asked for, and
        the last imagined episodes, each success rate with its Wilson interval
        (:func:`~rompla.phases.evidence.success_interval`)."""
        config, history = self.config, self.history
        wins = sum(e.success for e in history)
        dreamt = [e for e in history if e.imagined_run]
        last = dreamt[-1] if dreamt else None
        imagined = None if last is None else success_interval(last.imagined_wins, last.imagined_run)
        siblings = None
        if last is not None and last.sibling_run:
            siblings = success_interval(last.sibling_wins, last.sibling_run)
        lows = [ci[0] for ci in (imagined, siblings) if ci is not None]
        return {
            # the lowest low end of the last imagined episodes' intervals: with 95 % confidence
            # the controller succeeds at least this often in the model and in its siblings
            # (None: none were run)
            "confidence": min(lows) if lows else None,
            "rule": {
                "successes_in_a_row": self.required_in_a_row(),
                "imagined_episodes": config.imagined_episodes,
                "imagined_success": config.imagined_success,
                "imagined_errors": config.imagined_errors,
                "imagined_siblings": config.imagined_siblings,
                "imagined_calibration": config.imagined_calibration,
            },
            "real": {
                "episodes": len(history),
                "successes": wins,
                "failures": len(history) - wins,
                "successes_in_a_row": history[-1].successes_in_a_row if history else 0,
                "interval": success_interval(wins, len(history)) if history else None,
                # the last episode's hold_spread over the learning hold (None: not reached)
                "hold_spread": history[-1].hold_spread if history else None,
            },
            "imagined": None
            if last is None
            else _dreams(last.episode, last.imagined_run, last.imagined_wins, imagined)
            | {"model_error_rms": last.model_error_rms},
            "siblings": None
            if siblings is None
            else _dreams(last.episode, last.sibling_run, last.sibling_wins, siblings),
            "calibration": None
            if last is None or not last.calibration_run
            else {
                "after_episode": last.episode,
                "episodes": last.calibration_run,
                "successes": last.calibration_wins,
                "widest_hold_spread": last.calibration_spread,
                "real_hold_spread": last.hold_spread,
            },
        }

    def summary(self) -> dict:
        return {
            "success": self.solved,
            "verdict": self.verdict,
            "evidence": self.evidence(),
            "episodes": len(self.history),
            "real_interaction_s": self.real_interaction_s,
            "wall_s": sum(e.wall_s for e in self.history),
            "per_episode": [asdict(e) for e in self.history],
        }

    def save_checkpoint(self, directory: str | os.PathLike) -> None:
        """Model, reference, history, and the RNGs of noise and GA after the last episode."""
        save_checkpoint(
            directory,
            kind="phase2",
            task=self.task.name,
            step=len(self.history),
            model=self.model,
            arrays={
                **_library_arrays(self.controller.library),
                **self.data.arrays(),
                **self.pending.arrays(prefix=PENDING),
            },
            rng=self.rng,
            payload={
                "history": [asdict(e) for e in self.history],
                "controller_rng": self.controller.rng.bit_generator.state,
                "model_episode": self.model_episode,
            },
        )

    @classmethod
    def resume(
        cls,
        directory: str | os.PathLike,
        plant: Plant,
        task: Task,
        *,
        config: Phase2Config,
        callback: EpisodeCallback | None = None,
        executor: Executor | None = None,
    ) -> ClosedLoopLearner:
        """Continue the phase-2 run checkpointed in ``directory``.

        Raises:
            FileNotFoundError: no checkpoint there.
            ValueError: a checkpoint of another kind or task, or one without a model.
        """
        saved = load_checkpoint(directory, kind="phase2", task=task.name, load_model=LWPRModel.load)
        if saved.model is None:
            raise ValueError(f"the phase-2 checkpoint in {directory} holds no model")
        rng = np.random.default_rng()
        rng.bit_generator.state = saved.payload["controller_rng"]
        first, *library = _library_of(saved.arrays)
        controller = Controller.for_plant(
            saved.model,
            plant,
            task,
            first.times,
            first.states,
            config=config.mpc,
            rng=rng,
            replan=config.replan,
            library=library,
        )
        learner = cls(
            plant,
            task,
            controller,
            config=config,
            rng=0,
            callback=callback,
            checkpoint_dir=directory,
            executor=executor,
        )
        learner.rng.bit_generator.state = saved.rng_state
        learner.history = [EpisodeSummary(**e) for e in saved.payload["history"]]
        learner.data = TransitionBuffer.from_arrays(saved.arrays)
        # checkpoints from before verify_frozen learned every episode at once
        learner.model_episode = saved.payload.get("model_episode", len(learner.history))
        if PENDING + "states" in saved.arrays:
            learner.pending = TransitionBuffer.from_arrays(saved.arrays, prefix=PENDING)
        return learner


def _dream(
    controller: Controller,
    dream: ModelPlant,
    task: Task,
    config: Phase2Config,
    start: np.ndarray,
    controller_seed: int,
    spread_seconds: float | None,
) -> tuple[bool, float | None]:
    """Whether a copy of ``controller``, its GA seeded with ``controller_seed``, succeeds in an
    episode on ``dream`` from ``start``, and its :func:`hold_spread` over ``spread_seconds``
    (a job: all it needs comes in its arguments)."""
    record = run_episode(
        seeded_copy(controller, controller_seed),
        dream,
        task,
        seconds=config.episode_seconds,
        start=start,
        until_decided=config.until_decided,
    )
    return bool(record.success), _finite(hold_spread(record, task, spread_seconds))


def _finite(value: float) -> float | None:
    return float(value) if np.isfinite(value) else None


def _dreams(after: int, run: int, wins: int, interval: tuple[float, float]) -> dict:
    """One set of a stop rule's imagined episodes, as the evidence reports it."""
    return {"after_episode": after, "episodes": run, "successes": wins, "interval": interval}


def _learning_task(task: Task, config: Phase2Config) -> Task:
    """``task`` as learning episodes judge it: its hold cut to ``config.success_hold``."""
    hold = config.success_hold
    if hold is None or not config.until_decided or not task.hold.names:
        return task
    if task.hold.seconds is not None and task.hold.seconds <= hold:
        return task
    return replace(task, hold=replace(task.hold, seconds=hold))


def _library_arrays(library: list[Reference]) -> dict[str, np.ndarray]:
    """The references as a checkpoint's arrays: the first as ``reference_times/_states``."""
    first, *others = library
    return {
        "reference_times": first.times,
        "reference_states": first.states,
        **references_to_arrays(others),
    }


def _library_of(arrays: dict[str, np.ndarray]) -> list[Reference]:
    """Inverse of :func:`_library_arrays`."""
    first = Reference(arrays["reference_times"], arrays["reference_states"])
    return [first, *references_from_arrays(arrays)]


@contextmanager
def _learning_noise(plant: Plant, force_std: float | tuple[float, ...]) -> Iterator[None]:
    """The plant under the learning noise for one episode, its own noise restored afterwards.

    Noise is optional in the plant interface: a plant without ``set_noise`` runs as it is
    (``ClosedLoopLearner`` refuses a learning noise for it).
    """
    if not hasattr(plant, "set_noise"):
        yield
        return
    own = plant.noise
    plant.set_noise(ProcessNoise(force_std=force_std))
    try:
        yield
    finally:
        plant.set_noise(own)
