"""The progress of one run in simulated time, on stderr (``bench run``'s bar).

Only a display: nothing of it reaches the metrics, the logs or stdout.
"""

from __future__ import annotations

from collections.abc import Callable
from types import TracebackType
from typing import TextIO

from tqdm import tqdm

BAR_FORMAT = (
    "{desc}: {percentage:3.0f}%|{bar}| {n:.1f}/{total:.1f} s simulated "
    "[{elapsed}<{remaining}, {rate_fmt}]"
)


class RunProgress:
    """A bar of seconds simulated out of the scenario's expected length, with an ETA.

    :param label: the run being done (``3/6 bench-accel pid``).
    :param expected_s: the scenario's expected simulated length, s
        (:meth:`bench.scenarios.Scenario.expected_s`); a run that goes past it moves
        the total along, one that ends early fills the bar at its end.
    :param enabled: ``False``: no bar, and :attr:`hook` is ``None`` (no call per tick).
    """

    def __init__(self, label: str, expected_s: float, enabled: bool, file: TextIO) -> None:
        self.enabled = enabled
        self._bar = tqdm(
            total=expected_s,
            desc=label,
            unit="s",
            file=file,
            bar_format=BAR_FORMAT,
            disable=not enabled,
            leave=True,
        )

    @property
    def hook(self) -> Callable[[int], None] | None:
        """What the run calls with the tick reached (ms simulated); ``None`` when off."""
        return self.on_tick if self.enabled else None

    def on_tick(self, tick: int) -> None:
        """The run has reached ``tick`` ms of simulated time."""
        simulated = tick / 1000.0
        bar = self._bar
        if bar.total is not None and simulated > bar.total:
            bar.total = simulated
        if simulated > bar.n:
            bar.update(simulated - bar.n)

    def finish(self, simulated_s: float) -> None:
        """The run ended after ``simulated_s``: the bar full at that length."""
        bar = self._bar
        bar.total = simulated_s
        bar.update(simulated_s - bar.n)

    def close(self) -> None:
        self._bar.close()

    def __enter__(self) -> RunProgress:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
