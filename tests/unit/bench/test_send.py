"""bench send: the frames, their order, cycle times and counters (on a virtual bus)."""

from __future__ import annotations

import itertools
import uuid
from collections.abc import Iterator

import can
import pytest

from bench import send
from dbc import database
from dbc.codec import Packer, Parser


@pytest.fixture
def buses() -> Iterator[tuple[can.BusABC, can.BusABC]]:
    channel = f"send-{uuid.uuid4().hex}"
    a = can.Bus(interface="virtual", channel=channel)
    b = can.Bus(interface="virtual", channel=channel)
    yield a, b
    a.shutdown()
    b.shutdown()


def test_frames_due_bench_ctrl_first_and_counters_roll() -> None:
    contract = database.load()
    frames = send.CommandFrames(contract)
    assert frames.cycles_ms == {"BENCH_CTRL": 100, "TC1": 50} and frames.period_ms == 50
    command = send.Command(gear=5)
    parser = Parser(contract, ["TC1", "BENCH_CTRL"])
    names = []
    for k in range(40):  # 2 s: the 4-bit counters wrap
        for msg in frames.due(k * 50, command):
            decoded = parser.parse(msg, k * 50)
            assert decoded is not None, parser.rejections
            assert msg.arbitration_id & 0xFF == 0xF9
            names.append((k, decoded.name, int(decoded.signals["Counter"])))
    assert names[:3] == [(0, "BENCH_CTRL", 0), (0, "TC1", 0), (1, "TC1", 1)]
    tc1 = [c for _, n, c in names if n == "TC1"]
    assert tc1 == [k % 16 for k in range(40)]
    assert [c for _, n, c in names if n == "BENCH_CTRL"] == [k % 16 for k in range(20)]
    assert not parser.rejections


def test_send_keeps_the_cycle_times_and_reads_etc2(
    buses: tuple[can.BusABC, can.BusABC],
) -> None:
    contract = database.load()
    sender, tcu = buses
    etc2 = Packer(contract, "TCU").pack(
        "ETC2",
        {s.name: 0 for s in contract.message("ETC2").message.signals}
        | {"TransCurrentGear": 5, "TransSelectedGear": 5},
    )
    tcu.send(etc2)
    outcome = send.send(sender, contract, send.Command(gear=5), 1.0, end=True)
    got = []
    while (msg := tcu.recv(timeout=0)) is not None:
        got.append(msg)
    parser = Parser(contract, ["TC1", "BENCH_CTRL"])
    names = [d.name for m in got if (d := parser.parse(m, 0)) is not None]
    assert names.count("TC1") == 20 and names.count("BENCH_CTRL") == 11  # + End
    assert outcome.frames_sent == 31 and outcome.current_gear == 5
    assert outcome.gear_reached_s is not None
    tc1_id = contract.message("TC1").frame_id(0xF9)
    tc1_times = [m.timestamp for m in got if m.arbitration_id == tc1_id]
    gaps = [b - a for a, b in itertools.pairwise(tc1_times)]
    assert max(gaps) < 0.15  # 3 cycles: the TCU's time-out
    assert 0.9 < tc1_times[-1] - tc1_times[0] < 1.1


def test_a_sim_sync_on_the_bus_stops_the_send(buses: tuple[can.BusABC, can.BusABC]) -> None:
    contract = database.load()
    sender, plant = buses
    spec = contract.message("SIM_SYNC")
    plant.send(can.Message(arbitration_id=spec.frame_id(0x96), is_extended_id=True,
                           data=bytes(spec.dlc)))
    with pytest.raises(send.SendError, match="lockstep"):
        send.send(sender, contract, send.Command(gear=5), 0.3)
