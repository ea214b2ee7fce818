"""A sweep file: which learning runs to make (tasks x settings grid x seeds) and how to judge them.

A sweep is a TOML file::

    tasks = ["mountain-car", {mjcf = "robot.xml", task = "robot_task.toml"}]
    seeds = [0, 1, 2, 3]          # or {first = 0, count = 10}
    phase = "both"                # or "1": phase 1 only

    [settings]                    # overrides of every run's derived settings
    "kipla.max_iterations" = 60

    [grid]                        # every combination of these values is a cell
    "kipla.replay_passes" = [0, 2]

    [evaluation]                  # of each learned controller (phase "both" only)
    episodes = 20
    noise = 0.1                   # force/torque std, as a fraction of the action half-range

Keys of ``[settings]`` and ``[grid]`` are dotted paths into
:class:`~rompla.phases.settings.Settings` (``kipla.planner.max_nodes``,
``phase2.mpc.horizon_blocks``, ...).  Paths of MJCF and task files
are relative to the sweep file.  Every cell's settings are built when the file is read, so a bad
field is named before any run starts.
"""

from __future__ import annotations

import itertools
import os
import re
import sys
from dataclasses import dataclass
from pathlib import Path

from rompla.phases.settings import Settings, derive_settings
from rompla.plants.base import Plant, ProcessNoise
from rompla.tasks.task import Task

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["Evaluation", "RunSpec", "SweepSpec", "TaskRef", "load_sweep"]

PHASES = ("both", "1")
_FIELDS = {"tasks", "seeds", "phase", "settings", "grid", "evaluation"}


@dataclass(frozen=True)
class TaskRef:
    """A built-in task's name, or an MJCF model with its task file."""

    name: str | None = None
    mjcf: str | None = None
    task_file: str | None = None

    @property
    def label(self) -> str:
        return self.name if self.name is not None else Path(self.mjcf).stem

    def load(
        self, *, noise: ProcessNoise | None = None, rng: int | None = None
    ) -> tuple[Plant, Task, dict | None]:
        """The plant (with ``noise``, seeded by ``rng``), the task and the task file's own
        settings table (None without one)."""
        if self.name is not None:
            from rompla.tasks.registry import make

            return (*make(self.name, noise=noise, rng=rng), None)
        from rompla.plants.mujoco_plant import MujocoPlant
        from rompla.tasks.task_file import load_task

        plant = MujocoPlant(self.mjcf, noise=noise, rng=rng)
        return (plant, *load_task(self.task_file, plant))


@dataclass(frozen=True)
class Evaluation:
    """``episodes`` noisy episodes of each learned controller, at a force/torque std of
    ``noise`` times the action half-range (0: none)."""

    episodes: int = 0
    noise: float = 0.1


@dataclass(frozen=True)
class RunSpec:
    """One learning run of a sweep: its folder name, task, settings overrides and seed."""

    name: str
    cell: str
    task: TaskRef
    overrides: dict
    seed: int
    phase: str
    evaluation: Evaluation

    def settings(self) -> tuple[Plant, Task, Settings]:
        """The plant, the task and the run's settings (derived, then the overrides)."""
        plant, task, own = self.task.load()
        settings = derive_settings(plant, task)
        if own is not None:
            settings = Settings.from_dict(own, base=settings)
        return plant, task, Settings.from_dict(self.overrides, base=settings)


@dataclass(frozen=True)
class SweepSpec:
    """The runs of a sweep file, in the order tasks, cells, seeds."""

    path: Path
    runs: tuple[RunSpec, ...]


