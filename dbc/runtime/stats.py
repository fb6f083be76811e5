"""What a driver measured about one node's run (:class:`RuntimeStats`)."""

from __future__ import annotations

import math
import statistics
from array import array
from dataclasses import dataclass, field

from dbc.runtime.node import TICK_S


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
        p99 = ordered[min(len(ordered) - 1, math.ceil(0.99 * len(ordered)) - 1)]
        return {
            "median_ms": statistics.median(ordered) * 1e3,
            "p99_ms": p99 * 1e3,
            "max_ms": ordered[-1] * 1e3,
        }
