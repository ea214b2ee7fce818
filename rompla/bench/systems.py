"""``rompla bench systems``: drawn two-link systems, learned end to end with the defaults.

Four kinds, written as MJCF by :mod:`rompla.plants.builder`: pendubots (a motor at the shoulder
only) and acrobots (at the elbow only), both too weak to lift the arm straight up, swung up from
hanging and balanced; carts with two poles in series, swung up and balanced; and fully actuated
two-link arms raised from hanging to a drawn bent pose and held there.  Each system is checked
feasible with its true dynamics, learned with the derived settings and evaluated under a
force/torque noise of 10 % of each motor's limit, as :mod:`rompla.bench.generality` does for
cart-poles and pendulums (its machinery: rows, resumption, executors).
"""

from __future__ import annotations

import os
from collections.abc import Callable

import mujoco
import numpy as np

from rompla.bench import generality
from rompla.bench.generality import GRAVITY, HORIZON, fall_speed
from rompla.plants.builder import cart_double_pole_mjcf, two_link_mjcf
from rompla.plants.mujoco_plant import MujocoPlant
from rompla.sweeps.executor import Executor
from rompla.tasks.task import Task

__all__ = [
    "GRAVITY",
    "HORIZON",
    "KINDS",
    "draw",
    "format_row",
    "format_table",
    "learn_one",
    "run",
    "system",
]

KINDS = ("pendubot", "acrobot", "cart-double-pole", "arm")
NOISE = 0.1  # of each motor's limit, in evaluation


def _links(rng: np.random.Generator) -> dict:
    def u(low: float, high: float) -> float:
        return float(rng.uniform(low, high))

    return {
        "masses": (u(0.5, 1.5), u(0.5, 1.5)),
        "lengths": (u(0.3, 0.7), u(0.3, 0.7)),
        "damping": u(0.0, 0.05),
    }


def _lift(masses: tuple[float, float], lengths: tuple[float, float]) -> float:
    """The shoulder torque that holds the straight arm horizontal, N m."""
    (m1, m2), (l1, l2) = masses, lengths
    return GRAVITY * (m1 * l1 / 2 + m2 * (l1 + l2 / 2))


def draw(kind: str, rng: np.random.Generator) -> dict:
    """One system's parameters, uniform in the bench's ranges."""

    def u(low: float, high: float) -> float:
        return float(rng.uniform(low, high))

    if kind == "cart-double-pole":
        return {
            "cart_mass": u(0.5, 2.0),
            "pole_masses": (u(0.05, 0.3), u(0.05, 0.3)),
            "pole_lengths": (u(0.3, 0.8), u(0.3, 0.8)),
            "force_limit": u(10.0, 30.0),
            "rail": u(2.0, 3.0),
        }
    links = _links(rng)
    lift = _lift(links["masses"], links["lengths"])
    if kind == "pendubot":
        return links | {"torque_limits": (u(0.3, 0.6) * lift, None)}
    if kind == "acrobot":
        return links | {"torque_limits": (None, u(0.3, 0.6) * lift)}
    pose = (u(-1.2, 1.2), u(-1.5, 1.5))
    hold = _holding_torques(links, pose)
    # each motor holds the pose with a margin (and a tenth of the lift to act with)
    limits = tuple(float(u(1.3, 2.0) * abs(h) + 0.1 * lift) for h in hold)
    return links | {"torque_limits": limits, "pose": pose}


def _holding_torques(links: dict, pose: tuple[float, float]) -> np.ndarray:
    """The motor torques that hold the arm still at ``pose`` against gravity (MuJoCo's
    inverse dynamics at rest)."""
    plant = _plant(two_link_mjcf(gravity=GRAVITY, torque_limits=(1.0, 1.0), **links))
    data = mujoco.MjData(plant.model)
    data.qpos[:] = pose
    mujoco.mj_inverse(plant.model, data)
    return data.qfrc_inverse.copy()


def _plant(text: str) -> MujocoPlant:
    return MujocoPlant(mujoco.MjModel.from_xml_string(text))


def system(kind: str, params: dict) -> tuple[MujocoPlant, Task, tuple[float, ...]]:
    """The plant, task and evaluation noise (10 % of each motor's limit) of drawn ``params``."""
    p = dict(params)
    if kind == "cart-double-pole":
        plant = _plant(cart_double_pole_mjcf(gravity=GRAVITY, **p))
        l1, l2 = p["pole_lengths"]
        rail = p["rail"]
        start = {"hinge_1": np.pi}
        goal: dict[str, float] = {}
        high = {
            "slider": rail, "hinge_1": np.pi, "hinge_2": np.pi, "slider_dot": 5.0,
            "hinge_1_dot": fall_speed(l1 + l2), "hinge_2_dot": 2 * fall_speed(l2),
        }  # fmt: skip
        tolerance = {"slider": 0.3, "slider_dot": 0.5}
    else:
        pose = p.pop("pose", (0.0, 0.0))
        plant = _plant(two_link_mjcf(gravity=GRAVITY, **p))
        l1, l2 = p["lengths"]
        start = {"shoulder": np.pi}
        goal = {"shoulder": pose[0], "elbow": pose[1]}
        high = {
            "shoulder": np.pi, "elbow": np.pi,
            "shoulder_dot": fall_speed(l1 + l2), "elbow_dot": 2 * fall_speed(l2),
        }  # fmt: skip
        tolerance = {}
    names = plant.state_names

    def vector(values: dict, default: Callable[[str], float]) -> np.ndarray:
        return np.array([values.get(n, default(n)) for n in names], float)

    def angle_or_rate(n: str) -> float:
        return 1.0 if n.endswith("_dot") else 0.2

    bound = vector(high, lambda n: np.inf)
    task = Task(
        name=f"generated-{kind}",
        state_names=names,
        start=vector(start, lambda n: 0.0),
        goal=vector(goal, lambda n: 0.0),
        tolerance=vector(tolerance, angle_or_rate),
        weights=1.0 / bound,
        sample_low=-bound,
        sample_high=bound,
        periodic=plant.periodic,
        horizon=HORIZON,
    )
    noise = tuple(float(v) for v in NOISE * (plant.action_high - plant.action_low) / 2)
    return plant, task, noise


def learn_one(kind: str, draw_index: int, params: dict, episodes: int) -> dict:
    """Check, learn and evaluate one drawn system: its table row."""
    return generality.learn_drawn(
        *system(kind, params), kind=kind, draw_index=draw_index, params=params, episodes=episodes
    )


def run(
    *,
    seed: int = 2027,
    per_kind: int = 5,
    episodes: int = 50,
    executor: Executor | None = None,
    rows_path: str | os.PathLike | None = None,
    on_row: Callable[[dict], None] | None = None,
    job: Callable[[str, int, dict, int], dict] = learn_one,
) -> dict:
    """Learn the first ``per_kind`` feasible systems of each kind drawn from ``seed``; the
    arguments and the result are :func:`rompla.bench.generality.run`'s."""
    return generality.run(
        seed=seed,
        per_kind=per_kind,
        episodes=episodes,
        executor=executor,
        rows_path=rows_path,
        on_row=on_row,
        job=job,
        kinds=KINDS,
        draw=draw,
        bench="systems",
    )


def format_row(r: dict) -> str:
    """One system's table row, with its model's receptive fields and its time per step."""
    return generality.format_row(r, model=True)


def format_table(result: dict) -> str:
    """The bench's table and its totals."""
    return generality.format_table(result, model=True)
