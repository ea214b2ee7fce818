"""RoMPLA end to end: the composer of phase 1 (KiPLA), smoothing and phase 2 (GAL-MPC)."""

from __future__ import annotations

import copy
import json
import os
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from rompla.control.controller import Controller
from rompla.control.smoothing import make_reference
from rompla.learning.model import ForwardModel, LWPRModel, model_size
from rompla.persistence import write_json
from rompla.phases.closed_loop import ClosedLoopLearner, EpisodeCallback, EpisodeSummary
from rompla.phases.kipla import IterationRecord, KiPLA
from rompla.phases.settings import Settings, derive_settings
from rompla.plants.base import Plant
from rompla.sweeps.executor import Executor
from rompla.tasks.task import Task
from rompla.viz.logger import Logger, NullLogger

__all__ = [
    "LearnResult",
    "learn",
    "learn_phase1",
    "load_model",
    "log_execution",
    "new_model",
    "write_json",
]


def new_model(
    plant: Plant, task: Task, *, settings: Settings | None = None, plain: bool = False
) -> LWPRModel:
    """An empty LWPR forward model with the settings' LWPR options and structure (default:
    :func:`derive_settings`); ``plain`` drops the structure for the paper's model of all state
    rates from all inputs."""
    settings = settings or derive_settings(plant, task)
    structure = None if plain else settings.structure
    return LWPRModel.for_task(plant, task, structure=structure, **settings.lwpr)


def load_model(path: str | os.PathLike) -> LWPRModel:
    """The model of a finished ``rompla learn`` run (``DIR/controller/model.npz``), of a
    phase-1 checkpoint (``DIR/phase1``), or a model file itself.

    Raises:
        FileNotFoundError: nothing of the kind at ``path``.
    """
    path = Path(path)
    for candidate in (path / "controller" / "model.npz", path / "model.npz"):
        if candidate.is_file():
            return LWPRModel.load(candidate)
    for folder in (path / "phase1", path):
        state = folder / "state.json"
        if state.is_file():
            model_file = json.loads(state.read_text()).get("model_file")
            if model_file:
                return LWPRModel.load(folder / model_file)
    if path.is_file():
        return LWPRModel.load(path)
    raise FileNotFoundError(f"no learned model in {path}")


def learn_phase1(
    plant: Plant,
    task: Task,
    *,
    model: ForwardModel | None = None,
    settings: Settings | None = None,
    seed: int = 0,
    out_dir: str | os.PathLike | None = None,
    resume: bool = False,
    logger: Logger | None = None,
    progress: bool = False,
) -> KiPLA:
    """Learn an open-loop swing-up (or any goal-reaching plan) from scratch with KiPLA.

    Args:
        plant, task: the system and what to do.
        model: the forward model to start from (default: :func:`new_model`).
        settings: the settings (default: :func:`derive_settings`); phase 1 uses ``kipla``
            and, for a new model, ``lwpr`` and ``structure``.
        seed: seeds planning and exploration.
        out_dir: writes ``settings.json`` and ``phase1.json`` there and checkpoints under
            ``phase1/`` after every iteration.
        resume: continue the run checkpointed in ``out_dir``.
        logger: receives every iteration (tree, plan, execution, errors).
        progress: print a progress bar.

    Returns:
        The finished :class:`~rompla.phases.kipla.KiPLA` (``solved``, ``history``, ``model``, ...).
    """
    settings = settings or derive_settings(plant, task)
    config = settings.kipla
    model = model or new_model(plant, task, settings=settings)
    if out_dir is not None:
        write_json(Path(out_dir) / "settings.json", settings.to_dict())
    logger = logger or NullLogger()
    checkpoints = None if out_dir is None else Path(out_dir) / "phase1"
    bar = _progress(config.max_iterations, f"phase 1 {task.name}") if progress else None

    def callback(kipla: KiPLA, record: IterationRecord, plan, execution) -> None:
        logger.log_kipla_iteration(record, plan, execution, task=task, dt=plant.dt)
        if bar is not None:
            bar.update(1)
            bar.set_postfix(
                err=f"{record.final_error:.3f}",
                rfs=record.model_rfs,
                real=f"{record.real_interaction_s:.0f}s",
                ok=record.success,
            )
        if out_dir is not None:
            write_json(Path(out_dir) / "phase1.json", kipla.summary())

    if resume:
        if out_dir is None:
            raise ValueError("resume needs the out_dir of the interrupted run")
        kipla = KiPLA.resume(checkpoints, plant, task, model, config=config, callback=callback)
        if bar is not None:
            bar.update(len(kipla.history))
    else:
        kipla = KiPLA(
            plant,
            task,
            model,
            config=config,
            rng=np.random.default_rng(seed),
            callback=callback,
            checkpoint_dir=checkpoints,
        )
    try:
        kipla.run()
    finally:
        if bar is not None:
            bar.close()
    if out_dir is not None:
        write_json(Path(out_dir) / "phase1.json", kipla.summary())
    if kipla.last_execution is not None:
        log_execution(logger, plant, kipla.last_execution.states, kipla.last_execution.actions)
    # A resumed, already finished phase 1 has its last execution but not its tree: the file of
    # the run that planned it stays.
    if out_dir is not None and kipla.last_plan is not None:
        save_last_plan(Path(out_dir) / "phase1_last.npz", kipla)
    return kipla


