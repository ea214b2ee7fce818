"""The logger protocol: what learners may report, with no dependency on a viewer."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

import numpy as np

__all__ = ["Logger", "NullLogger"]


class Logger(Protocol):
    """Receives what a run produces; :class:`NullLogger` drops it all at no cost."""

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
        """A state/action time series: times (T+1,), states (T+1, nx), actions (T, nu)."""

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
        """A 2-D animation of the cart-pole: cart positions and pole angles over ``times``."""

    def close(self) -> None:
        """Flush and close the recording."""


class NullLogger:
    """A logger that records nothing."""

    def log_run(self, *args: object, **kwargs: object) -> None:
        pass

    def log_cartpole(self, *args: object, **kwargs: object) -> None:
        pass

    def close(self) -> None:
        pass
