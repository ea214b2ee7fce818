"""The learners' settings, derived from what a plant and its task say, never from a task's name.

:func:`derive_settings` reads the control period ``dt``, the action bounds, the task's horizon
and sampling box, and (for MJCF plants) the model's structure (:mod:`rompla.learning.structure`).
Its rules, each in a sentence (the findings behind them are in ``docs/design-notes.md``):

- an action is held (planning, GAL-MPC's blocks) a hundredth of the horizon, at least a period;
- a phase-1 execution that matched its plan but ended just outside the goal goes on by a plan
  from where it ended (two at most); phase 1 executes the shortest of five plans;
- phase 1 executes its plans open loop, with feedback around them where two or more hinged
  links are in series (:func:`~rompla.learning.structure.hinges_in_series`);
- GAL-MPC's GA, warm-started from step to step, runs thirty generations per held action and
  per action dimension (six a control step on the paper's cart-pole);
- a phase-2 episode ends once its outcome is decided (the hold broke, or it passed); a learning
  episode's hold lasts three tenths of the task's horizon, and only the stop rule's imagined
  episodes judge the task's own;
- angles enter the model as their sine and cosine where the MJCF says only the rotation acts;
- phase 2 stops after a real success (three in a row once an episode failed) that twenty noisy
  episodes in the learned model, its local bias added, and twenty in sibling models confirm;
- phase 2's model makes ten passes over all its transitions after each episode, and learns under
  a force disturbance of a tenth of each actuator's half-range;
- a held goal needing a quarter of the half-range steadily (the model says: an arm against
  gravity) learns under a dither; GAL-MPC adds LQR feedback, integral action, a feedback hold;
- budgets scale with the problem: planner nodes with the held actions a horizon spans, KiPLA
  iterations and phase-2 episodes with the model's input dimension;
- a controller reset away from its references regulates if the model says it can, else re-plans;
- everything else is in normalised units (sampling half-widths, the task's weighted metric).

Explicit settings (:class:`Settings`, a JSON or TOML file: :func:`load_settings`) replace them;
``rompla learn`` writes the settings it used to ``settings.json``.
"""

from __future__ import annotations

import json
import os
import sys
from dataclasses import asdict, dataclass, field, fields, replace
from pathlib import Path

import numpy as np

from rompla.control.galmpc import GALMPCConfig
from rompla.control.replanning import ReplanConfig
from rompla.control.tracking import TrackingConfig
from rompla.learning.model import ModelStructure
from rompla.learning.structure import derive_structure, hinges_in_series
from rompla.phases.closed_loop import Phase2Config
from rompla.phases.kipla import KiPLAConfig
from rompla.planning.blind_rrt import BlindRRTConfig
from rompla.plants.base import Plant
from rompla.tasks.task import Task

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["Settings", "derive_settings", "load_settings"]

# Fractions behind the derived settings (see the module docstring).
HOLD_FRACTION_OF_HORIZON = 0.01
SUCCESS_HOLD_FRACTION_OF_HORIZON = 0.3
NOISE_FRACTION_OF_ACTION = 0.1
NODES_PER_HOLD = 40
ITERATIONS_PER_INPUT = 30
EPISODES_PER_INPUT = 5
MATCH_TOLERANCE = 0.15
REPLAN_ATTEMPTS = 3
GA_GENERATIONS_PER_HOLD = 30
FINISHES = 2
PHASE2_REPLAY_PASSES = 10
IMAGINED_EPISODES = 20
STEADY_GOAL_FRACTION = 0.25
SUCCESSES_AFTER_FAILURE = 3


