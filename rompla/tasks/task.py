"""Tasks: where to start, where to go, how to measure the way."""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from rompla.utils import as_rng, check_finite, uniform, wrap_angles

__all__ = ["Hold", "Task"]


def _vector(value: object, n: int, what: str) -> np.ndarray:
    out = np.array(np.broadcast_to(np.asarray(value, dtype=float), (n,)))
    check_finite(out, what)
    out.setflags(write=False)
    return out


@dataclass(frozen=True)
class Hold:
    """What must hold once the goal region is reached, for an episode to succeed.

    Attributes:
        names: the state dimensions held, by name; an empty tuple holds nothing (reaching the
            goal is enough, as for the mountain car's flag).
        scale: each held dimension stays within ``scale`` times its goal tolerance of the goal.
        seconds: for how long after the first entry into the goal region (None: to the end of
            the episode).
    """

    names: tuple[str, ...]
    scale: float = 1.5
    seconds: float | None = None

    def __post_init__(self) -> None:
        object.__setattr__(self, "names", tuple(self.names))
        if not (np.isfinite(self.scale) and self.scale > 0):
            raise ValueError(f"Hold.scale must be finite and > 0, got {self.scale!r}")
        if self.seconds is not None and not (np.isfinite(self.seconds) and self.seconds > 0):
            raise ValueError(f"Hold.seconds must be > 0 or None, got {self.seconds!r}")


