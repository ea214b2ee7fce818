"""Tasks written in TOML files, for one's own MJCF model: ``rompla learn robot.xml --task t.toml``.

A task file names its vectors by state (or lists them in the plant's state order)::

    name = "my-cartpole"                  # optional: the file's name without .toml
    horizon = 10.0                        # s
    start = {theta = -3.14159, theta_dot = 0.0, x_dot = 0.0, x = 2.0}
    goal = {theta = 0.0, theta_dot = 0.0, x_dot = 0.0, x = 0.0}
    tolerance = {theta = 0.2, theta_dot = 1.0, x_dot = 0.5, x = 0.3}
    sample_low = {theta = -3.14159, theta_dot = -10.0, x_dot = -5.0, x = -2.4}
    sample_high = {theta = 3.14159, theta_dot = 10.0, x_dot = 5.0, x = 2.4}
    # weights = {...}                     # optional: 2 / (sample_high - sample_low)
    # start_low = {...}, start_high = {...}   # optional: episodes start uniformly in this box
    [hold]                                # optional: the angles, 1.5 x tolerance, to the end
    names = ["theta"]
    seconds = 3.0
    [settings]                            # optional: the layout of a run's settings.json
    kipla = {max_iterations = 50}

The angles come from the plant (its unlimited hinges).
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np

from rompla.tasks.task import Hold, Task

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

__all__ = ["load_task"]

_VECTORS = ("start", "goal", "tolerance", "sample_low", "sample_high")
_START_BOX = ("start_low", "start_high")
_KNOWN = {"name", "horizon", "weights", "hold", "settings", *_VECTORS, *_START_BOX}


def load_task(
    path: str | os.PathLike,
    plant: object,
    *,
    start: np.ndarray | None = None,
    name: str | None = None,
) -> tuple[Task, dict | None]:
    """The task in ``path`` for ``plant``, and its ``[settings]`` table (None without one).

    Args:
        path: the TOML file.
        plant: names the states (and says which are angles).
        start: (nx,) where the plant's own draw starts it (a dm_control suite task): the file
            then gives no ``start`` and the task's episodes start in the plant's draw
            (``Task.plant_start``).
        name: the task's name, which the file then does not give (a suite task's is the
            suite's).

    Raises:
        FileNotFoundError: no such file.
        ValueError: not TOML, or a missing, unknown, malformed or (with ``start`` or ``name``)
            superfluous field (named).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"task file not found: {path}")
    try:
        data = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"{path} is not a TOML task file: {err}") from err
    unknown = set(data) - _KNOWN
    if unknown:
        raise ValueError(f"{path}: unknown field(s) {sorted(unknown)}; known: {sorted(_KNOWN)}")
    names = tuple(plant.state_names)
    given = {"start": start is not None, "name": name is not None}
    extra = [field for field, fixed in given.items() if fixed and field in data]
    if extra:
        raise ValueError(f"{path}: {extra} come from the plant here; the file must not set them")
    fields = [f for f in _VECTORS if not (f == "start" and start is not None)]
    missing = [field for field in (*fields, "horizon") if field not in data]
    if missing:
        raise ValueError(f"{path}: missing field(s) {missing}")
    vectors = {field: _vector(data[field], names, f"{path}: {field}") for field in fields}
    if start is not None:
        vectors["start"] = np.asarray(start, dtype=float)
    weights = data.get("weights")
    if weights is None:
        span = vectors["sample_high"] - vectors["sample_low"]
        weights = 2.0 / np.where(span > 0, span, np.nan)
    else:
        weights = _vector(weights, names, f"{path}: weights")
    box = {
        field: _vector(data[field], names, f"{path}: {field}")
        for field in _START_BOX
        if field in data
    }
    hold = data.get("hold")
    try:
        task = Task(
            name=name if name is not None else str(data.get("name", path.stem)),
            state_names=names,
            weights=weights,
            periodic=plant.periodic,
            horizon=float(data["horizon"]),
            hold=None if hold is None else Hold(**hold),
            plant_start=start is not None,
            **vectors,
            **box,
        )
    except (TypeError, ValueError) as err:
        raise ValueError(f"{path}: {err}") from err
    settings = data.get("settings")
    if settings is not None and not isinstance(settings, dict):
        raise ValueError(f"{path}: settings must be a table")
    return task, settings


def _vector(value: object, names: tuple[str, ...], where: str) -> np.ndarray:
    if isinstance(value, dict):
        unknown = set(value) - set(names)
        missing = [n for n in names if n not in value]
        if unknown or missing:
            raise ValueError(
                f"{where} must name every state {list(names)}: unknown {sorted(unknown)}, "
                f"missing {missing}"
            )
        value = [value[n] for n in names]
    try:
        out = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{where} must be numbers, got {value!r}") from None
    if out.shape != (len(names),):
        raise ValueError(f"{where} must have {len(names)} values {list(names)}, got {value!r}")
    return out
