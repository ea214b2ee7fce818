"""``rompla bench planner``: Blind-RRT against OMPL's kinodynamic planners on the cart-pole.

Every planner gets the same problem: the true cart-pole model (eqs. 5-6, RK4), each action held for
the same number of control periods, the rail ``|x| <= 2.4`` as the only constraint, the task's
strict goal box, the same time limit.  Success is checked here, with ``task.is_goal`` on the last
state of the returned path, because OMPL reports its fallback approximate path as a solution.

OMPL (``pip install ompl``, ``ompl.control``) is optional: without it only Blind-RRT runs.  What
cannot be made identical, and how it differs:

- metric: OMPL's compound state space adds its components' distances, so with the angle in an
  ``SO2`` space and the other three (weight-scaled) coordinates in one ``R^3`` space its metric is
  ``w_theta |wrap(dtheta)| + ||w * d(theta_dot, x_dot, x)||``, where Blind-RRT uses the task's
  Euclidean ``||w * wrap(d)||``;
- propagator: both run the compiled RK4 of :class:`~rompla.plants.cartpole.CartPoleEquations`:
  Blind-RRT on a batch of candidates for a whole hold per call (``rk4_held``), OMPL, which calls
  Python once per control period of a single state, on one state per call (``rk4_state``, about
  1 us a call, ten times faster than the same equations in plain-``math`` Python);
- goal sampling: OMPL's goal is a sampleable region drawing uniformly in the goal box, as
  Blind-RRT's ``goal_region`` option does.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import replace

import numpy as np

from rompla.learning.model import TrueModel
from rompla.planning import BlindRRT, BlindRRTConfig
from rompla.plants.base import Bounds
from rompla.plants.cartpole import CartPoleEquations, CartPoleParams, rk4_state
from rompla.tasks.registry import make
from rompla.tasks.task import Task
from rompla.utils import wrap_angles

__all__ = ["BENCH_CONFIG", "expansion_rates", "format_table", "run"]

#: The Blind-RRT settings benchmarked.  Tuned on trials with seeds 1000-1049 (the bench uses 0-19):
#: median time to a solution from x = 2 was 0.28 s with 10 candidates in batches of 16, 0.16 s
#: with 10 in 32, 0.13 s with 5 in 16, 0.10 s with 5 in 32, 0.14 s with 5 in 64, 0.09 s with 3
#: in 32; five candidates keep more of the farthest-branch rule's choice than three.
BENCH_CONFIG = BlindRRTConfig(
    n_candidates=5, hold_steps=5, goal_bias=0.2, goal_region=True, batch_size=32, max_nodes=10**7
)

OMPL_PLANNERS = ("RRT", "KPIECE1", "EST")


def _summary(trials: list[dict]) -> dict:
    ok = [t for t in trials if t["success"]]

    def median(key: str, rows: list[dict]) -> float | None:
        return float(np.median([t[key] for t in rows])) if rows else None

    return {
        "trials": len(trials),
        "successes": len(ok),
        "success_rate": len(ok) / len(trials) if trials else 0.0,
        "median_time_s": median("time_s", ok),
        "median_duration_s": median("duration_s", ok),
        "median_tree_size": median("tree_size", trials),
        "median_tree_size_solved": median("tree_size", ok),
    }


def _blind_rrt_trials(
    plant, task: Task, start: np.ndarray, *, trials: int, time_limit: float, seed: int, config
) -> list[dict]:
    model = TrueModel.cartpole(plant)
    config = replace(config, max_time_s=time_limit)
    out = []
    for i in range(trials):
        result = BlindRRT.for_plant(model, plant, task, config=config, rng=seed + i).plan(start)
        out.append(
            {
                "success": bool(result.reached_goal and task.is_goal(result.states[-1])),
                "time_s": result.wall_s,
                "duration_s": result.duration_s,
                "tree_size": result.n_nodes,
                "final_distance": result.final_distance,
            }
        )
    return out


class _Ompl:
    """The cart-pole swing-up as an ``ompl.control`` problem, one fresh setup per trial."""

    def __init__(self, plant, task: Task, *, hold_steps: int, seed: int) -> None:
        from ompl import base as ob
        from ompl import control as oc
        from ompl import util as ou

        ou.setLogLevel(ou.LOG_NONE)
        # OMPL seeds once per process, before its first random number.
        ou.RNG.setSeed(seed + 1)
        self.ob, self.oc = ob, oc
        self.plant, self.task, self.hold = plant, task, hold_steps
        equations = CartPoleEquations(
            CartPoleParams.from_model(plant.model), dt=plant.dt, substeps=plant.frame_skip
        )
        constants, substeps = equations.constants, equations.substeps
        h = plant.dt / substeps

        def step(th: float, thd: float, xd: float, x: float, f: float) -> tuple:
            return rk4_state(th, thd, xd, x, f, constants, h, substeps)

        self.step = step
        self.w = np.asarray(task.weights, dtype=float)
        self.rng = np.random.default_rng(seed)
        self.rail = float(plant.state_high[3])

    def _setup(self, start: np.ndarray, planner: str):
        ob, oc, task, w = self.ob, self.oc, self.task, self.w
        space = ob.CompoundStateSpace()
        rest = ob.RealVectorStateSpace(3)
        bounds = ob.RealVectorBounds(3)
        # Sample in the task's box; states beyond it in velocity stay valid (the validity
        # checker only knows the rail), as they do for Blind-RRT.
        for i in range(3):
            bounds.setLow(i, float(w[i + 1] * task.sample_low[i + 1]))
            bounds.setHigh(i, float(w[i + 1] * task.sample_high[i + 1]))
        rest.setBounds(bounds)
        space.addSubspace(ob.SO2StateSpace(), float(w[0]))
        space.addSubspace(rest, 1.0)
        # KPIECE1 and EST grid the state by a projection; OMPL has none for this compound
        # space, so give them the (weight-scaled) velocities and cart position.
        space.registerDefaultProjection(ob.SubspaceProjectionEvaluator(space, 1))
        controls = oc.RealVectorControlSpace(space, 1)
        cbounds = ob.RealVectorBounds(1)
        cbounds.setLow(float(self.plant.action_low[0]))
        cbounds.setHigh(float(self.plant.action_high[0]))
        controls.setBounds(cbounds)
        ss = oc.SimpleSetup(controls)
        step, w1, w2, w3 = self.step, float(w[1]), float(w[2]), float(w[3])
        rail = self.rail

        def propagate(state, control, duration, result) -> None:
            v = state[1]
            th, thd, xd, x = step(state[0].value, v[0] / w1, v[1] / w2, v[2] / w3, control[0])
            result[0].value = (th + math.pi) % (2 * math.pi) - math.pi
            r = result[1]
            r[0], r[1], r[2] = thd * w1, xd * w2, x * w3

        ss.setStatePropagator(propagate)
        ss.setStateValidityChecker(lambda s: abs(s[1][2] / w3) <= rail)
        si = ss.getSpaceInformation()
        si.setPropagationStepSize(float(self.plant.dt))
        si.setMinMaxControlDuration(self.hold, self.hold)
        goal, tol, goal_rng = task.goal, task.tolerance, self.rng

        class Box(ob.GoalSampleableRegion):
            """The task's goal box; distance: the weighted excess over the box."""

            def distanceGoal(self, s) -> float:
                v = s[1]
                dth = (s[0].value - goal[0] + math.pi) % (2 * math.pi) - math.pi
                e0 = max(abs(dth) - tol[0], 0.0) * w[0]
                e1 = max(abs(v[0] / w1 - goal[1]) - tol[1], 0.0) * w1
                e2 = max(abs(v[1] / w2 - goal[2]) - tol[2], 0.0) * w2
                e3 = max(abs(v[2] / w3 - goal[3]) - tol[3], 0.0) * w3
                return math.sqrt(e0 * e0 + e1 * e1 + e2 * e2 + e3 * e3)

            def sampleGoal(self, s) -> None:
                # Uniform in the box, as Blind-RRT's goal_region option samples it.
                x = wrap_angles(goal + goal_rng.uniform(-tol, tol), task.periodic)
                s[0].value = float(x[0])
                s[1][0], s[1][1], s[1][2] = x[1] * w1, x[2] * w2, x[3] * w3

            def maxSampleCount(self) -> int:
                return 1 << 30

        box = Box(si)
        # A threshold of exactly 0 never matches (OMPL tests distance < threshold).
        box.setThreshold(1e-12)
        s0 = space.allocState()
        s0[0].value = float((start[0] + np.pi) % (2 * np.pi) - np.pi)
        s0[1][0], s0[1][1], s0[1][2] = start[1] * w1, start[2] * w2, start[3] * w3
        ss.setStartState(s0)
        ss.setGoal(box)
        ss.setPlanner(getattr(oc, planner)(si))
        return ss, si, box

    def trial(self, start: np.ndarray, planner: str, time_limit: float) -> dict:
        ss, si, _goal = self._setup(start, planner)
        t0 = time.perf_counter()
        ss.solve(float(time_limit))
        elapsed = time.perf_counter() - t0
        path = ss.getSolutionPath()
        last = path.getState(path.getStateCount() - 1)
        v, w = last[1], self.w
        final = np.array([last[0].value, v[0] / w[1], v[1] / w[2], v[2] / w[3]])
        # Replay the controls on the equations: success is judged on where they really lead.
        durations = path.getControlDurations()
        x = tuple(float(value) for value in start)
        for i, duration in enumerate(durations):
            force = float(path.getControl(i)[0])
            for _ in range(round(duration / self.plant.dt)):
                x = self.step(*x, force)
        replayed = wrap_angles(np.array(x), self.task.periodic)
        data = self.ob.PlannerData(si)
        ss.getPlanner().getPlannerData(data)
        return {
            "success": bool(self.task.is_goal(replayed)),
            "time_s": elapsed,
            "duration_s": float(sum(durations)),
            "replay_error": float(np.max(np.abs(self.task.difference(replayed, final)))),
            "tree_size": int(data.numVertices()),
            "final_distance": float(self.task.distance(final)),
        }


