"""The ``realtime`` clock (HIL): a node on the wall clock, 1 ms ticks (:class:`RealtimeLoop`)."""

from __future__ import annotations

import gc
import time
from collections.abc import Callable

import can

from dbc.database import Contract
from dbc.j1939 import source_address
from dbc.runtime.bus_io import (
    TRANSPORT_ERRORS,
    EchoFilter,
    daq_sender,
    echoes_own_frames,
    own_addresses,
    sender,
)
from dbc.runtime.gc_policy import SlackCollector, automatic_gc_off
from dbc.runtime.node import TICK_S, Node
from dbc.runtime.stats import RuntimeStats
from dbc.runtime.stop_flag import StopFlag


class RealtimeLoop:
    """Runs a node on the wall clock (HIL): 1 ms ticks, sleep then spin.

    Each wait sleeps until ``spin_s`` before the tick is due, then spends that
    spin window reading the frames already queued (they are handed to the node
    with the coming tick's time, as if read when it starts) as long as
    ``drain_guard_s`` is left, then spins until the tick is due. At the tick's
    start it reads what came in since, then steps.

    :param period_ms: the node steps on ticks divisible by this; it reads the
        bus every tick.
    :param spin_s: the last part of each wait is spent spinning, not sleeping
        (``time.sleep`` overshoots by up to a scheduler quantum).
    :param drain_guard_s: no frame is read in the spin window later than this
        before the tick is due (reading one must not make the tick late).
    :param deadline_budget_s: a tick starting later than this counts as a
        deadline miss.
    :param max_lag_s: a tick starting later than this is not run late: the loop
        skips to the tick now due, and every tick it skipped counts as a deadline
        miss (``ticks_skipped``). A node on an overloaded host (a Python node at 1 kHz
        needs most of a core) then keeps its clock on the wall clock, as an ECU's
        task that overruns loses its activations, instead of running ticks back to
        back seconds behind the bus: its receive stamps and time-outs stay in wall
        milliseconds and it recovers as soon as the host does. The node's step gets
        the jump in its tick (the TCU's core and the plant integrate over it).
    :param manage_gc: run Python's cyclic garbage collector after a tick's work
        when at least :data:`~dbc.runtime.gc_policy.GC_SLACK_S` is left before the
        next tick, at gc's own thresholds (not CPython's extra rule that holds a
        full collection back until a quarter of the long-lived objects are new),
        instead of wherever an allocation trips it (openpilot's realtime processes
        switch it off altogether); without the slack, only a generation
        :data:`~dbc.runtime.gc_policy.GC_OVERDUE_FACTOR` times over its threshold is
        collected, and that can make the next tick late. Objects alive at the start
        are frozen (never traversed again) unless the caller froze them already;
        automatic collection is switched on again when the loop ends. A loop
        started while gc is off (e.g. inside another managed loop) leaves gc
        alone. The policy is :mod:`dbc.runtime.gc_policy`.
    :param collect: ``gc.collect`` (a test hook).
    """

    def __init__(
        self,
        bus: can.BusABC,
        node: Node,
        contract: Contract,
        period_ms: int = 1,
        spin_s: float = 0.0002,
        deadline_budget_s: float = 0.0005,
        stop: StopFlag | None = None,
        on_tick: Callable[[int], None] | None = None,
        clock: Callable[[], float] = time.perf_counter,
        sleep: Callable[[float], None] = time.sleep,
        drain_guard_s: float = 0.0001,
        manage_gc: bool = True,
        collect: Callable[[int], int] = gc.collect,
        daq_bus: can.BusABC | None = None,
        max_lag_s: float = 0.010,
    ) -> None:
        self.max_lag_s = max_lag_s
        self.bus = bus
        self.manage_gc = manage_gc
        self.node = node
        self.period_ms = period_ms
        self.spin_s = spin_s
        self.drain_guard_s = drain_guard_s
        self.deadline_budget_s = deadline_budget_s
        self.stop = stop if stop is not None else StopFlag()
        self.on_tick = on_tick
        self.clock = clock
        self.sleep = sleep
        self.own = own_addresses(contract, node)
        self.echo = EchoFilter(echoes_own_frames(bus))
        self._send_frame = sender(bus, self.echo)
        if daq_bus is not None:  # the DAQ stream on its own bus (--daq-channel)
            self._send_frame = daq_sender(contract, self._send_frame, daq_bus)
        self.stats = RuntimeStats(node.identities[0], "realtime")
        #: the garbage collections in the slack (with ``manage_gc``)
        self.collector = SlackCollector(self.stats, clock, collect)

    def _drain(self, now_ms: int, until: float | None = None) -> None:
        """Hand over the queued frames (as long as ``clock() < until``, if given)."""
        stats, own, receive, recv, clock, source_of = (
            self.stats,
            self.own,
            self.node.receive,
            self.bus.recv,
            self.clock,
            source_address,
        )
        while until is None or clock() < until:
            try:
                msg = recv(0.0)
            except TRANSPORT_ERRORS:
                stats.transport_errors += 1
                continue
            if msg is None:
                return
            if source_of(msg.arbitration_id) in own and self.echo.is_echo(msg):
                continue
            stats.frames_received += 1
            receive(msg, now_ms)

    def run(self, max_ticks: int | None = None) -> RuntimeStats:
        """Run until the node finishes, ``max_ticks`` or a stop signal."""
        with automatic_gc_off(self.manage_gc) as managed:
            return self._run(max_ticks, managed)

    def _run(self, max_ticks: int | None, managed: bool) -> RuntimeStats:
        wall0, cpu0 = time.perf_counter(), time.process_time()
        clock, sleep, stats, stop, node, send = (
            self.clock,
            self.sleep,
            self.stats,
            self.stop,
            self.node,
            self._send_frame,
        )
        spin_s, budget_s, period = self.spin_s, self.deadline_budget_s, self.period_ms
        max_lag_s = self.max_lag_s
        drain_before_s = self.drain_guard_s
        lateness = stats.lateness_s
        collect_in_slack = self.collector.collect
        start = clock()
        tick = 0
        try:
            while not stop and (max_ticks is None or tick < max_ticks):
                due = start + tick * TICK_S
                remaining = due - clock()
                if remaining > spin_s:
                    sleep(remaining - spin_s)
                if remaining > drain_before_s:  # the spin window: read the queue first
                    self._drain(tick, due - drain_before_s)
                while clock() < due:
                    pass
                late = clock() - due
                if late > max_lag_s:  # too far behind to catch up: skip to the present
                    behind = int(late / TICK_S)
                    tick += behind
                    stats.ticks_skipped += behind
                    stats.deadline_misses += behind
                    due += behind * TICK_S
                    late -= behind * TICK_S
                lateness.append(late)
                if late > TICK_S:
                    stats.overruns += 1
                if late > budget_s:
                    stats.deadline_misses += 1
                self._drain(tick)
                if tick % period == 0:
                    for msg in node.step(tick):
                        send(msg)
                        stats.frames_sent += 1
                    stats.steps += 1
                    if self.on_tick is not None:
                        self.on_tick(tick)
                stats.ticks += 1
                tick += 1
                if managed:
                    collect_in_slack(start + tick * TICK_S)
                if node.finished:
                    break
            if stop:
                stats.interrupted = True
                stats.end_state = "interrupted"
        finally:
            stats.wall_s = time.perf_counter() - wall0
            stats.cpu_s = time.process_time() - cpu0
        return stats
