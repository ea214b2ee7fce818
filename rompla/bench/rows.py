"""A bench's rows as they come, in a JSON-lines file a rerun of the same bench goes on from."""

from __future__ import annotations

import json
from collections.abc import Callable, Hashable
from pathlib import Path

__all__ = ["RowsFile"]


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
