"""The realtime loop with an injected clock: lateness, overruns, deadline misses."""

from __future__ import annotations

import can
import pytest

from dbc import database
from dbc.codec import Decoded
from dbc.runtime import CanNode, RealtimeLoop

CONTRACT = database.load()


class FakeClock:
    """Wall clock under test control: sleeping jumps, each read costs 1 us."""

    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        self.now += 1e-6
        return self.now

    def sleep(self, seconds: float) -> None:
        self.now += seconds + 50e-6  # the OS wakes us 50 us late


class SlowNode(CanNode):
    """Sends SAC_CMD; some ticks take longer than the period."""

    def __init__(self, clock: FakeClock, slow_ticks: dict[int, float]) -> None:
        super().__init__(CONTRACT, ["TCU"], ["EMT_SENS1"])
        self.clock = clock
        self.slow_ticks = slow_ticks
        self.heard: list[tuple[str, int]] = []

    def on_message(self, frame: Decoded, now_ms: int) -> None:
        self.heard.append((frame.name, now_ms))

    def step(self, tick: int) -> list[can.Message]:
        self.clock.now += self.slow_ticks.get(tick, 0.0)
        return [self.pack("SAC_CMD", {"SacMotorVoltage": 1.0, "SacEnable": 1, "SacRailSelect": 0})]


@pytest.fixture
def buses() -> tuple[can.BusABC, can.BusABC]:
    a = can.Bus(interface="virtual", channel="rt-test")
    b = can.Bus(interface="virtual", channel="rt-test")
    yield a, b
    a.shutdown()
    b.shutdown()


def test_on_time_ticks_are_not_late(buses: tuple[can.BusABC, can.BusABC]) -> None:
    clock = FakeClock()
    node = SlowNode(clock, {})
    loop = RealtimeLoop(buses[0], node, CONTRACT, clock=clock, sleep=clock.sleep)
    stats = loop.run(max_ticks=200)
    assert stats.ticks == 200 and stats.steps == 200
    assert stats.overruns == 0 and stats.deadline_misses == 0
    # sleep ends 50 us late but 200 us before the deadline: the spin absorbs it
    assert max(stats.lateness_s) < 5e-6
    frames = [buses[1].recv(timeout=0) for _ in range(200)]
    assert all(f is not None and f.arbitration_id & 0xFF == 0x03 for f in frames)


def test_slow_ticks_count_misses_and_overruns(buses: tuple[can.BusABC, can.BusABC]) -> None:
    clock = FakeClock()
    # tick 10 takes 1.8 ms: tick 11 starts ~0.8 ms late (a miss, not an overrun);
    # tick 50 takes 3.5 ms: ticks 51 and 52 start > 1 ms late (overruns), 53 just over 0.5 ms
    node = SlowNode(clock, {10: 1.8e-3, 50: 3.5e-3})
    stats = RealtimeLoop(buses[0], node, CONTRACT, clock=clock, sleep=clock.sleep).run(100)
    late_ms = [x * 1e3 for x in stats.lateness_s]
    assert late_ms[11] == pytest.approx(0.8, abs=0.05)
    assert late_ms[51] == pytest.approx(2.5, abs=0.05)
    assert late_ms[52] == pytest.approx(1.5, abs=0.05)
    assert stats.overruns == 2  # 51 and 52 started after the next tick was due
    assert stats.deadline_misses == 4  # 11, 51, 52, 53
    summary = stats.lateness_summary()
    assert summary["max_ms"] == pytest.approx(2.5, abs=0.05)


def test_frames_between_ticks_are_read_with_the_tick_time(
    buses: tuple[can.BusABC, can.BusABC],
) -> None:
    clock = FakeClock()
    node = SlowNode(clock, {})
    from dbc.codec import Packer

    emt = Packer(CONTRACT, "EMT")
    values = {"SacMotorAngle": 0.5, "SacMotorSpeed": 0.0, "SacMotorCurrent": 0.0}
    buses[1].send(emt.pack("EMT_SENS1", values))
    RealtimeLoop(buses[0], node, CONTRACT, clock=clock, sleep=clock.sleep).run(3)
    assert node.heard == [("EMT_SENS1", 0)]


