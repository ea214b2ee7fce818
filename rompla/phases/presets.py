"""Per-task settings of the learners: the numbers that depend on the system, kept in one place."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

from rompla.control.galmpc import GALMPCConfig
from rompla.learning.model import ModelStructure
from rompla.phases.closed_loop import Phase2Config
from rompla.phases.kipla import KiPLAConfig
from rompla.planning.blind_rrt import BlindRRTConfig

__all__ = ["PRESETS", "Preset", "preset"]


@dataclass(frozen=True)
class Preset:
    """Learner settings for one task.

    Attributes:
        lwpr: keyword arguments of the forward model's LWPR (``init_D`` in units of the task's
            sampling half-widths).
        kipla: the phase-1 loop and planner options.
        structure: the model structure used unless the paper's plain model is asked for
            (``None``: the plain model).
        phase2: closed-loop learning options.
    """

    lwpr: dict = field(default_factory=dict)
    kipla: KiPLAConfig = field(default_factory=KiPLAConfig)
    structure: ModelStructure | None = None
    phase2: Phase2Config = field(default_factory=Phase2Config)


_LWPR = {"init_D": 5.0, "init_alpha": 50.0, "w_gen": 0.2, "diag_only": True}

_CARTPOLE = Preset(
    lwpr=_LWPR,
    kipla=KiPLAConfig(
        max_iterations=150,
        match_tolerance=0.15,
        replay_passes=2,
        # Of five plans the one through where the model is surest is executed: it runs where
        # the model has data, so it is the likeliest to execute as planned.
        plans_per_iteration=5,
        plan_selection="confident",
        # Goal-biased selection aims at a random point of the goal box, not its centre, and
        # 16 expansions share each model call (see `rompla bench planner`).
        planner=BlindRRTConfig(
            n_candidates=10,
            hold_steps=5,
            max_nodes=4000,
            goal_bias=0.2,
            goal_region=True,
            batch_size=16,
        ),
    ),
    # The cart's accelerations do not depend on where it is on the rail (nor, but for the
    # 0.5 mN friction, on its speed), and positions are integrals of velocities.
    structure=ModelStructure(inputs=(0, 1), kinematic=((0, 1), (3, 2))),
    phase2=Phase2Config(
        # Five stable successes in a row: fewer can pass by luck with a controller that then
        # fails under noise.
        max_episodes=25,
        episode_seconds=10.0,
        stable_episodes=5,
        learning_noise=1.0,
        replay_passes=2,
        mpc=GALMPCConfig(mode="horizon", K=0.0),
    ),
)

# dm_control's cart-pole: the settings above in its units (10 ms control period, state
# (x, theta, x_dot, theta_dot), actions in [-1, 1] x 10 N), and what its benchmark rewards.
_DMC_CARTPOLE = replace(
    _CARTPOLE,
    # One plan per iteration: with several, phase 1 picks faster swing-ups than the early
    # models can track in phase 2.
    kipla=replace(
        _CARTPOLE.kipla,
        plans_per_iteration=1,
        plan_selection="shortest",
        planner=replace(_CARTPOLE.kipla.planner, hold_steps=10),
    ),
    structure=ModelStructure(inputs=(1, 3), kinematic=((0, 2), (1, 3))),
    # Episodes of 5 s (a swing-up and 3 s of balancing) and three stable successes: the suite's
    # benchmark counts environment steps.  The GA runs three generations a step: with fewer the
    # controller often falls short of the top and swings once more, an episode that ends
    # balanced but late and so counts as a failure (max_goal_lag).
    phase2=replace(
        _CARTPOLE.phase2,
        episode_seconds=5.0,
        stable_episodes=3,
        learning_noise=0.1,
        max_goal_lag=0.5,
        mpc=replace(
            _CARTPOLE.phase2.mpc,
            block_steps=10,
            horizon_ga=replace(_CARTPOLE.phase2.mpc.horizon_ga, max_generations=3),
        ),
    ),
)

PRESETS: dict[str, Preset] = {
    "cartpole-swingup": _CARTPOLE,
    "dmc:cartpole-swingup": _DMC_CARTPOLE,
    "mountain-car": Preset(
        lwpr=_LWPR,
        kipla=KiPLAConfig(
            max_iterations=60,
            match_tolerance=0.15,
            replay_passes=1,
            planner=BlindRRTConfig(n_candidates=10, hold_steps=10, max_nodes=1000, goal_bias=0.05),
        ),
        # The flag needs no holding; an episode is long enough for the car to pump up to it.
        phase2=Phase2Config(
            max_episodes=10,
            episode_seconds=200.0,
            mpc=GALMPCConfig(mode="horizon", K=0.0, horizon_blocks=10, block_steps=10),
        ),
    ),
}


def preset(task: str) -> Preset:
    """The preset of ``task``, or of the longest preset name it extends (``cartpole-swingup-right``
    uses ``cartpole-swingup``'s); the defaults for a task without one."""
    family = [name for name in PRESETS if task == name or task.startswith(name + "-")]
    return PRESETS[max(family, key=len)] if family else Preset()