def run(
    *,
    trials: int = 20,
    time_limit: float = 10.0,
    seed: int = 0,
    starts_x: tuple[float, ...] = (2.0, 0.0),
    planners: tuple[str, ...] = OMPL_PLANNERS,
    config: BlindRRTConfig = BENCH_CONFIG,
    callback: Callable[[str, dict], None] | None = None,
) -> dict:
    """Run every planner ``trials`` times from each start on the cart-pole swing-up.

    Args:
        trials: runs per planner and start.
        time_limit: wall-clock budget of each run, s.
        seed: base seed (trial ``i`` of Blind-RRT uses ``seed + i``; OMPL is seeded once).
        starts_x: cart positions of the starts; the pole hangs (theta = -pi) at rest.  The task's
            own start is x = 2.
        planners: OMPL planners to compare (names in ``ompl.control``).
        config: the Blind-RRT settings (``max_time_s`` is replaced by ``time_limit``).
        callback: ``callback(label, summary)`` after each planner-and-start block.

    Returns:
        A JSON-ready dict: per start, per planner, the summary (success rate, median time to
        solution, median plan duration in s, median tree size) and the raw trials.
    """
    if trials < 1 or not time_limit > 0:
        raise ValueError(f"need trials >= 1 and time_limit > 0, got {trials}, {time_limit}")
    plant, task = make("cartpole-swingup")
    hold = config.holds[0]
    try:
        ompl = _Ompl(plant, task, hold_steps=hold, seed=seed) if planners else None
        ompl_error = None if planners else "not requested"
    except ImportError as err:
        ompl, ompl_error = None, f"unavailable ({err})"
    results: dict[str, dict] = {}
    for x0 in starts_x:
        start = np.array([-np.pi, 0.0, 0.0, float(x0)])
        block: dict[str, dict] = {}
        rows = _blind_rrt_trials(
            plant, task, start, trials=trials, time_limit=time_limit, seed=seed, config=config
        )
        block["Blind-RRT"] = {"summary": _summary(rows), "trials": rows}
        if callback is not None:
            callback(f"x0={x0:g} Blind-RRT", block["Blind-RRT"]["summary"])
        if ompl is not None:
            for name in planners:
                try:
                    rows = [ompl.trial(start, name, time_limit) for _ in range(trials)]
                except RuntimeError as err:  # e.g. a planner this OMPL build cannot set up
                    block[f"OMPL {name}"] = {"error": str(err)}
                    continue
                block[f"OMPL {name}"] = {"summary": _summary(rows), "trials": rows}
                if callback is not None:
                    callback(f"x0={x0:g} OMPL {name}", block[f"OMPL {name}"]["summary"])
        results[f"x0={x0:g}"] = block
    return {
        "task": task.name,
        "goal_tolerance": task.tolerance.tolist(),
        "time_limit_s": time_limit,
        "trials": trials,
        "hold_s": hold * plant.dt,
        "blind_rrt_config": {
            "n_candidates": config.n_candidates,
            "hold_steps": config.hold_steps,
            "goal_bias": config.goal_bias,
            "batch_size": config.batch_size,
            "goal_region": config.goal_region,
        },
        "ompl": "available, the compiled propagator" if ompl is not None else ompl_error,
        "results": results,
    }


