"""What a driver measured about one node's run (:class:`RuntimeStats`), and what a
node measures of its own steps (:class:`StepTimes`)."""

from __future__ import annotations

import math
import statistics
from array import array
from dataclasses import dataclass, field

from dbc.runtime.node import TICK_S


def _p99(ordered: list[float]) -> float:
    """The 99th percentile of sorted values (nearest rank: the smallest value that at
    least 99 % of them do not exceed)."""
    return ordered[min(len(ordered) - 1, math.ceil(0.99 * len(ordered)) - 1)]


class StepTimes:
    """CPU time of each of a node's steps, as the node measures it around its ``step``.

    The clock is :func:`time.thread_time`: the CPU time of the thread that steps the
    node, so neither the time the scheduler gives other processes (a loaded machine
    preempts a step for milliseconds; wall time would report that as the step's) nor
    other threads of the process (a bus backend's reader, the driver's own work under
    ``inproc``, where every node shares the thread but each is timed around its own
    step only) count. It is the cost of the step itself, the figure a 1 ms control
    task is budgeted in, and it means the same under every clock.
    """

    #: the clock's name, as the stats file says it
    CLOCK = "thread_time"

    def __init__(self) -> None:
        #: one entry per step, s
        self.cpu_s: array = array("d")

    def add(self, seconds: float) -> None:
        """Count one step that took ``seconds`` of CPU time."""
        self.cpu_s.append(seconds)

    def summary(self) -> dict[str, float | int | str]:
        """Steps, mean, p99 and max step CPU time in ms, and the clock; ``{}`` before
        the first step."""
        if not self.cpu_s:
            return {}
        ordered = sorted(self.cpu_s)
        return {
            "steps": len(ordered),
            "mean_ms": round(statistics.fmean(ordered) * 1e3, 4),
            "p99_ms": round(_p99(ordered) * 1e3, 4),
            "max_ms": round(ordered[-1] * 1e3, 4),
            "clock": self.CLOCK,
        }


@dataclass
class RuntimeStats:
    """What a driver measured about one node's run."""

    node: str
    clock: str
    #: simulated ticks (ms) the run covered
    ticks: int = 0
    #: ticks on which the node stepped (every ``period`` ticks)
    steps: int = 0
    frames_sent: int = 0
    frames_received: int = 0
    #: datagrams or frames the transport could not turn into a CAN frame
    transport_errors: int = 0
    #: wall and CPU time of the ticks (lockstep: from the first tick, after joining)
    wall_s: float = 0.0
    cpu_s: float = 0.0
    #: lockstep: wall time spent waiting for every participant to join
    join_s: float = 0.0
    #: realtime only: lateness of each tick start, in s
    lateness_s: array = field(default_factory=lambda: array("d"))
    overruns: int = 0  # realtime: a tick started after the next one was due
    #: realtime: ticks never run because the node fell more than its maximum lag behind
    ticks_skipped: int = 0
    sync_resends: int = 0  # lockstep master: SIM_SYNC said again (a frame was lost)
    #: lockstep: SIM frames refused, by kind (``foreign_session``: another run's session)
    sim_refused: dict[str, int] = field(default_factory=dict)
    deadline_misses: int = 0  # realtime: a tick late by more than the budget
    #: realtime with managed garbage collection: collections run in a tick's slack
    gc_collections: int = 0
    gc_max_s: float = 0.0  # the longest of them
    interrupted: bool = False
    end_state: str = "finished"

    @property
    def rtf(self) -> float:
        """Real-time factor: simulated time over wall time."""
        return self.ticks * TICK_S / self.wall_s if self.wall_s > 0 else math.inf

    def lateness_summary(self) -> dict[str, float]:
        """Median, p99 and max lateness in ms (realtime runs)."""
        if not self.lateness_s:
            return {}
        ordered = sorted(self.lateness_s)
        return {
            "median_ms": statistics.median(ordered) * 1e3,
            "p99_ms": _p99(ordered) * 1e3,
            "max_ms": ordered[-1] * 1e3,
        }
