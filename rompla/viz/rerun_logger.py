"""The one module that imports ``rerun``: it streams runs to an ``.rrd`` file or a viewer."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from types import TracebackType

import numpy as np
import rerun as rr

__all__ = ["RerunLogger"]

_TIME = "sim_time"


class RerunLogger:
    """Records to ``save_path`` (an ``.rrd`` file) and/or a spawned viewer.

    Args:
        app_id: the Rerun application id.
        save_path: the ``.rrd`` file to write; parent folders are created.
        spawn: also start a viewer (off by default: runs are headless).

    Raises:
        ValueError: neither a file nor a viewer was asked for.
    """

    def __init__(
        self, app_id: str = "rompla", *, save_path: str | Path | None = None, spawn: bool = False
    ) -> None:
        if save_path is None and not spawn:
            raise ValueError(
                "RerunLogger needs save_path or spawn=True (use NullLogger for neither)"
            )
        self.save_path = None if save_path is None else Path(save_path)
        self.rec = rr.RecordingStream(app_id)
        if spawn:
            self.rec.spawn()
        if self.save_path is not None:
            self.save_path.parent.mkdir(parents=True, exist_ok=True)
            self.rec.save(str(self.save_path))

    def __enter__(self) -> RerunLogger:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def log_run(
        self,
        path: str,
        times: np.ndarray,
        states: np.ndarray,
        actions: np.ndarray,
        *,
        state_names: Sequence[str],
        action_names: Sequence[str],
    ) -> None:
        """Time series of each state and action under ``path/state/<name>``, ``path/action/…``."""
        times = np.asarray(times, dtype=float)
        for name, column in zip(state_names, np.asarray(states).T):
            self._series(f"{path}/state/{name}", times, column, name)
        for name, column in zip(action_names, np.asarray(actions).T):
            self._series(f"{path}/action/{name}", times[: len(column)], column, name)

    def _series(self, entity: str, times: np.ndarray, values: np.ndarray, name: str) -> None:
        self.rec.log(entity, rr.SeriesLines(names=name), static=True)
        self.rec.send_columns(
            entity,
            indexes=[rr.TimeColumn(_TIME, duration=times)],
            columns=rr.Scalars.columns(scalars=np.asarray(values, dtype=float)),
        )

    def log_cartpole(
        self,
        path: str,
        times: np.ndarray,
        x: np.ndarray,
        theta: np.ndarray,
        *,
        rail: float,
        pole_length: float,
    ) -> None:
        """The cart (a box), the pole (a line) and the rail, one frame per time.

        Rerun's 2-D y axis points down, so heights are negated to show the pole upright.
        """
        self.rec.log(
            f"{path}/rail",
            rr.LineStrips2D([[[-rail, 0.0], [rail, 0.0]]], colors=[[150, 150, 150]]),
            static=True,
        )
        for t, xc, th in zip(times, x, theta):
            self.rec.set_time(_TIME, duration=float(t))
            tip = [xc + pole_length * np.sin(th), -pole_length * np.cos(th)]
            self.rec.log(f"{path}/cart", rr.Boxes2D(centers=[[xc, 0.0]], half_sizes=[[0.2, 0.1]]))
            self.rec.log(
                f"{path}/pole",
                rr.LineStrips2D([[[xc, 0.0], tip]], radii=0.02, colors=[[80, 160, 230]]),
            )

    def close(self) -> None:
        """Flush everything to the file or viewer."""
        self.rec.flush()
        self.rec.disconnect()