def expansion_rates(
    *,
    sizes: tuple[int, ...] = (1_000, 10_000, 100_000),
    seed: int = 0,
    measure: int = 1_000,
    batch_size: int = 1,
) -> dict:
    """Blind-RRT expansions per second at given tree sizes, with a model that costs ~nothing.

    A 4-D integrator ``x' = x + u dt`` (an angle included, one action per dimension, so that the
    tree fills the state space as a dynamic system's does rather than lining up along one
    direction) stands in for the model, so that the time measured is the planner's own:
    sampling, the nearest-neighbour index, the candidate bookkeeping.  The tree is grown to each
    size, then ``measure`` more expansions are timed (``batch_size`` as in
    :class:`~rompla.planning.BlindRRTConfig`).
    """
    dt = 0.02
    scale = np.array([1.0, 10.0, 5.0, 2.0])
    model = TrueModel(
        lambda x, u: x + dt * u * scale,
        state_dim=4,
        action_dim=4,
        dt=dt,
        periodic=np.array([True, False, False, False]),
    )
    _, task = make("cartpole-swingup")
    # A goal no branch can hit, so that every run grows to its full size.
    task = replace(task, tolerance=np.full(4, 1e-9))
    out = {}
    for size in sizes:
        config = BlindRRTConfig(goal_bias=0.0, hold_steps=5, batch_size=batch_size)
        planner = BlindRRT(
            model,
            task,
            bounds=Bounds(-np.ones(4), np.ones(4), np.full(4, -np.inf), np.full(4, np.inf)),
            config=replace(config, max_nodes=size + measure),
            rng=seed,
        )
        marks: list[tuple[int, float]] = []

        def mark(_: int, progress, marks=marks) -> None:
            marks.append((progress.n_nodes, progress.elapsed_s))

        planner.plan(np.array([-np.pi, 0.0, 0.0, 0.0]), callback=mark)
        # The callback fires every 100 iterations: time the last `measure` nodes.
        (n0, t0), (n1, t1) = min(marks, key=lambda m: abs(m[0] - size)), marks[-1]
        out[size] = (n1 - n0) / (t1 - t0) if t1 > t0 else float("inf")
    return {"expansions_per_s": out, "n_candidates": 10, "hold_steps": 5, "batch_size": batch_size}