@dataclass(frozen=True)
class Settings:
    """All settings of one learning run.

    Attributes:
        lwpr: keyword arguments of the forward model's LWPR (``init_D`` in units of the task's
            sampling half-widths).
        kipla: the phase-1 loop and planner options.
        structure: the model structure (None: the paper's plain model).
        phase2: closed-loop learning options.
    """

    lwpr: dict = field(default_factory=dict)
    kipla: KiPLAConfig = field(default_factory=KiPLAConfig)
    structure: ModelStructure | None = None
    phase2: Phase2Config = field(default_factory=Phase2Config)

    def to_dict(self) -> dict:
        """JSON-ready; :meth:`from_dict` inverts it."""
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict, *, base: Settings | None = None) -> Settings:
        """Settings from nested dicts (a settings file); a field it leaves out keeps its value
        in ``base`` (e.g. the derived settings), or its default without one.

        Raises:
            ValueError: an unknown or malformed field, named with its path.
        """
        _check_fields(cls, data, "settings")
        if base is not None:
            data = _merged(base.to_dict(), data)
        kipla = dict(data.get("kipla", {}))
        _check_fields(KiPLAConfig, kipla, "settings.kipla")
        if "planner" in kipla:
            kipla["planner"] = _build(BlindRRTConfig, kipla["planner"], "settings.kipla.planner")
        if "tracking" in kipla:
            kipla["tracking"] = _build(TrackingConfig, kipla["tracking"], "settings.kipla.tracking")
        phase2 = dict(data.get("phase2", {}))
        _check_fields(Phase2Config, phase2, "settings.phase2")
        if "mpc" in phase2:
            phase2["mpc"] = _mpc(phase2["mpc"])
        if isinstance(phase2.get("replan"), dict):
            replan = dict(phase2["replan"])
            if "planner" in replan:
                where = "settings.phase2.replan.planner"
                replan["planner"] = _build(BlindRRTConfig, replan["planner"], where)
            phase2["replan"] = _build(ReplanConfig, replan, "settings.phase2.replan")
        structure = data.get("structure")
        return cls(
            lwpr=dict(data.get("lwpr", {})),
            kipla=_build(KiPLAConfig, kipla, "settings.kipla"),
            structure=None
            if structure is None
            else _build(ModelStructure, structure, "settings.structure"),
            phase2=_build(Phase2Config, phase2, "settings.phase2"),
        )


def derive_settings(plant: Plant, task: Task) -> Settings:
    """The settings for ``task`` on ``plant``, from what they say (see the module docstring)."""
    steps = max(1, round(HOLD_FRACTION_OF_HORIZON * task.horizon / plant.dt))
    holds_per_horizon = max(1, round(task.horizon / (steps * plant.dt)))
    inputs = plant.state_dim + plant.action_dim
    generations = max(1, round(GA_GENERATIONS_PER_HOLD / steps))
    # A tenth of each actuator's half-range (one number where they are all alike).
    noise = NOISE_FRACTION_OF_ACTION * (np.asarray(plant.action_high) - plant.action_low) / 2
    learning_noise = float(noise[0]) if np.all(noise == noise[0]) else tuple(noise.tolist())
    held = bool(task.hold.names)  # reaching the mountain car's flag holds nothing
    # Goal-biased selection aims at a random point of the goal box, not its centre, and 16
    # expansions share each model call (see `rompla bench planner`).
    planner = BlindRRTConfig(
        n_candidates=10,
        hold_steps=steps,
        max_nodes=NODES_PER_HOLD * holds_per_horizon,
        goal_bias=0.2,
        goal_region=True,
        batch_size=16,
    )
    return Settings(
        lwpr={"init_D": 5.0, "init_alpha": 50.0, "w_gen": 0.2, "diag_only": True},
        kipla=KiPLAConfig(
            max_iterations=ITERATIONS_PER_INPUT * inputs,
            match_tolerance=MATCH_TOLERANCE,
            replay_passes=2,
            # Of five plans the shortest that reaches the goal is executed.  The one through
            # where the model is surest ("confident") favoured long, pumping swing-ups once
            # the angle entered as its sine and cosine (docs/design-notes.md).
            plans_per_iteration=5,
            plan_selection="shortest",
            finishes=FINISHES,
            # A chain of links amplifies a nearly right model's small errors until no open-loop
            # execution matches; on one link, feedback ended phase 1 sooner with too little
            # data for phase 2 (docs/design-notes.md).
            execution="feedback" if hinges_in_series(plant) >= 2 else "open_loop",
            planner=planner,
        ),
        structure=derive_structure(plant, task),
        phase2=Phase2Config(
            max_episodes=EPISODES_PER_INPUT * inputs,
            episode_seconds=task.horizon,
            until_decided=True,
            # Balancing a pole the controller already holds teaches the model little: a
            # learning success holds for part of the horizon, and the dreams see the rest.
            success_hold=SUCCESS_HOLD_FRACTION_OF_HORIZON * task.horizon,
            full_hold_stop=False,
            # One real success, confirmed by noisy episodes imagined in the learned model,
            # costs one episode of interaction where three stable successes cost three.
            stable_episodes=1,
            imagined_episodes=IMAGINED_EPISODES,
            # A model judges its own controller kindly where it is wrong: the dreams add its
            # local bias, twenty more run in sibling models the data allow (which differ off
            # the data), and after a failure the real successes must form a run.
            imagined_errors=True,
            imagined_siblings=True,
            stable_after_failure=SUCCESSES_AFTER_FAILURE,
            # Tracking MSEs that differ by less than half the phase-1 match tolerance, squared,
            # differ by noise.
            mse_atol=(MATCH_TOLERANCE / 2) ** 2,
            # Noise is an optional capability of a plant: one without it learns without.
            learning_noise=learning_noise if hasattr(plant, "set_noise") else 0.0,
            # A goal held against a steady action (gravity on an arm) is held near a motor's
            # limit: there the dreams must not count the learning noise twice (a push the
            # model never saw is in its errors, and they push again); random action blocks
            # find the steady feedback only roughly and shake the hold; and a model a little
            # wrong about the steady action holds it off the goal without integral action.
            # Upright poles need none of it.
            dither_steady=STEADY_GOAL_FRACTION if held else None,
            # Ten passes over all the model's transitions (phase 1's too: ClosedLoopLearner's
            # ``learned``) after each episode: LWPR's incremental regressions converge slowly
            # along an input that varies little in its receptive field, as the pole's angle
            # does while it balances.  Passes cost computation, not interaction.
            replay_passes=PHASE2_REPLAY_PASSES,
            # The GA starts each step from the last step's generation, so the search an action
            # gets before it is applied grows with the steps it is held.  Ten generations a
            # hold missed the pole at the top of dm_control's swing-ups; fifteen left a light
            # cart with a strong motor reaching the goal but seldom balancing.  The genes are
            # blocks times actions, hence per action dimension.
            mpc=GALMPCConfig(
                mode="horizon",
                K=0.0,
                block_steps=steps,
                goal_feedback=held,
                goal_feedback_steady=STEADY_GOAL_FRACTION,
                goal_offset=held,
                goal_hold=held,
                horizon_ga=replace(
                    GALMPCConfig().horizon_ga,
                    max_generations=generations * plant.action_dim,
                ),
            ),
            # A start fits a reference as closely as an execution must match its plan in
            # phase 1; tracking diverged at three match tolerances off its reference point.
            replan=ReplanConfig(
                planner=planner,
                attempts=REPLAN_ATTEMPTS,
                fit_tolerance=MATCH_TOLERANCE,
                diverge_tolerance=3 * MATCH_TOLERANCE,
            ),
        ),
    )