class SendsDuringStep(SlowNode):
    """Has the other bus send EMT_SENS1 while it steps tick 0; notes when it hears it."""

    def __init__(self, clock: FakeClock, other: can.BusABC) -> None:
        super().__init__(clock, {})
        self.other = other
        self.heard_at: list[float] = []

    def on_message(self, frame: Decoded, now_ms: int) -> None:
        super().on_message(frame, now_ms)
        self.heard_at.append(self.clock.now)

    def step(self, tick: int) -> list[can.Message]:
        if tick == 0:
            from dbc.codec import Packer

            values = {"SacMotorAngle": 0.5, "SacMotorSpeed": 0.0, "SacMotorCurrent": 0.0}
            self.other.send(Packer(CONTRACT, "EMT").pack("EMT_SENS1", values))
        return super().step(tick)


@pytest.mark.parametrize("guard_s", [0.0001, 0.0003])
def test_frames_queued_while_waiting_are_read_in_the_spin_window(
    buses: tuple[can.BusABC, can.BusABC], guard_s: float
) -> None:
    """Read before the tick is due (in the spin window, if the guard leaves time),
    always with the coming tick's time, and never inside the guard."""
    clock = FakeClock()
    node = SendsDuringStep(clock, buses[1])
    loop = RealtimeLoop(
        buses[0], node, CONTRACT, clock=clock, sleep=clock.sleep, drain_guard_s=guard_s
    )
    start = clock.now
    stats = loop.run(3)
    assert node.heard == [("EMT_SENS1", 1)]
    due_1 = start + 0.001
    if guard_s < loop.spin_s:  # sleep ends 150 us before due: 50 us to read in
        assert due_1 - loop.spin_s < node.heard_at[0] < due_1 - guard_s
    else:
        assert node.heard_at[0] > due_1
    assert max(stats.lateness_s) < 5e-6


class _Cycle:
    """An object that refers to itself: freed only by the cyclic collector (one
    tracked object: slots, no instance dict)."""

    __slots__ = ("__weakref__", "me")

    def __init__(self) -> None:
        self.me = self


class Garbage(CanNode):
    """Makes reference cycles (only the cyclic collector frees them) and records
    whether the collector was switched on while it stepped."""

    def __init__(self, clock: FakeClock, busy_s: float = 0.0, busy_odd_s: float | None = None):
        super().__init__(CONTRACT, ["TCU"], [])
        self.clock = clock
        self.busy_s = busy_s
        #: work on odd ticks, if it differs from even ones
        self.busy_odd_s = busy_s if busy_odd_s is None else busy_odd_s
        self.gc_enabled_in_step: set[bool] = set()
        self.cycles: list[object] = []
        self.peak_young = 0  # the most gen-0 objects seen at the start of a step

    def on_message(self, frame: Decoded, now_ms: int) -> None:
        pass

    def step(self, tick: int) -> list[can.Message]:
        import gc
        import weakref

        self.gc_enabled_in_step.add(gc.isenabled())
        self.peak_young = max(self.peak_young, gc.get_count()[0])
        for _ in range(100):  # 100 cycles a tick: gen 0's threshold (700) every few ticks
            self.cycles.append(weakref.ref(_Cycle()))
        self.clock.now += self.busy_odd_s if tick % 2 else self.busy_s
        return []


def _collector(clock: FakeClock, calls: list[tuple[int, float]]):  # type: ignore[no-untyped-def]
    import gc

    def collect(generation: int) -> int:
        calls.append((generation, clock.now))
        return gc.collect(generation)

    return collect


