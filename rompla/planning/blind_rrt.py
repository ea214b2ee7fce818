"""Blind-RRT: the paper's kinodynamic planner over a forward model (section III, Fig. 1).

Selection is RRT's: a random state (the goal with probability ``goal_bias``) picks its nearest tree
node under the task metric.  Expansion is not: ``n_candidates`` random actions are each held for
``hold_steps`` control periods through the forward model, and the branch kept is the one whose end
state is *farthest* from its nearest tree node, which spreads the tree where the strongly biased
candidate branches of a dynamic system would otherwise pile up.  The planner never sees the
plant: only the model, the action bounds and the valid region, so branches that leave the valid
region (the model predicting a crash into the end of the rail) are dropped.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from rompla.learning.model import ForwardModel, predict_held
from rompla.planning.nearest import NearestIndex
from rompla.plants.base import Bounds, Plant
from rompla.tasks.task import Task
from rompla.utils import as_rng, check_finite, uniform, wrap_angles

__all__ = [
    "ATTEMPTS_PER_NODE",
    "BlindRRT",
    "BlindRRTConfig",
    "Growth",
    "PlanResult",
    "PlannerProgress",
    "Tree",
]


#: Expansions tried per node of the budget before a tree that no longer grows gives up.
ATTEMPTS_PER_NODE = 10


@dataclass(frozen=True)
class BlindRRTConfig:
    """Options of :class:`BlindRRT`.

    Attributes:
        n_candidates: random actions tried per expansion.
        hold_steps: control periods each random action is held (5 = 0.1 s on the cart-pole).  A
            tuple draws one of its values, uniformly, for each batch of expansions: all the
            candidates of one expansion share a duration, so that the farthest-branch rule
            compares like with like instead of always preferring the longest branch.
        max_nodes: node budget, the start included.
        goal_bias: probability that the random state is the goal.
        max_time_s: wall-clock limit in seconds (None: none).
        batch_size: expansions whose candidates go through the model together, in one
            :func:`~rompla.learning.model.predict_held` call.  Branches of one batch are chosen
            against the tree as it was before the batch; batching pays when the model's
            per-call overhead dominates (a compiled true model, LWPR's small batches).
        goal_region: a goal-biased random state is drawn uniformly in the goal box
            (``goal ± tolerance``) rather than being the goal itself, so that goal-biased
            selection does not keep returning the one node nearest the goal's centre.
        callback_every: iterations between two calls of ``plan``'s callback.
    """

    n_candidates: int = 10
    hold_steps: int | tuple[int, ...] = 5
    max_nodes: int = 2000
    goal_bias: float = 0.05
    max_time_s: float | None = None
    batch_size: int = 1
    goal_region: bool = False
    callback_every: int = 100

    def __post_init__(self) -> None:
        holds = (self.hold_steps,) if np.isscalar(self.hold_steps) else tuple(self.hold_steps)
        if not holds or any(int(h) != h or h < 1 for h in holds):
            raise ValueError(f"hold_steps must be integers >= 1, got {self.hold_steps!r}")
        for name in ("n_candidates", "batch_size", "callback_every"):
            value = getattr(self, name)
            if int(value) != value or value < 1:
                raise ValueError(f"BlindRRTConfig.{name} must be an integer >= 1, got {value!r}")
        if int(self.max_nodes) != self.max_nodes or self.max_nodes < 2:
            raise ValueError(
                f"BlindRRTConfig.max_nodes must be an integer >= 2, got {self.max_nodes!r}"
            )
        if not 0.0 <= self.goal_bias <= 1.0:
            raise ValueError(f"BlindRRTConfig.goal_bias must be in [0, 1], got {self.goal_bias!r}")
        if self.max_time_s is not None and not self.max_time_s > 0:
            raise ValueError(
                f"BlindRRTConfig.max_time_s must be > 0 or None, got {self.max_time_s!r}"
            )

    @property
    def holds(self) -> tuple[int, ...]:
        """The hold durations, in control periods."""
        if np.isscalar(self.hold_steps):
            return (int(self.hold_steps),)
        return tuple(int(h) for h in self.hold_steps)


@dataclass(frozen=True)
class Tree:
    """A Blind-RRT search tree; node 0 is the start.

    Attributes:
        states: node states, shape (n, nx).
        parents: parent of each node, shape (n,); -1 for the start.
        actions: the action held along the edge into each node, shape (n, nu); NaN for the start.
        edge_steps: control periods of the edge into each node, shape (n,); 0 for the start.
        edge_states: the predicted state after each control period of the edge into each node,
            shape (n, h, nx) with ``h`` the longest hold, NaN past ``edge_steps``; the last valid
            entry is the node's state.
    """

    states: np.ndarray
    parents: np.ndarray
    actions: np.ndarray
    edge_steps: np.ndarray
    edge_states: np.ndarray

    def __len__(self) -> int:
        return self.states.shape[0]

    def edge(self, i: int) -> np.ndarray:
        """The states of the edge into node ``i``, its parent's first; shape (steps + 1, nx)."""
        if not 0 < i < len(self):
            raise ValueError(f"node {i} has no edge; nodes with edges are 1..{len(self) - 1}")
        steps = int(self.edge_steps[i])
        return np.vstack([self.states[self.parents[i]], self.edge_states[i, :steps]])

    def path_to(self, i: int) -> list[int]:
        """Node indices from the start to node ``i``."""
        path = [int(i)]
        while self.parents[path[-1]] >= 0:
            path.append(int(self.parents[path[-1]]))
        return path[::-1]


@dataclass(frozen=True)
class PlannerProgress:
    """What ``plan``'s callback is told.

    Attributes:
        n_nodes: tree size.
        best_distance: task distance to the goal of the tree node nearest the goal.
        elapsed_s: wall-clock time since ``plan`` started.
    """

    n_nodes: int
    best_distance: float
    elapsed_s: float


@dataclass
class PlanResult:
    """The outcome of :meth:`BlindRRT.plan`.

    Attributes:
        reached_goal: whether the path ends in the task's goal region.
        states: predicted state at every control period of the path, shape (K+1, nx); the start
            first.  Without a goal, the path goes to the tree node nearest the goal.
        actions: action applied at each control period, shape (K, nu).
        tree: the search tree.
        n_nodes: tree size.
        iterations: expansions attempted (random states drawn).
        wall_s: planning time, s.
        final_distance: task distance of the path's last state to the goal.
        dt: control period of the model, s.
    """

    reached_goal: bool
    states: np.ndarray
    actions: np.ndarray
    tree: Tree
    n_nodes: int
    iterations: int
    wall_s: float
    final_distance: float
    dt: float

    @property
    def duration_s(self) -> float:
        """Duration of the plan, ``K * dt`` seconds."""
        return self.actions.shape[0] * self.dt


ProgressCallback = Callable[[int, PlannerProgress], None]


class BlindRRT:
    """The Blind-RRT planner.

    Args:
        model: the forward model planned with; its ``predict_next`` spans one control period.
        task: start, goal region, metric and sampling box.
        bounds: the action bounds and the valid state region.
        config: options.
        rng: seed or generator; the same seed gives the same plan (within ``max_nodes``).

    Raises:
        ValueError: sizes of model, task and bounds disagree, or bounds are empty or NaN.
    """

    def __init__(
        self,
        model: ForwardModel,
        task: Task,
        *,
        bounds: Bounds,
        config: BlindRRTConfig = BlindRRTConfig(),
        rng: np.random.Generator | int | None = None,
    ) -> None:
        nx, nu = int(model.state_dim), int(model.action_dim)
        if task.state_dim != nx:
            raise ValueError(f"task has {task.state_dim} state dimensions, the model {nx}")
        self.bounds = bounds.check(nx, nu)
        if not isinstance(config, BlindRRTConfig):
            raise ValueError(f"config must be a BlindRRTConfig, got {type(config).__name__}")
        self.model = model
        self.task = task
        self.config = config
        self.rng = as_rng(rng)

    @classmethod
    def for_plant(
        cls,
        model: ForwardModel,
        plant: Plant,
        task: Task,
        *,
        config: BlindRRTConfig = BlindRRTConfig(),
        rng: np.random.Generator | int | None = None,
    ) -> BlindRRT:
        """A planner with a plant's bounds (the plant is not kept)."""
        return cls(model, task, bounds=Bounds.of(plant), config=config, rng=rng)

    def check_start(self, start: np.ndarray) -> np.ndarray:
        """``start`` as a float state (nx,), angles wrapped; ValueError if bad or invalid."""
        nx = self.model.state_dim
        start = np.asarray(start, dtype=float)
        if start.shape != (nx,):
            raise ValueError(f"start must have shape ({nx},), got {start.shape}")
        check_finite(start, "start")
        start = wrap_angles(start, self.model.periodic)
        if not self.bounds.contains(start):
            raise ValueError(
                f"start {start.tolist()} is outside the valid region "
                f"[{self.bounds.state_low.tolist()}, {self.bounds.state_high.tolist()}]"
            )
        return start

    def plan(
        self, start: np.ndarray | None = None, *, callback: ProgressCallback | None = None
    ) -> PlanResult:
        """Grow a tree from ``start`` until a branch enters the goal region or the budget ends.

        Args:
            start: shape (nx,); default the task's start.
            callback: ``callback(iteration, progress)``, every ``config.callback_every``
                iterations.

        Returns:
            The path (to the goal, or to the node nearest it) and the tree.

        Raises:
            ValueError: ``start`` has the wrong shape, is not finite, or is not valid.
        """
        t0 = time.perf_counter()
        growth = self.growth(self.task.start if start is None else start)
        cfg = self.config
        deadline = None if cfg.max_time_s is None else t0 + cfg.max_time_s
        next_report = cfg.callback_every
        while not growth.done:
            if deadline is not None and time.perf_counter() >= deadline:
                break
            growth.grow()
            if callback is not None and growth.iterations >= next_report:
                next_report = (growth.iterations // cfg.callback_every + 1) * cfg.callback_every
                progress = PlannerProgress(growth.n, growth.best(), time.perf_counter() - t0)
                callback(growth.iterations, progress)
        return growth.result()

    def growth(self, start: np.ndarray) -> Growth:
        """A tree from ``start`` (nx,) to grow step by step (:meth:`Growth.grow`), for a caller
        that spreads planning over its own time slices; :meth:`plan` grows one to the end.

        Raises:
            ValueError: as :meth:`plan`.
        """
        return Growth(self, self.check_start(start))


class Growth:
    """A Blind-RRT tree being grown (:meth:`BlindRRT.growth`), in preallocated arrays.

    Attributes:
        n: tree size.
        iterations: expansions attempted so far.
        done: a branch entered the goal region, the node budget is spent, or
            ``ATTEMPTS_PER_NODE`` expansions per node of the budget were tried.
    """

    def __init__(self, planner: BlindRRT, start: np.ndarray) -> None:
        self.planner = planner
        self.iterations = 0
        self._t0 = time.perf_counter()
        self._longest = 0.0  # the longest batch of expansions so far, s
        model, task, cfg = planner.model, planner.task, planner.config
        nx, nu = model.state_dim, model.action_dim
        self.max_hold = max(cfg.holds)
        capacity = min(cfg.max_nodes, 4096)
        self.states = np.empty((capacity, nx))
        self.parents = np.empty(capacity, dtype=np.intp)
        self.actions = np.empty((capacity, nu))
        self.edge_steps = np.empty(capacity, dtype=np.intp)
        self.edge_states = np.empty((capacity, self.max_hold, nx))
        self.index = NearestIndex(task.weights, task.periodic)
        self.n = 0
        self._best, self._scored = np.inf, 0  # see ``best``
        self.goal_node: int | None = None
        self._append(
            start[None], np.array([-1]), np.full((1, nu), np.nan), np.zeros(1, np.intp), None
        )
        if task.is_goal(start):
            self.goal_node = 0

    def _append(
        self,
        states: np.ndarray,
        parents: np.ndarray,
        actions: np.ndarray,
        steps: np.ndarray,
        edges: np.ndarray | None,
    ) -> None:
        m = states.shape[0]
        if self.n + m > self.states.shape[0]:
            self._grow(self.n + m)
        sl = slice(self.n, self.n + m)
        self.states[sl] = states
        self.parents[sl] = parents
        self.actions[sl] = actions
        self.edge_steps[sl] = steps
        self.edge_states[sl] = np.nan
        if edges is not None:
            kept = np.arange(edges.shape[1]) < steps[:, None]  # (m, h): each edge's own steps
            self.edge_states[sl, : edges.shape[1]][kept] = edges[kept]
        self.n += m
        self.index.add(states)

    @property
    def done(self) -> bool:
        """A branch reached the goal, the node budget is spent, or so many expansions were
        tried that a tree which can no longer grow (every branch invalid) stops."""
        budget = self.planner.config.max_nodes
        return (
            self.goal_node is not None
            or self.n >= budget
            or self.iterations >= ATTEMPTS_PER_NODE * budget
        )

    def grow(self, until: float | None = None) -> Growth:
        """One batch of expansions; with ``until`` (a ``time.perf_counter()`` instant), batches
        while the next fits before it by the longest batch so far (anytime: none if the time
        is already short), or until :attr:`done`."""
        cfg = self.planner.config
        while not self.done:
            start = time.perf_counter()
            if until is not None and start + self._longest > until:
                break
            n_expand = min(cfg.batch_size, cfg.max_nodes - self.n)
            self.expand(n_expand)
            self.iterations += n_expand
            self._longest = max(self._longest, time.perf_counter() - start)
            if until is None:
                break
        return self

    def best(self) -> float:
        """Task distance to the goal of the node nearest it (scored only when asked: the
        callback's figure, not the search's)."""
        if self._scored < self.n:
            fresh = self.planner.task.distance(self.states[self._scored : self.n])
            self._best = min(self._best, float(np.min(fresh)))
            self._scored = self.n
        return self._best

    def _grow(self, needed: int) -> None:
        capacity = min(max(needed, 2 * self.states.shape[0]), self.planner.config.max_nodes)
        for name in ("states", "parents", "actions", "edge_steps", "edge_states"):
            old = getattr(self, name)
            new = np.empty((capacity, *old.shape[1:]), dtype=old.dtype)
            new[: self.n] = old[: self.n]
            setattr(self, name, new)

    def expand(self, n_expand: int) -> None:
        """Try ``n_expand`` expansions, their candidates propagated together."""
        planner = self.planner
        model, task, cfg, rng = planner.model, planner.task, planner.config, planner.rng
        c, nu = cfg.n_candidates, model.action_dim
        targets = task.sample(rng, n_expand)
        to_goal = rng.random(n_expand) < cfg.goal_bias
        if cfg.goal_region:
            offsets = uniform(
                rng, -task.tolerance, task.tolerance, (int(to_goal.sum()), task.state_dim)
            )
            targets[to_goal] = wrap_angles(task.goal + offsets, task.periodic)
        else:
            targets[to_goal] = task.goal
        _, nodes = self.index.query(targets)
        holds = cfg.holds
        hold = holds[0] if len(holds) == 1 else int(holds[rng.integers(len(holds))])
        bounds = planner.bounds
        actions = uniform(rng, bounds.action_low, bounds.action_high, (n_expand * c, nu))
        traj = predict_held(model, np.repeat(self.states[nodes], c, axis=0), actions, hold)
        # A branch counts up to its first invalid state; the goal may be met before that.
        valid_prefix = np.logical_and.accumulate(planner.bounds.contains(traj), axis=0)
        in_goal = task.is_goal(traj)
        reach = in_goal & valid_prefix
        if np.any(reach):
            t_goal, k = np.unravel_index(np.argmax(reach), reach.shape)
            self._append(
                traj[t_goal, k][None],
                nodes[k // c][None],
                actions[k][None],
                np.array([t_goal + 1]),
                traj[:, k][None],
            )
            self.goal_node = self.n - 1
            return
        ends = traj[-1]
        alive = valid_prefix[-1]
        gap = np.full(n_expand * c, -np.inf)
        if np.any(alive):
            gap[alive], _ = self.index.query(ends[alive])
        gap = gap.reshape(n_expand, c)
        best = np.argmax(gap, axis=1)
        kept = np.isfinite(gap[np.arange(n_expand), best])
        if not np.any(kept):
            return
        chosen = (np.arange(n_expand) * c + best)[kept]
        self._append(
            ends[chosen],
            nodes[kept],
            actions[chosen],
            np.full(chosen.size, hold),
            np.swapaxes(traj[:, chosen], 0, 1),
        )

    def result(self) -> PlanResult:
        """The path to the goal (or to the node nearest it) and the tree as grown so far."""
        planner = self.planner
        iterations, wall_s = self.iterations, time.perf_counter() - self._t0
        task, n = planner.task, self.n
        tree = Tree(
            states=self.states[:n].copy(),
            parents=self.parents[:n].copy(),
            actions=self.actions[:n].copy(),
            edge_steps=self.edge_steps[:n].copy(),
            edge_states=self.edge_states[:n].copy(),
        )
        reached = self.goal_node is not None
        end = self.goal_node if reached else int(np.argmin(task.distance(tree.states)))
        path = tree.path_to(end)
        states = [tree.states[:1]]
        actions = [np.empty((0, planner.model.action_dim))]
        for i in path[1:]:
            steps = int(tree.edge_steps[i])
            states.append(tree.edge_states[i, :steps])
            actions.append(np.repeat(tree.actions[i][None], steps, axis=0))
        states_arr = np.vstack(states)
        return PlanResult(
            reached_goal=reached,
            states=states_arr,
            actions=np.vstack(actions),
            tree=tree,
            n_nodes=n,
            iterations=iterations,
            wall_s=wall_s,
            final_distance=float(task.distance(states_arr[-1])),
            dt=float(planner.model.dt),
        )