def save_last_plan(path: Path, kipla: KiPLA) -> None:
    """The last iteration's tree, plan and execution, for ``rompla plot``."""
    plan, execution = kipla.last_plan, kipla.last_execution
    tree = plan.tree
    np.savez(
        path,
        tree_states=tree.states,
        tree_parents=tree.parents,
        tree_edge_steps=tree.edge_steps,
        tree_edge_states=tree.edge_states,
        plan_states=plan.states,
        executed_states=execution.states,
        executed_actions=execution.actions,
        dt=kipla.plant.dt,
        state_names=np.array(kipla.task.state_names),
        action_names=np.array(kipla.plant.action_names),
        periodic=kipla.task.periodic,
    )


def log_execution(logger: Logger, plant: Plant, states: np.ndarray, actions: np.ndarray) -> None:
    """A run's state and action series (Fig. 12) and, for a MuJoCo plant, its animation
    (Fig. 13)."""
    times = np.arange(len(states)) * plant.dt
    logger.log_run(
        "plant",
        times,
        states,
        actions,
        state_names=plant.state_names,
        action_names=plant.action_names,
    )
    if hasattr(plant, "scene"):
        logger.log_scene("plant/animation", times, plant.scene(states))


def _progress(total: int, desc: str):
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit="it", leave=True)


@dataclass
class LearnResult:
    """What :func:`learn` returns: the controller and both phases' learners."""

    controller: Controller | None  # None when phase 1 found no solution
    kipla: KiPLA
    closed_loop: ClosedLoopLearner | None
    summary: dict
    phase1_model: ForwardModel | None = None  # a copy of the model as phase 1 left it