def test_garbage_is_collected_in_the_slack_only(buses: tuple[can.BusABC, can.BusABC]) -> None:
    """Even ticks leave no slack (0.9 ms of work), odd ones plenty: every collection
    follows an odd tick, and the garbage is freed all the same."""
    import gc

    from dbc.runtime import GC_SLACK_S

    assert gc.isenabled()
    clock = FakeClock()
    node = Garbage(clock, busy_s=0.0009, busy_odd_s=0.0)
    calls: list[tuple[int, float]] = []
    loop = RealtimeLoop(
        buses[0], node, CONTRACT, clock=clock, sleep=clock.sleep, collect=_collector(clock, calls)
    )
    start = clock.now
    stats = loop.run(400)
    assert node.gc_enabled_in_step == {False}  # the allocator never starts one
    assert gc.isenabled()  # and the collector is back on afterwards
    assert stats.gc_collections == len(calls) > 0
    assert {g for g, _ in calls} >= {0, 1}
    for _, at in calls:  # every one started with the slack left before the next tick
        tick = int((at - start) // 0.001)
        assert tick % 2 == 1  # after an odd tick's work (even ticks: no slack)
        assert start + (tick + 1) * 0.001 - at >= GC_SLACK_S - 2e-6
    # what the collections freed: all but the cycles of the last few ticks
    alive = sum(ref() is not None for ref in node.cycles)
    assert alive < 0.1 * len(node.cycles)
    assert max(stats.lateness_s) < 5e-6


def test_without_slack_collection_waits_until_overdue(
    buses: tuple[can.BusABC, can.BusABC],
) -> None:
    """A node whose work never leaves slack still has its garbage collected, once a
    generation is ten times over its threshold: the young generation stays bounded
    however long it runs, and the older generations take their turn."""
    import gc

    from dbc.runtime import GC_OVERDUE_FACTOR

    clock = FakeClock()
    node = Garbage(clock, busy_s=0.0009)  # 0.9 ms of work in every 1 ms tick
    calls: list[tuple[int, float]] = []
    loop = RealtimeLoop(
        buses[0], node, CONTRACT, clock=clock, sleep=clock.sleep, collect=_collector(clock, calls)
    )
    stats = loop.run(4000)
    assert stats.gc_collections == len(calls) > 0
    threshold0 = gc.get_threshold()[0]
    # at most 250 tracked objects a tick (100 cycles, their weakrefs, the loop's own)
    assert node.peak_young <= GC_OVERDUE_FACTOR * threshold0 + 250
    # overdue after 28 ticks or more, where gc's own threshold trips every 3-4 ticks
    assert len(calls) <= 4000 / (GC_OVERDUE_FACTOR * threshold0 / 250) + 1
    # generation 1 after 10 x 10 young collections (about 3500 ticks here)
    assert {g for g, _ in calls} == {0, 1}
    alive = sum(ref() is not None for ref in node.cycles)
    assert alive <= GC_OVERDUE_FACTOR * threshold0 + 250


def test_gc_left_alone_when_asked(buses: tuple[can.BusABC, can.BusABC]) -> None:
    import gc

    clock = FakeClock()
    node = Garbage(clock)
    calls: list[tuple[int, float]] = []
    loop = RealtimeLoop(
        buses[0],
        node,
        CONTRACT,
        clock=clock,
        sleep=clock.sleep,
        manage_gc=False,
        collect=_collector(clock, calls),
    )
    stats = loop.run(50)
    assert node.gc_enabled_in_step == {True} and gc.isenabled()
    assert calls == [] and stats.gc_collections == 0


def test_a_node_too_far_behind_skips_to_the_present(
    buses: tuple[can.BusABC, can.BusABC],
) -> None:
    """Tick 20 takes 25.3 ms, over the 10 ms maximum lag: the loop does not run ticks
    21..44 back to back; it steps 45 next (the one due when 20 ended, 0.3 ms late),
    counts the 24 ticks it skipped as deadline misses, and is on time again after."""
    clock = FakeClock()
    node = SlowNode(clock, {20: 25.3e-3})
    stepped: list[int] = []
    loop = RealtimeLoop(
        buses[0], node, CONTRACT, clock=clock, sleep=clock.sleep, on_tick=stepped.append
    )
    stats = loop.run(max_ticks=100)
    assert stepped[:21] == list(range(21))
    assert stepped[21] == 45  # 20 started at 20 ms and ended at 45.3 ms
    assert stepped[22:] == list(range(46, 100))
    assert stats.ticks_skipped == 24 and stats.ticks == 100 - 24
    assert stats.deadline_misses == 24 + 0  # 45 starts 0.3 ms late: within the budget
    assert max(stats.lateness_s) < 0.5e-3


def test_without_a_maximum_lag_a_late_node_catches_up_back_to_back(
    buses: tuple[can.BusABC, can.BusABC],
) -> None:
    clock = FakeClock()
    node = SlowNode(clock, {20: 25.3e-3})
    stepped: list[int] = []
    loop = RealtimeLoop(
        buses[0], node, CONTRACT, clock=clock, sleep=clock.sleep, on_tick=stepped.append,
        max_lag_s=float("inf"),
    )
    stats = loop.run(max_ticks=100)
    assert stepped == list(range(100)) and stats.ticks_skipped == 0
    assert max(stats.lateness_s) == pytest.approx(24.3e-3, abs=0.1e-3)
