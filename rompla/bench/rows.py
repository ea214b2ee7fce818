"""A bench's rows as they come, in a JSON-lines file a rerun of the same bench goes on from."""

from __future__ import annotations

import json
from collections.abc import Callable, Hashable, Sequence
from pathlib import Path

from rompla.sweeps.executor import Executor, JobError, or_local, run_jobs

__all__ = ["RowsFile", "run_rows"]


class RowsFile:
    """``path``'s first line is the bench's header (what it ran with); each later line a row.

    Args:
        path: the file (None: nothing is read or written).
        header: the bench and its options; a file with another header is refused.
        key: a row's identity, e.g. its task and seed.

    Raises:
        ValueError: ``path`` holds the rows of another bench run.
    """

    def __init__(
        self, path: str | Path | None, header: dict, key: Callable[[dict], Hashable]
    ) -> None:
        self.path = None if path is None else Path(path)
        self.done: dict[Hashable, dict] = {}
        if self.path is None:
            return
        if not self.path.is_file():
            self.path.write_text(json.dumps(header) + "\n")
            return
        lines = [json.loads(line) for line in self.path.read_text().splitlines() if line.strip()]
        if not lines or lines[0] != header:
            raise ValueError(
                f"{self.path} holds rows of another bench run (its first line is {lines[:1]}, "
                f"expected {header}); pass another --rows file"
            )
        self.done = {key(row): row for row in lines[1:]}

    def append(self, row: dict) -> None:
        if self.path is not None:
            with self.path.open("a") as f:
                f.write(json.dumps(row) + "\n")


def run_rows(
    rows_file: RowsFile,
    keys: Sequence[tuple],
    job: Callable[..., dict],
    args: Callable[[tuple], tuple],
    *,
    executor: Executor | None,
    on_row: Callable[[dict], None] | None,
    failed: Callable[[tuple, JobError], dict],
) -> list[dict]:
    """The rows of ``keys``, in order: a finished one from ``rows_file``, else ``job(*args(key))``
    on ``executor`` (default: a local process per core), appended to the file as it comes.  A
    job that raised gives ``failed(key, error)``, reported (``on_row``) but not recorded, so
    that a rerun tries it again."""
    rows: dict[tuple, dict] = {}

    def accept(key: tuple, row: dict | JobError) -> None:
        if isinstance(row, JobError):
            row = failed(key, row)
        else:
            rows_file.append(row)
        rows[key] = row
        if on_row is not None:
            on_row(row)

    for key in keys:
        if key in rows_file.done:
            rows[key] = rows_file.done[key]
            if on_row is not None:
                on_row(rows[key])
    jobs = [(k, job, args(k)) for k in keys if k not in rows]
    with or_local(executor) as executor:
        run_jobs(executor, jobs, on_done=accept)
    return [rows[k] for k in keys]