@dataclass(frozen=True, eq=False)
class Task:
    """A goal-reaching task over a plant's state space.

    Attributes:
        name: registry name, e.g. ``"cartpole-swingup"``.
        state_names: names of the state dimensions, shape (nx,).
        start: start state, shape (nx,).
        goal: goal state, shape (nx,).
        tolerance: per-dimension half-widths of the goal region, shape (nx,).
        weights: metric weights, shape (nx,): ``distance = ||weights * (a - b)||``.
        sample_low, sample_high: the box the planner samples states in, shape (nx,).
        periodic: bool, shape (nx,): angle dimensions, wrapped in differences.
        horizon: the longest plan or episode, in seconds.
        hold: what must hold after the goal is reached; default the angles (the periodic
            dimensions: a pole must stay up) within 1.5 times their tolerance to the episode's
            end, and nothing for a task without angles.  Its names must be state names.
        start_low, start_high: the box episodes start in, uniformly (shape (nx,), both or
            neither; ``low == high`` in a dimension fixes it); None: every episode starts in
            :attr:`start`.  Phase 1 plans from :attr:`start` either way; the controller must
            serve the whole box (:meth:`draw_start`).
        plant_start: episodes start where the plant's own ``reset(None, seed=...)`` puts it:
            the initial-state draw of a dm_control suite task or a Gymnasium environment.
            :attr:`start` is then one such draw, the one phase 1 plans from.  Not with a box.
    """

    name: str
    state_names: tuple[str, ...]
    start: np.ndarray
    goal: np.ndarray
    tolerance: np.ndarray
    weights: np.ndarray
    sample_low: np.ndarray
    sample_high: np.ndarray
    periodic: np.ndarray = field(default=None)  # type: ignore[assignment]
    horizon: float = 10.0
    hold: Hold | None = None
    start_low: np.ndarray | None = None
    start_high: np.ndarray | None = None
    plant_start: bool = False

    def __post_init__(self) -> None:
        n = len(self.state_names)
        for attr in ("start", "goal", "tolerance", "weights", "sample_low", "sample_high"):
            object.__setattr__(self, attr, _vector(getattr(self, attr), n, f"Task.{attr}"))
        periodic = np.zeros(n, bool) if self.periodic is None else np.asarray(self.periodic, bool)
        if periodic.shape != (n,):
            raise ValueError(f"Task.periodic must have shape ({n},), got {periodic.shape}")
        periodic.setflags(write=False)
        object.__setattr__(self, "periodic", periodic)
        if np.any(self.tolerance <= 0) or np.any(self.weights < 0):
            raise ValueError("Task.tolerance must be > 0 and Task.weights >= 0")
        if np.any(self.sample_low >= self.sample_high):
            raise ValueError("Task.sample_low must be below Task.sample_high in every dimension")
        if not self.horizon > 0:
            raise ValueError(f"Task.horizon must be > 0 seconds, got {self.horizon}")
        hold = self.hold
        if hold is None:
            hold = Hold(tuple(np.asarray(self.state_names)[periodic]))
        if not isinstance(hold, Hold):
            raise ValueError(f"Task.hold must be a Hold, got {type(hold).__name__}")
        unknown = [name for name in hold.names if name not in self.state_names]
        if unknown:
            raise ValueError(f"Task.hold names {unknown} are not state names {self.state_names}")
        object.__setattr__(self, "hold", hold)
        self._check_start_box(n)

    def _check_start_box(self, n: int) -> None:
        if (self.start_low is None) != (self.start_high is None):
            raise ValueError("Task.start_low and Task.start_high are given together or not at all")
        if self.start_low is None:
            return
        if self.plant_start:
            raise ValueError("Task.plant_start draws starts from the plant; it takes no start box")
        for attr in ("start_low", "start_high"):
            object.__setattr__(self, attr, _vector(getattr(self, attr), n, f"Task.{attr}"))
        if np.any(self.start_low > self.start_high):
            raise ValueError(
                f"Task.start_low {self.start_low.tolist()} must not exceed Task.start_high "
                f"{self.start_high.tolist()} in any dimension"
            )

    @property
    def has_start_box(self) -> bool:
        """Whether episodes start in a box of states rather than in :attr:`start`."""
        return self.start_low is not None

    def draw_start(self, rng: np.random.Generator | int | None) -> np.ndarray:
        """An episode's start (nx,): uniform in the start box, angles wrapped; without a box,
        :attr:`start` (no draw is made).  A :attr:`plant_start` task's draw is the plant's
        (:func:`rompla.phases.episodes.draw_start`)."""
        if not self.has_start_box:
            return self.start.copy()
        return wrap_angles(as_rng(rng).uniform(self.start_low, self.start_high), self.periodic)

    def with_start_box(self, low: np.ndarray, high: np.ndarray) -> Task:
        """This task with episodes starting uniformly in ``[low, high]`` (nx,), instead of in
        :attr:`start` or the plant's draw."""
        return replace(self, start_low=low, start_high=high, plant_start=False)

    @property
    def state_dim(self) -> int:
        return len(self.state_names)

    def difference(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """``a - b`` with angles wrapped into [-pi, pi); broadcasts over (..., nx)."""
        return wrap_angles(np.asarray(a, dtype=float) - np.asarray(b, dtype=float), self.periodic)

    def distance(self, a: np.ndarray, b: np.ndarray | None = None) -> np.ndarray:
        """Weighted distance between states (default: to the goal); shape (...,)."""
        b = self.goal if b is None else b
        return np.linalg.norm(self.difference(a, b) * self.weights, axis=-1)

    def is_goal(self, states: np.ndarray) -> np.ndarray:
        """Whether states (..., nx) lie in the goal region; shape (...,).

        Edges count as inside, to 1e-12, so that a box written in decimals holds its own edge.
        """
        excess = np.abs(self.difference(states, self.goal)) - self.tolerance
        return np.all(excess <= 1e-12, axis=-1)

    @property
    def hold_bounds(self) -> tuple[list[int], np.ndarray]:
        """The state indices of :attr:`hold`'s dimensions, and how far each may stray from the
        goal (``hold.scale`` times its tolerance; shape (len(hold.names),))."""
        index = [self.state_names.index(name) for name in self.hold.names]
        return index, self.hold.scale * self.tolerance[index]

    def holds(self, states: np.ndarray) -> np.ndarray:
        """Whether states (..., nx) satisfy :attr:`hold`'s bounds around the goal; shape (...,)."""
        index, half = self.hold_bounds
        return np.all(np.abs(self.difference(states, self.goal)[..., index]) < half, axis=-1)

    def sample(self, rng: np.random.Generator | int | None, n: int | None = None) -> np.ndarray:
        """Uniform states in the sampling box; shape (nx,) or (n, nx)."""
        size = None if n is None else (n, self.state_dim)
        return uniform(as_rng(rng), self.sample_low, self.sample_high, size)

    def to_dict(self) -> dict[str, object]:
        """All fields, JSON-ready; :meth:`from_dict` inverts it."""
        out: dict[str, object] = {"name": self.name, "state_names": list(self.state_names)}
        out.update({attr: getattr(self, attr).tolist() for attr in _ARRAY_FIELDS})
        out["horizon"] = self.horizon
        if self.has_start_box:
            out["start_low"], out["start_high"] = self.start_low.tolist(), self.start_high.tolist()
        if self.plant_start:
            out["plant_start"] = True
        out["hold"] = {
            "names": list(self.hold.names),
            **{k: getattr(self.hold, k) for k in ("scale", "seconds")},
        }
        return out

    @classmethod
    def from_dict(cls, data: dict[str, object]) -> Task:
        """The task :meth:`to_dict` wrote.

        Raises:
            ValueError: missing or malformed fields.
        """
        try:
            arrays = {attr: data[attr] for attr in _ARRAY_FIELDS}
            hold = data.get("hold")
            return cls(
                name=data["name"],
                state_names=tuple(data["state_names"]),
                horizon=data["horizon"],
                hold=None if hold is None else Hold(**hold),
                start_low=data.get("start_low"),
                start_high=data.get("start_high"),
                plant_start=bool(data.get("plant_start", False)),
                **arrays,
            )
        except (KeyError, TypeError) as err:
            raise ValueError(f"not a task description: {err}") from err


_ARRAY_FIELDS = ("start", "goal", "tolerance", "weights", "sample_low", "sample_high", "periodic")