def load_sweep(path: str | os.PathLike) -> SweepSpec:
    """Read and check a sweep file (see the module docstring).

    Raises:
        FileNotFoundError: no such sweep file, or a model or task file it names.
        ValueError: not TOML, or a missing, unknown or malformed field (named).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"sweep file not found: {path}")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"{path} is not a TOML sweep file: {err}") from err
    where = str(path)
    unknown = set(data) - _FIELDS
    if unknown:
        raise ValueError(f"{where}: unknown field(s) {sorted(unknown)}; known: {sorted(_FIELDS)}")
    tasks = [_task(entry, path.parent, f"{where}: tasks") for entry in _list(data, "tasks", where)]
    seeds = _seeds(data.get("seeds"), f"{where}: seeds")
    phase = str(data.get("phase", "both"))
    if phase not in PHASES:
        raise ValueError(f"{where}: phase must be one of {PHASES}, got {phase!r}")
    fixed = _table(data.get("settings", {}), f"{where}: settings")
    grid = _table(data.get("grid", {}), f"{where}: grid")
    for key, values in grid.items():
        if not isinstance(values, list) or not values:
            raise ValueError(f"{where}: grid.{key} must be a non-empty list, got {values!r}")
    evaluation = _evaluation(data.get("evaluation", {}), f"{where}: evaluation")
    runs = []
    for task in tasks:
        for values in itertools.product(*grid.values()):
            cell = dict(zip(grid, values))
            label = ",".join(f"{k}={v}" for k, v in cell.items()) or "defaults"
            cell_runs = [
                RunSpec(
                    name=_safe(f"{task.label}/{label}/seed-{seed}"),
                    cell=f"{task.label} {label}",
                    task=task,
                    overrides=_nested({**fixed, **cell}),
                    seed=seed,
                    phase=phase,
                    evaluation=evaluation,
                )
                for seed in seeds
            ]
            try:
                cell_runs[0].settings()
            except ValueError as err:
                raise ValueError(f"{where}: {task.label}, {label}: {err}") from err
            runs += cell_runs
    return SweepSpec(path=path, runs=tuple(runs))


def _list(data: dict, key: str, where: str) -> list:
    value = data.get(key)
    if not isinstance(value, list) or not value:
        raise ValueError(f"{where}: {key} must be a non-empty list, got {value!r}")
    return value


def _task(entry: object, base: Path, where: str) -> TaskRef:
    if isinstance(entry, str):
        return TaskRef(name=entry)  # an unknown name fails when the cells are built
    if isinstance(entry, dict) and set(entry) == {"mjcf", "task"}:
        files = {key: base / str(entry[key]) for key in ("mjcf", "task")}
        for key, file in files.items():
            if not file.is_file():
                raise FileNotFoundError(f"{where}: {key} file not found: {file}")
        return TaskRef(mjcf=str(files["mjcf"]), task_file=str(files["task"]))
    raise ValueError(
        f"{where}: each task is a built-in task's name or {{mjcf = FILE, task = FILE}}, "
        f"got {entry!r}"
    )


def _seeds(value: object, where: str) -> list[int]:
    if isinstance(value, dict) and set(value) == {"first", "count"}:
        first, count = value["first"], value["count"]
        if isinstance(first, int) and isinstance(count, int) and count >= 1:
            return list(range(first, first + count))
    elif isinstance(value, list) and value and all(isinstance(s, int) for s in value):
        if len(set(value)) == len(value):
            return list(value)
    raise ValueError(
        f"{where} must be a list of distinct integers or {{first = N, count = M}}, got {value!r}"
    )


def _table(value: object, where: str) -> dict:
    """A table of settings paths, flat: TOML's dotted keys (``kipla.max_iterations = 1``) come
    as nested tables, quoted ones (``"kipla.max_iterations" = 1``) as they are."""
    if not isinstance(value, dict):
        raise ValueError(f"{where} must be a table, got {value!r}")
    flat = {}
    for key, item in value.items():
        if isinstance(item, dict):
            flat |= {f"{key}.{k}": v for k, v in _table(item, where).items()}
        else:
            flat[key] = item
    return flat


def _evaluation(value: object, where: str) -> Evaluation:
    if not isinstance(value, dict):
        raise ValueError(f"{where} must be a table, got {value!r}")
    table = value
    unknown = set(table) - {"episodes", "noise"}
    if unknown:
        raise ValueError(f"{where}: unknown field(s) {sorted(unknown)}; known: episodes, noise")
    episodes, noise = table.get("episodes", 0), table.get("noise", 0.1)
    if not isinstance(episodes, int) or episodes < 0:
        raise ValueError(f"{where}: episodes must be an integer >= 0, got {episodes!r}")
    if not isinstance(noise, (int, float)) or not noise >= 0:
        raise ValueError(f"{where}: noise must be a number >= 0, got {noise!r}")
    return Evaluation(episodes=episodes, noise=float(noise))


def _nested(dotted: dict) -> dict:
    """``{"a.b": 1, "a.c": 2}`` -> ``{"a": {"b": 1, "c": 2}}``."""
    out: dict = {}
    for key, value in dotted.items():
        *parents, leaf = key.split(".")
        node = out
        for part in parents:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ValueError(f"settings path {key!r} runs through a value")
        node[leaf] = value
    return out


def _safe(name: str) -> str:
    """A run's folder name: path separators kept, anything else unusual replaced."""
    return re.sub(r"[^A-Za-z0-9_.,=/+-]", "_", name)