def learn(
    plant: Plant,
    task: Task,
    *,
    model: ForwardModel | None = None,
    settings: Settings | None = None,
    seed: int = 0,
    out_dir: str | os.PathLike | None = None,
    resume: bool = False,
    logger: Logger | None = None,
    progress: bool = False,
    on_episode: EpisodeCallback | None = None,
    executor: Executor | None = None,
) -> LearnResult:
    """RoMPLA from scratch (Fig. 3): phase 1, smoothing, phase 2; returns the controller.

    Args:
        plant, task: the system and the goal.
        model: a forward model to start from (e.g. one learned on another task); default an
            empty one (:func:`new_model`).
        settings: the settings of both phases (default: :func:`derive_settings`, from what
            the plant and the task say); written to ``settings.json`` in ``out_dir``.
        seed: seeds both phases.
        out_dir: writes ``phase1.json``, ``phase2.json``, ``summary.json`` and the
            ``controller/`` there, checkpointing both phases after every iteration/episode.
        resume: continue the run in ``out_dir`` (either phase).
        logger: receives trees, trajectories, episodes and error curves.
        progress: print progress bars.
        on_episode: called after every phase-2 episode with ``(learner, summary, record)``
            (e.g. a benchmark's learning curve).
        executor: where phase 2's imagined episodes run (:class:`ClosedLoopLearner`'s
            ``executor``; None: here, one after another); the result does not depend on it.
    """
    logger = logger or NullLogger()
    settings = settings or derive_settings(plant, task)
    phase2 = settings.phase2
    out = None if out_dir is None else Path(out_dir)
    start = time.perf_counter()
    phase2_dir = None if out is None else out / "phase2"
    resume_phase2 = resume and phase2_dir is not None and (phase2_dir / "state.json").is_file()
    kipla = learn_phase1(
        plant,
        task,
        model=model,
        settings=settings,
        seed=seed,
        out_dir=out_dir,
        resume=resume,
        logger=logger,
        progress=progress,
    )
    if not kipla.solved:
        summary = _summary(kipla, None, time.perf_counter() - start)
        if out is not None:
            write_json(out / "summary.json", summary)
        return LearnResult(None, kipla, None, summary)

    phase1_model = copy.deepcopy(kipla.model)
    bar = _progress(phase2.max_episodes, f"phase 2 {task.name}") if progress else None

    def callback(learner: ClosedLoopLearner, episode: EpisodeSummary, record) -> None:
        logger.log_phase2_episode(episode, record, task=task)
        if episode.start_kind in ("regulate", "plan", "no_plan"):
            choice, tracked = learner.controller.last_start, learner.controller.reference
            logger.log_replan(episode.episode, choice, tracked, task=task)
        if episode.replans:
            plans = learner.controller.episode_replans
            logger.log_replan_ahead(episode.episode, plans, task=task)
        if bar is not None:
            bar.update(1)
            bar.set_postfix(mse=f"{episode.tracking_mse:.4f}", ok=episode.success)
        if out is not None:
            write_json(out / "phase2.json", learner.summary())
        if on_episode is not None:
            on_episode(learner, episode, record)

    if resume_phase2:
        learner = ClosedLoopLearner.resume(
            phase2_dir, plant, task, config=phase2, callback=callback, executor=executor
        )
        if bar is not None:
            bar.update(len(learner.history))
    else:
        execution = kipla.last_execution
        if execution is None:
            raise ValueError(
                f"phase 1 in {out_dir} is solved, but its checkpoint holds no execution to start "
                "phase 2 from (it was written by an older rompla): learn phase 1 again"
            )
        times = plant.dt * np.arange(len(execution.states))
        reference = make_reference(times, execution.states, task, order=phase2.smoothing_order)
        logger.log_reference(times, execution.states, reference, task=task)
        controller = Controller.for_plant(
            kipla.model, plant, task, times, reference, config=phase2.mpc, rng=seed,
            replan=phase2.replan,
        )  # fmt: skip
        learner = ClosedLoopLearner(
            plant,
            task,
            controller,
            config=phase2,
            rng=seed + 1,
            callback=callback,
            checkpoint_dir=phase2_dir,
            learned=kipla.data,
            executor=executor,
        )
    try:
        learner.run()
    finally:
        if bar is not None:
            bar.close()
    if learner.last_record is not None:
        log_execution(logger, plant, learner.last_record.states, learner.last_record.actions)
    summary = _summary(kipla, learner, time.perf_counter() - start)
    if out is not None:
        learner.controller.save(out / "controller")
        write_json(out / "phase2.json", learner.summary())
        write_json(out / "summary.json", summary)
    return LearnResult(learner.controller, kipla, learner, summary, phase1_model)


def _summary(kipla: KiPLA, learner: ClosedLoopLearner | None, wall_s: float) -> dict:
    phase1_s = kipla.real_interaction_s
    phase2_s = 0.0 if learner is None else learner.real_interaction_s
    return {
        "task": kipla.task.name,
        "success": bool(kipla.solved and learner is not None and learner.solved),
        # "not verified": phase 2 succeeded, but its stop rule never passed
        "verdict": "not solved" if learner is None else learner.verdict,
        "evidence": None if learner is None else learner.evidence(),
        "phase1_success": kipla.solved,
        "phase2_success": bool(learner is not None and learner.solved),
        "real_interaction_s": phase1_s + phase2_s,
        "phase1_real_interaction_s": phase1_s,
        "phase2_real_interaction_s": phase2_s,
        "wall_s": wall_s,
        "phase1_iterations": len(kipla.history),
        "phase2_episodes": 0 if learner is None else len(learner.history),
        "model_rfs": model_size(kipla.model),
    }
