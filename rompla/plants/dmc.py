"""dm_control suite tasks as rompla plants, and the suite's own score for a learned controller.

A :class:`DmControlPlant` steps the environment's own ``MjData``: ``plant.step`` advances exactly
what ``env.step`` would (dm_control's ``Physics.step`` is ``mj_step``, ``n_sub_steps`` times, for
the suite's RK4 models), without the episode's time limit, so that learning can run as long as it
needs.  The learner sees only the plant; :func:`suite_score` then runs the learned controller in
fresh environments through ``env.step`` and sums the suite's own reward.

Rendering is not needed here, so ``MUJOCO_GL`` defaults to ``disable`` before dm_control is first
imported (set it to ``egl`` or ``osmesa`` yourself to render).
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rompla.plants.base import ProcessNoise
from rompla.plants.mujoco_plant import MujocoPlant, StateVariable
from rompla.tasks.task import Task
from rompla.utils import wrap_angles

__all__ = [
    "PREFIX",
    "SUITE_GOALS",
    "DmControlPlant",
    "SuiteGoal",
    "load_suite_task",
    "make_suite",
    "suite_plant",
    "suite_score",
]

#: Task names ``dmc:<domain>-<task>`` (``-`` between domain and task, ``_`` inside names).
PREFIX = "dmc:"


def load_environment(domain: str, task: str, *, seed: int | None = None):
    """``dm_control.suite.load(domain, task)`` with the task's generator seeded.

    Raises:
        ValueError: no such suite task.
    """
    return _suite(domain, task).load(domain, task, task_kwargs={"random": seed})


def _suite(domain: str, task: str):
    """``dm_control.suite``, once ``(domain, task)`` is known to be one of its tasks."""
    os.environ.setdefault("MUJOCO_GL", "disable")
    from dm_control import suite

    if (domain, task) not in suite.ALL_TASKS:
        known = ", ".join(f"{d}-{t}" for d, t in suite.ALL_TASKS)
        raise ValueError(f"dm_control has no task {domain!r}/{task!r}; known: {known}")
    return suite


class DmControlPlant(MujocoPlant):
    """A dm_control suite task as a :class:`~rompla.plants.base.Plant`.

    The state is read from the environment's physics by named scalar joints (default: each
    joint's position, then each velocity; unlimited hinges are periodic), the action bounds from
    the actuators' ``ctrlrange`` (the suite's action spec), the valid region from the joints'
    ranges, and the control period is the environment's ``control_timestep()``.

    Args:
        domain, task: the suite task, e.g. ``("cartpole", "swingup")``.
        state: the state variables, in order (default: all scalar joints).
        seed: seeds the environment's initial-state distribution (:meth:`initial_state`).
        noise: process noise (off by default); force noise needs joint actuators.
        rng: seed or generator for the noise.
        nthread: threads for batched rollouts.

    Raises:
        ValueError: no such suite task, or a model whose joints are not all hinges and slides
            (give ``state`` then), or whose actuators have no ``ctrlrange``.
    """

    def __init__(
        self,
        domain: str,
        task: str,
        *,
        state: Sequence[StateVariable] | None = None,
        seed: int | None = None,
        noise: ProcessNoise | None = None,
        rng: np.random.Generator | int | None = None,
        nthread: int | None = None,
    ) -> None:
        env = load_environment(domain, task, seed=seed)
        physics = env.physics
        sub_steps = env.control_timestep() / physics.timestep()
        super().__init__(
            physics.model.ptr,
            state=state,
            frame_skip=round(sub_steps),
            noise=noise,
            rng=rng,
            nthread=nthread,
            data=physics.data.ptr,
        )
        self.env = env
        self.domain, self.task_name = domain, task

    @property
    def name(self) -> str:
        """``dmc:<domain>-<task>``."""
        return f"{PREFIX}{self.domain}-{self.task_name}"

    def initial_state(self) -> np.ndarray:
        """Reset the environment, which draws its own initial state, and return that state."""
        self.env.reset()
        return self.state

    def reset(self, state: np.ndarray | None = None, *, seed: int | None = None) -> np.ndarray:
        """Put the plant in ``state``, or (None) in the suite's own initial-state draw.

        Args:
            state: shape (nx,); must lie in the valid region.
            seed: reseeds the process-noise generator, and the suite's generator when it draws
                the start: the draw is then the one a fresh environment seeded so makes
                (:func:`load_environment`, :func:`suite_score`).

        Raises:
            ValueError: as :meth:`PlantBase.reset`.
        """
        if state is None:
            if seed is not None:
                self.env.task.random.seed(seed)
            state = self.initial_state()
        return super().reset(state, seed=seed)

    def state_of(self, physics) -> np.ndarray:
        """The state (nx,) of another environment's physics of the same model."""
        return self.state_from(physics.data.qpos, physics.data.qvel)