def load_settings(path: str | os.PathLike, *, base: Settings | None = None) -> Settings:
    """Settings from a ``.json`` or ``.toml`` file (the layout of :meth:`Settings.to_dict`);
    fields it leaves out keep their value in ``base`` (see :meth:`Settings.from_dict`).

    Raises:
        FileNotFoundError: no such file.
        ValueError: not JSON/TOML, or a malformed field (named).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"settings file not found: {path}")
    try:
        if path.suffix == ".toml":
            data = tomllib.loads(path.read_text())
        else:
            data = json.loads(path.read_text())
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as err:
        raise ValueError(f"{path} is not a settings file: {err}") from err
    return Settings.from_dict(data, base=base)


def _merged(base: dict, override: dict) -> dict:
    """``base`` with ``override``'s values, tables merged field by field."""
    out = dict(base)
    for key, value in override.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merged(out[key], value)
        else:
            out[key] = value
    return out


def _check_fields(cls: type, data: object, where: str) -> None:
    if not isinstance(data, dict):
        raise ValueError(f"{where} must be a table of fields, got {data!r}")
    unknown = set(data) - {f.name for f in fields(cls)}
    if unknown:
        raise ValueError(f"unknown field(s) {sorted(unknown)} in {where}")


def _build(cls: type, data: dict, where: str):
    _check_fields(cls, data, where)
    values = {k: tuple(v) if isinstance(v, list) else v for k, v in data.items()}
    try:
        return cls(**values)
    except (TypeError, ValueError) as err:
        raise ValueError(f"{where}: {err}") from err


def _mpc(data: dict) -> GALMPCConfig:
    try:
        return GALMPCConfig.from_dict(data)
    except (TypeError, ValueError) as err:
        raise ValueError(f"settings.phase2.mpc: {err}") from err
