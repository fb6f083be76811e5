"""Ending a run cleanly on SIGINT/SIGTERM (:class:`StopFlag`)."""

from __future__ import annotations

import signal
from types import FrameType


class StopFlag:
    """Set by SIGINT/SIGTERM (or by hand); the drivers end the run cleanly when set."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self._previous: dict[int, object] = {}

    def __bool__(self) -> bool:
        return self.signum is not None

    def set(self, signum: int = signal.SIGTERM) -> None:
        self.signum = signum

    def _handler(self, signum: int, frame: FrameType | None) -> None:
        del frame
        self.signum = signum

    def install(self) -> StopFlag:
        """Catch SIGINT and SIGTERM until :meth:`restore`."""
        for signum in (signal.SIGINT, signal.SIGTERM):
            self._previous[signum] = signal.signal(signum, self._handler)
        return self

    def restore(self) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)  # type: ignore[arg-type]
        self._previous.clear()