@dataclass(frozen=True)
class SuiteGoal:
    """What the suite's reward asks for, as a goal box (the suite gives rewards, not goals).

    Attributes:
        goal: the goal state, in the plant's default state order.
        tolerance: half-widths of the goal box.
        velocity_bound: the sampling box's half-width in each velocity, for the planner.
        horizon: task horizon, s.
    """

    goal: tuple[float, ...]
    tolerance: tuple[float, ...]
    velocity_bound: tuple[float, ...]
    horizon: float = 10.0


#: Goals of the suite tasks rompla knows, keyed ``(domain, task)``; other tasks take a goal
#: from the user (:func:`make_suite`).
SUITE_GOALS: dict[tuple[str, str], SuiteGoal] = {
    # State (slider, hinge_1, slider_dot, hinge_1_dot); the reward peaks upright at the centre.
    ("cartpole", "swingup"): SuiteGoal(
        goal=(0.0, 0.0, 0.0, 0.0),
        tolerance=(0.3, 0.2, 0.5, 1.0),
        velocity_bound=(5.0, 10.0),
    ),
    # State (hinge, hinge_dot); the reward is 1 within 30 degrees of upright.
    ("pendulum", "swingup"): SuiteGoal(
        goal=(0.0, 0.0), tolerance=(0.3, 1.0), velocity_bound=(10.0,)
    ),
    # State (shoulder, elbow, shoulder_dot, elbow_dot); both links point up at zero angles,
    # and the reward asks for the tip within 0.2 m of the target above.
    ("acrobot", "swingup"): SuiteGoal(
        goal=(0.0, 0.0, 0.0, 0.0),
        tolerance=(0.2, 0.2, 1.0, 1.0),
        velocity_bound=(10.0, 20.0),
    ),
    # State (slider, hinge_1, hinge_2, slider_dot, hinge_1_dot, hinge_2_dot); hinge_2 is the
    # second pole's angle to the first, so upright in line is zero.
    ("cartpole", "two_poles"): SuiteGoal(
        goal=(0.0,) * 6,
        tolerance=(0.3, 0.2, 0.2, 0.5, 1.0, 1.0),
        velocity_bound=(5.0, 10.0, 20.0),
    ),
}


def parse_name(name: str) -> tuple[str, str]:
    """``"dmc:cartpole-swingup"`` -> ``("cartpole", "swingup")``; ValueError if malformed."""
    if not name.startswith(PREFIX) or name.count("-") != 1:
        raise ValueError(f"dm_control task names look like 'dmc:<domain>-<task>', got {name!r}")
    domain, task = name[len(PREFIX) :].split("-")
    return domain, task


def make_suite(
    name: str,
    *,
    goal: SuiteGoal | None = None,
    seed: int = 0,
    noise: ProcessNoise | None = None,
    rng: np.random.Generator | int | None = None,
) -> tuple[DmControlPlant, Task]:
    """A dm_control plant and its task: start = the environment's initial state for ``seed``;
    episodes start in the suite's own draw (:attr:`Task.plant_start`).

    Args:
        name: ``dmc:<domain>-<task>``.
        goal: the goal box (default: :data:`SUITE_GOALS`).
        seed: seeds the initial-state draw.
        noise, rng: the plant's process noise and its generator.

    Raises:
        ValueError: malformed name, unknown suite task, or no goal known for it.
    """
    plant = suite_plant(name, seed=seed, noise=noise, rng=rng)
    goal = goal or SUITE_GOALS.get((plant.domain, plant.task_name))
    if goal is None:
        raise ValueError(_no_goal(name, plant))
    n = plant.state_dim
    if len(goal.goal) != n or len(goal.tolerance) != n:
        raise ValueError(
            f"{name} has {n} state dimensions: {plant.state_names}; the goal has "
            f"{len(goal.goal)} and its tolerance {len(goal.tolerance)}"
        )
    is_pos = np.array([v.kind == "pos" for v in plant.variables])
    if len(goal.velocity_bound) != int((~is_pos).sum()):
        raise ValueError(f"velocity_bound needs one value per velocity of {plant.state_names}")
    high = plant.state_high.copy()
    high[~is_pos] = goal.velocity_bound
    if not np.all(np.isfinite(high)):
        raise ValueError(f"{name}: every position needs a joint range or to be an angle")
    low = np.where(is_pos, plant.state_low, -high)
    task = Task(
        name=name,
        state_names=plant.state_names,
        start=plant.initial_state(),
        goal=goal.goal,
        tolerance=goal.tolerance,
        weights=2.0 / (high - low),
        sample_low=low,
        sample_high=high,
        periodic=plant.periodic,
        horizon=goal.horizon,
        plant_start=True,
    )
    return plant, task


