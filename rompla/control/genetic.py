"""A real-coded genetic algorithm over a bounded box, with pycma's ask/tell interface.

Candidates are arrays of any shape (``(nu,)`` for GAL-MPC's one-step cost, ``(H, nu)`` for a
horizon of H action blocks).  One generation is::

    X = opt.ask()          # (population, *shape)
    opt.tell(X, cost(X))   # costs (population,)

Breeding ("### Selection / Crossover / Mutation" in :meth:`GeneticOptimizer.ask`): the ``elite``
best of the last told generation pass unchanged; every other child has two parents picked by
tournament, is recombined by blend (BLX-alpha) or uniform crossover with probability
``crossover_rate``, and each gene is mutated with probability ``mutation_rate`` by Gaussian noise of
standard deviation ``mutation_scale * (upper - lower)`` (with ``mutation_floor``, each child's scale
drawn log-uniformly between the two); genes leaving the box are reflected back into it.  With
elitism the best cost of successive generations never increases for a fixed cost.

Model-predictive control warm-starts every control step from the last one: :meth:`reset` with the
previous (shifted) candidates and their costs makes the next :meth:`ask` breed from them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from rompla.utils import as_rng, check_finite, uniform

__all__ = ["GeneticConfig", "GeneticOptimizer", "OptimizeResult"]


class OptimizeResult(NamedTuple):
    """Best candidate seen since the last :meth:`GeneticOptimizer.reset`.

    Attributes:
        x_best: the candidate, shape ``shape`` (None before the first ``tell``).
        f_best: its cost (``inf`` before the first ``tell``).
        generations: generations told.
        evaluations: candidates told.
    """

    x_best: np.ndarray | None
    f_best: float
    generations: int
    evaluations: int


@dataclass(frozen=True)
class GeneticConfig:
    """Hyper-parameters of :class:`GeneticOptimizer`.

    Attributes:
        population: candidates per generation, >= 2.
        elite: best candidates copied unchanged into the next generation, ``0 <= elite <
            population``.
        crossover: ``"blend"`` (BLX-alpha, children uniform in the parents' interval widened by
            ``blend_alpha`` on each side) or ``"uniform"`` (each gene from either parent).
        crossover_rate: probability that a child is recombined rather than a copy of a parent.
        blend_alpha: widening of BLX-alpha.
        mutation_scale: standard deviation of the Gaussian mutation, as a fraction of the box
            width per gene.
        mutation_rate: probability that a gene of a child is mutated.
        mutation_decay: factor applied to the mutation scale after every generation (1: none);
            restored by :meth:`GeneticOptimizer.reset`.
        mutation_floor: with a value in ``(0, mutation_scale]``, each child's mutation scale is
            drawn log-uniformly between it and ``mutation_scale`` (both decayed alike), so that
            one generation searches both far and fine: the fine step a box's far end does not
            tell (None: every child mutates at ``mutation_scale``).
        tournament: tournament size of parent selection (>= 1; 1 is uniform random choice).
        max_generations: generations after which :meth:`GeneticOptimizer.stop` reports
            ``"maxiter"`` (None: never).
        tolfun: :meth:`GeneticOptimizer.stop` reports ``"tolfun"`` when the last generation's
            finite costs span at most this.

    Raises:
        ValueError: bad population, elite, rates, generations or crossover name.
    """

    population: int = 24
    elite: int = 2
    crossover: str = "blend"
    crossover_rate: float = 0.9
    blend_alpha: float = 0.3
    mutation_scale: float = 0.1
    mutation_rate: float = 0.5
    mutation_decay: float = 1.0
    mutation_floor: float | None = None
    tournament: int = 2
    max_generations: int | None = None
    tolfun: float = 1e-12

    def __post_init__(self) -> None:
        if int(self.population) != self.population or self.population < 2:
            raise ValueError(f"population must be an integer >= 2, got {self.population!r}")
        if int(self.elite) != self.elite or not 0 <= self.elite < self.population:
            raise ValueError(f"elite must be an integer in [0, population), got {self.elite!r}")
        if self.crossover not in ("blend", "uniform"):
            raise ValueError(f"crossover must be 'blend' or 'uniform', got {self.crossover!r}")
        for name in ("crossover_rate", "mutation_rate"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ValueError(f"{name} must be in [0, 1], got {getattr(self, name)!r}")
        if not self.mutation_scale >= 0 or not self.blend_alpha >= 0:
            raise ValueError(
                "need mutation_scale >= 0 and blend_alpha >= 0, got "
                f"{self.mutation_scale!r}, {self.blend_alpha!r}"
            )
        if not 0 < self.mutation_decay <= 1:
            raise ValueError(f"mutation_decay must be in (0, 1], got {self.mutation_decay!r}")
        floor = self.mutation_floor
        if floor is not None and not 0 < floor <= self.mutation_scale:
            raise ValueError(
                f"mutation_floor must be in (0, mutation_scale] or None, got {floor!r}"
            )
        if int(self.tournament) != self.tournament or self.tournament < 1:
            raise ValueError(f"tournament must be an integer >= 1, got {self.tournament!r}")
        generations = self.max_generations
        if generations is not None and (int(generations) != generations or generations < 1):
            raise ValueError(f"max_generations must be an integer >= 1 or None, got {generations}")


class GeneticOptimizer:
    """Genetic minimiser over the box ``lower <= x <= upper``.

    Args:
        lower, upper: bounds, arrays of the candidates' shape (or broadcastable to ``shape``).
        config: hyper-parameters.
        shape: candidate shape; default the broadcast shape of ``lower`` and ``upper``.
        rng: seed or generator; the optimizer is deterministic for a seed.

    Raises:
        ValueError: bounds not finite, not broadcastable to ``shape`` or not ``lower < upper``.
    """

    def __init__(
        self,
        lower: np.ndarray | float,
        upper: np.ndarray | float,
        *,
        config: GeneticConfig | None = None,
        shape: tuple[int, ...] | None = None,
        rng: np.random.Generator | int | None = None,
    ) -> None:
        lo = np.asarray(lower, dtype=float)
        hi = np.asarray(upper, dtype=float)
        try:
            broadcast = np.broadcast_shapes(lo.shape, hi.shape)
            shape = broadcast if shape is None else tuple(int(s) for s in shape)
            lo, hi = np.broadcast_to(lo, shape).copy(), np.broadcast_to(hi, shape).copy()
        except ValueError:
            raise ValueError(
                f"bounds of shapes {lo.shape} and {hi.shape} do not broadcast to shape {shape}"
            ) from None
        if lo.size == 0:
            raise ValueError(f"the search space is empty: shape {shape}")
        check_finite(lo, "lower")
        check_finite(hi, "upper")
        if not np.all(lo < hi):
            raise ValueError("lower must be strictly below upper in every coordinate")
        config = GeneticConfig() if config is None else config
        if not isinstance(config, GeneticConfig):
            raise ValueError(f"config must be a GeneticConfig, got {type(config).__name__}")
        self.lower, self.upper, self.shape = lo, hi, tuple(shape)
        self.config = config
        self._rng = as_rng(rng)
        self.reset()

    # -- state ---------------------------------------------------------------------------------
    def reset(
        self,
        mean: np.ndarray | None = None,
        *,
        spread: float | None = None,
        candidates: np.ndarray | None = None,
        costs: np.ndarray | None = None,
    ) -> GeneticOptimizer:
        """Restart the search (counters, best and mutation scale); returns ``self``.

        Args:
            mean: centre of the first generation, shape ``shape``: it is the first member, the
                others are Gaussian around it with ``spread`` (default ``mutation_scale``) times
                the box width.  Default: uniform in the box.
            spread: see ``mean``.
            candidates: known candidates ``(k, *shape)``, clipped into the box.  Without ``costs``
                they replace the last members of the first generation (e.g. the last action
                applied); with ``costs`` (k,) they are an already evaluated generation (e.g. the
                previous control step's, shifted) that the next :meth:`ask` breeds from.
            costs: the costs of ``candidates``.
        """
        cfg = self.config
        self._scale = cfg.mutation_scale
        self._generations = 0
        self._evaluations = 0
        self._x_best: np.ndarray | None = None
        self._f_best = np.inf
        self._last_costs: np.ndarray | None = None
        self._parents: np.ndarray | None = None
        self._parent_costs: np.ndarray | None = None
        if candidates is not None:
            candidates = self._clip(self._check_candidates(candidates, "candidates"))
        elif costs is not None:
            raise ValueError("costs given without candidates")
        if costs is not None:
            self._parents = candidates
            self._parent_costs = self._check_costs(costs, candidates.shape[0])
            self._initial = None
            return self
        if candidates is not None and candidates.shape[0] > cfg.population:
            raise ValueError(
                f"at most population = {cfg.population} candidates, got {candidates.shape[0]}"
            )
        if mean is None:
            first = uniform(self._rng, self.lower, self.upper, (cfg.population, *self.shape))
        else:
            mean = self._check_candidates(np.asarray(mean, float)[None], "mean")[0]
            sigma = cfg.mutation_scale if spread is None else float(spread)
            noise = self._rng.normal(0.0, 1.0, (cfg.population - 1, *self.shape))
            around = self._reflect(mean + noise * (sigma * (self.upper - self.lower)))
            first = np.concatenate([self._clip(mean)[None], around])
        if candidates is not None:
            first[cfg.population - candidates.shape[0] :] = candidates
        self._initial = first
        return self

    @property
    def last_generation(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The last told candidates ``(k, *shape)`` and costs ``(k,)``, or None before a ``tell``.

        Copies; for warm starts, e.g. ``reset(candidates=shifted(x), costs=c)``.
        """
        if self._parents is None:
            return None
        return self._parents.copy(), self._parent_costs.copy()

    @property
    def result(self) -> OptimizeResult:
        x = None if self._x_best is None else self._x_best.copy()
        return OptimizeResult(x, float(self._f_best), self._generations, self._evaluations)

    def stop(self) -> dict[str, float]:
        """Termination reasons met, e.g. ``{"maxiter": 50}``; empty while the search goes on."""
        reasons: dict[str, float] = {}
        cfg = self.config
        if cfg.max_generations is not None and self._generations >= cfg.max_generations:
            reasons["maxiter"] = cfg.max_generations
        if self._last_costs is not None:
            finite = self._last_costs[np.isfinite(self._last_costs)]
            if finite.size and finite.max() - finite.min() <= cfg.tolfun:
                reasons["tolfun"] = cfg.tolfun
        return reasons

    # -- ask / tell ----------------------------------------------------------------------------
    def ask(self) -> np.ndarray:
        """The next generation, shape ``(population, *shape)``, inside the bounds."""
        if self._parents is None:
            return self._initial.copy()
        return self._breed(self._parents, self._parent_costs)

    def tell(self, population: np.ndarray, costs: np.ndarray) -> GeneticOptimizer:
        """Report the costs (population,) of candidates ``(population, *shape)``; returns ``self``.

        Non-finite costs (NaN, inf) rank last.
        """
        population = self._check_candidates(population, "population")
        costs = self._check_costs(costs, population.shape[0])
        best = int(np.argmin(costs))
        if costs[best] < self._f_best:
            self._f_best, self._x_best = float(costs[best]), population[best].copy()
        self._parents, self._parent_costs = population.copy(), costs
        self._last_costs = costs
        self._generations += 1
        self._evaluations += population.shape[0]
        self._scale *= self.config.mutation_decay
        return self

    def optimize(
        self,
        cost_fn: Callable[[np.ndarray], np.ndarray],
        generations: int | None = None,
        *,
        callback: Callable[[GeneticOptimizer], None] | None = None,
    ) -> GeneticOptimizer:
        """Run generations until ``generations`` more are done or :meth:`stop` says so.

        Args:
            cost_fn: batched cost, ``(population, *shape) -> (population,)``.
            generations: how many generations to run (default: until ``max_generations``).
            callback: called with ``self`` after every generation (e.g. for logging).

        Returns:
            ``self``; see :attr:`result`.
        """
        if generations is None and self.config.max_generations is None:
            raise ValueError("optimize needs generations or max_generations")
        target = None if generations is None else self._generations + int(generations)
        while (target is None or self._generations < target) and not self.stop():
            x = self.ask()
            self.tell(x, np.asarray(cost_fn(x), dtype=float))
            if callback is not None:
                callback(self)
        return self

    # -- breeding ------------------------------------------------------------------------------
    def _breed(self, parents: np.ndarray, costs: np.ndarray) -> np.ndarray:
        rng, cfg = self._rng, self.config
        n = cfg.population
        order = np.argsort(costs, kind="stable")
        rank = np.empty(len(costs), int)
        rank[order] = np.arange(len(costs))
        children = np.empty((n, *self.shape))
        n_elite = min(cfg.elite, len(costs))
        children[:n_elite] = parents[order[:n_elite]]
        m = n - n_elite
        if m == 0:
            return children
        ### Selection: tournaments on rank (the lower rank wins; order[r] holds rank r)
        entrants = rng.integers(0, len(costs), (2, m, cfg.tournament))
        winners = order[rank[entrants].min(axis=-1)]
        a, b = parents[winners[0]], parents[winners[1]]
        ### Crossover: blend (BLX-alpha) or uniform, per child with probability crossover_rate
        if cfg.crossover == "blend":
            low, high = np.minimum(a, b), np.maximum(a, b)
            widen = cfg.blend_alpha * (high - low)
            low, high = low - widen, high + widen
            mixed = uniform(rng, low, high)
        else:
            mixed = np.where(rng.random(a.shape) < 0.5, a, b)
        recombine = (rng.random(m) < cfg.crossover_rate).reshape((m,) + (1,) * len(self.shape))
        kids = np.where(recombine, mixed, a)
        ### Mutation: Gaussian per gene with probability mutation_rate, reflected into the box
        mutate = rng.random(kids.shape) < cfg.mutation_rate
        scale = np.full((m,) + (1,) * len(self.shape), self._scale)
        if cfg.mutation_floor is not None:
            span = np.log(cfg.mutation_floor / cfg.mutation_scale)
            scale = scale * np.exp(span * rng.random(scale.shape))
        noise = rng.standard_normal(kids.shape) * (scale * (self.upper - self.lower))
        children[n_elite:] = self._reflect(kids + mutate * noise)
        return children

    def _reflect(self, x: np.ndarray) -> np.ndarray:
        """Reflect coordinates at the bounds (period 2 * width), so the box is never left."""
        width = self.upper - self.lower
        y = np.mod(x - self.lower, 2.0 * width)
        return self.lower + np.where(y > width, 2.0 * width - y, y)

    def _clip(self, x: np.ndarray) -> np.ndarray:
        return np.clip(x, self.lower, self.upper)

    def _check_candidates(self, x: np.ndarray, what: str) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        if x.ndim != len(self.shape) + 1 or x.shape[1:] != self.shape:
            raise ValueError(f"{what} must have shape (k, *{self.shape}), got {x.shape}")
        check_finite(x, what)
        return x

    def _check_costs(self, costs: np.ndarray, n: int) -> np.ndarray:
        costs = np.asarray(costs, dtype=float)
        if costs.shape != (n,):
            raise ValueError(f"costs must have shape ({n},), got {costs.shape}")
        return np.where(np.isnan(costs), np.inf, costs)
