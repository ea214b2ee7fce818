"""Run folders on disk: JSON written atomically, and checkpoints of learning runs (model, data
arrays, history and RNG), written crash-safe.

A checkpoint is a folder.  The model and array files carry the number of the completed step they
belong to, and ``state.json`` (which names them) is replaced last and atomically, so a run killed at
any moment leaves a consistent checkpoint of some completed step.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["Checkpoint", "load_checkpoint", "save_checkpoint", "write_json"]

FORMAT_VERSION = 1


@dataclass
class Checkpoint:
    """What :func:`load_checkpoint` returns."""

    kind: str
    task: str
    step: int
    model: Any  # what ``load_model`` read; None: the run had no learned model to save (yet)
    arrays: dict[str, np.ndarray]
    rng_state: dict
    payload: dict


def save_checkpoint(
    directory: str | os.PathLike,
    *,
    kind: str,
    task: str,
    step: int,
    model: Any,
    arrays: dict[str, np.ndarray],
    rng: np.random.Generator,
    payload: dict,
) -> None:
    """Write a checkpoint of completed step ``step`` into ``directory``.

    Args:
        kind: what wrote it (``"kipla"``, ``"phase2"``); checked on load.
        task: the task's name; checked on load.
        model: saved with its ``save(path)`` when it has learned something (``n_samples_seen``;
            a true model has nothing to save).
        arrays: named arrays (e.g. the transitions seen so far).
        rng: the generator whose state continues the run.
        payload: JSON-ready data (history, configuration).
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    model_file = f"model-{step}.npz" if getattr(model, "n_samples_seen", 0) else None
    if model_file is not None:
        model.save(directory / model_file)
    data_file = f"data-{step}.npz"
    np.savez(directory / data_file, **arrays)
    state = {
        "format_version": FORMAT_VERSION,
        "kind": kind,
        "task": task,
        "step": step,
        "model_file": model_file,
        "data_file": data_file,
        "rng_state": rng.bit_generator.state,
        "payload": payload,
    }
    write_json(directory / "state.json", state)
    keep = {data_file, model_file, model_file and model_file.replace(".npz", ".json")}
    for old in [*directory.glob("model-*"), *directory.glob("data-*")]:
        if old.name not in keep:
            old.unlink()


def load_checkpoint(
    directory: str | os.PathLike,
    *,
    kind: str,
    task: str,
    load_model: Callable[[Path], Any],
) -> Checkpoint:
    """Read the checkpoint in ``directory``; ``load_model(path)`` reads its model file (e.g.
    ``LWPRModel.load``), so that this module depends on no model.

    Raises:
        FileNotFoundError: no checkpoint there.
        ValueError: not a checkpoint of ``kind`` for ``task``, or of another format.
    """
    directory = Path(directory)
    state_path = directory / "state.json"
    if not state_path.is_file():
        raise FileNotFoundError(f"no {kind} checkpoint (state.json) in {directory}")
    try:
        state = json.loads(state_path.read_text())
        version, found_kind, found_task = state["format_version"], state["kind"], state["task"]
    except (json.JSONDecodeError, KeyError, TypeError) as err:
        raise ValueError(f"{state_path} is not a {kind} checkpoint: {err}") from err
    if version != FORMAT_VERSION or found_kind != kind:
        raise ValueError(
            f"{state_path} is a {found_kind!r} checkpoint of format {version}, "
            f"not {kind!r} of format {FORMAT_VERSION}"
        )
    if found_task != task:
        raise ValueError(f"checkpoint is of task {found_task!r}, not {task!r}")
    model = None
    if state["model_file"] is not None:
        model = load_model(directory / state["model_file"])
    with np.load(directory / state["data_file"]) as f:
        arrays = {name: f[name] for name in f.files}
    return Checkpoint(
        kind, found_task, int(state["step"]), model, arrays, state["rng_state"], state["payload"]
    )


def write_json(path: str | os.PathLike, payload: dict) -> None:
    """Write ``payload`` as JSON, atomically (a reader never sees half a file), creating its
    folder; numpy scalars are written as floats."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(payload, indent=2, default=float))
    os.replace(tmp, path)