def format_table(result: dict) -> str:
    """The benchmark result as aligned text tables, one per start."""
    if "expansions_per_s" in result:
        return "\n".join(
            f"{n:>8,} nodes  {rate:10,.0f} expansions/s"
            for n, rate in result["expansions_per_s"].items()
        )
    lines = [
        f"{result['task']}: goal box {result['goal_tolerance']}, hold {result['hold_s']:g} s, "
        f"time limit {result['time_limit_s']:g} s, {result['trials']} trials; OMPL "
        f"{result['ompl']}"
    ]
    header = (
        f"{'planner':<14}{'success':>9}{'median t [s]':>14}{'swing-up [s]':>14}{'median tree':>13}"
    )

    def fmt(value: float | None, spec: str) -> str:
        return "-" if value is None else format(value, spec)

    for start, block in result["results"].items():
        lines += ["", f"start {start}", header]
        for name, entry in block.items():
            if "error" in entry:
                lines.append(f"{name:<14}  error: {entry['error']}")
                continue
            s = entry["summary"]
            lines.append(
                f"{name:<14}{s['successes']:>4}/{s['trials']:<4}"
                f"{fmt(s['median_time_s'], '.2f'):>14}"
                f"{fmt(s['median_duration_s'], '.2f'):>14}"
                f"{fmt(s['median_tree_size'], ',.0f'):>13}"
            )
    return "\n".join(lines)
