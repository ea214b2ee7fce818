"""Where a bench result came from, written into its JSON so that a figure can be traced."""

from __future__ import annotations

import subprocess
from collections.abc import Sequence
from datetime import datetime, timezone
from pathlib import Path

import rompla

__all__ = ["provenance"]


def provenance(argv: Sequence[str]) -> dict:
    """The command (``rompla`` and ``argv``), rompla's version, the git commit of the code that
    ran and whether its checkout had changes (both None outside a git checkout), and the UTC
    time."""
    return {
        "command": " ".join(["rompla", *argv]),
        "rompla": rompla.__version__,
        **_git(Path(rompla.__file__).resolve().parent),
        "date": datetime.now(timezone.utc).isoformat(timespec="seconds"),
    }


def _git(directory: Path) -> dict:
    def git(*args: str) -> str:
        return subprocess.run(
            ["git", "-C", str(directory), *args],
            capture_output=True,
            text=True,
            check=True,
            timeout=10,
        ).stdout.strip()

    try:
        commit = git("rev-parse", "HEAD")
        dirty = bool(git("status", "--porcelain", "--untracked-files=no"))
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}
    return {"commit": commit, "dirty": dirty}