def suite_plant(
    name: str,
    *,
    seed: int = 0,
    noise: ProcessNoise | None = None,
    rng: np.random.Generator | int | None = None,
) -> DmControlPlant:
    """The plant of the suite task ``name`` (``dmc:<domain>-<task>``), whether or not rompla
    knows a goal for it.

    Raises:
        ValueError: malformed name, or no such suite task.
    """
    domain, task_name = parse_name(name)
    _suite(domain, task_name)
    return DmControlPlant(domain, task_name, seed=seed, noise=noise, rng=rng)


def load_suite_task(
    name: str,
    path: str | os.PathLike,
    *,
    seed: int = 0,
    noise: ProcessNoise | None = None,
    rng: np.random.Generator | int | None = None,
) -> tuple[DmControlPlant, Task, dict | None]:
    """A suite task with its goal from a TOML task file: the plant, the task and the file's
    ``[settings]`` table (None without one).

    The file has the layout of :func:`rompla.tasks.task_file.load_task`'s, states named as the
    plant names them, without ``start`` or ``name``: the task starts in the suite's own draw
    (:attr:`Task.plant_start`) and is named ``name``.

    Raises:
        FileNotFoundError: no such file.
        ValueError: a malformed name, no such suite task, or a bad field (named).
    """
    from rompla.tasks.task_file import load_task

    plant = suite_plant(name, seed=seed, noise=noise, rng=rng)
    task, settings = load_task(path, plant, start=plant.initial_state(), name=name)
    return plant, task, settings


def _no_goal(name: str, plant: DmControlPlant) -> str:
    """What a user writes to give the suite task ``name`` a goal."""
    names = plant.state_names
    example = "{" + ", ".join(f"{n} = ..." for n in names) + "}"
    known = sorted(f"{PREFIX}{d}-{t}" for d, t in SUITE_GOALS)
    return (
        f"rompla knows no goal for {name} (it knows {known}). Give one in a task file, "
        f"`rompla learn {name} --task goal.toml`, with goal = {example}, and tolerance, "
        f"sample_low and sample_high likewise, and horizon (s); states {list(names)}. "
        f"From Python, pass make_suite(name, goal=SuiteGoal(...))."
    )


def suite_score(controller, plant: DmControlPlant, *, episodes: int = 10, seed: int = 0) -> dict:
    """Run ``controller`` for whole suite episodes and sum the suite's own reward.

    Each episode is a fresh environment (its initial state drawn by the suite, seeded
    ``seed + i``) stepped through ``env.step`` until the suite ends it (1000 steps for the
    benchmarking tasks); the controller sees the state as the plant reads it.

    Returns:
        ``mean_return``, ``std_return``, ``returns``, ``episodes``, ``episode_steps``.
    """
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    returns, steps = [], []
    for i in range(episodes):
        env = load_environment(plant.domain, plant.task_name, seed=seed + i)
        step = env.reset()
        controller.reset(wrap_angles(plant.state_of(env.physics), plant.periodic))
        total, n = 0.0, 0
        while not step.last():
            action = controller.act(wrap_angles(plant.state_of(env.physics), plant.periodic))
            step = env.step(action)
            total += float(step.reward)
            n += 1
        returns.append(total)
        steps.append(n)
    return {
        "mean_return": float(np.mean(returns)),
        "std_return": float(np.std(returns)),
        "returns": returns,
        "episodes": episodes,
        "episode_steps": steps,
    }
