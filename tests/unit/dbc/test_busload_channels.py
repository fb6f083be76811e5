"""Bus load per channel (``--daq-channel``) and the second bus's routing and config."""

from __future__ import annotations

from pathlib import Path

import can
import pytest

from dbc import database
from dbc.busload import (
    measured_loads_from_log,
    worst_case_by_channel,
    worst_case_load,
)
from dbc.enums import SimState
from dbc.errors import TransportError
from dbc.runtime.bus_io import daq_sender
from dbc.runtime.sim_protocol import SimFrames
from dbc.transport import BusConfig, daq_config, resolve

CONTRACT = database.load()
DB = CONTRACT.db
#: an 8-byte 29-bit frame with maximum stuffing (Davis et al. 2007), bits
FRAME_BITS = 160


def _fraction(message: str) -> float:
    spec = DB.get_message_by_name(message)
    return FRAME_BITS * 1000 / (spec.cycle_time * 1_000_000)


def test_worst_case_per_channel_moves_daq_only() -> None:
    one, control, daq = worst_case_by_channel(DB)
    assert (one.name, control.name, daq.name) == ("one channel", "control", "DAQ")
    # the control bus on the wall clock is the contract's control traffic
    assert control.realtime.total == pytest.approx(worst_case_load(DB).total)
    assert [r.name for r in daq.realtime.rows] == ["DAQ"]
    assert daq.realtime.total == pytest.approx(0.16)  # 160 bits every 1 ms at 1 Mbit/s
    # lockstep: SIM_SYNC and SIM_ACK stay on the control bus, a SIM_SYNC copy on DAQ's
    sim = _fraction("SIM_SYNC") + _fraction("SIM_ACK")
    assert control.lockstep.total == pytest.approx(control.realtime.total + sim)
    assert daq.lockstep.total == pytest.approx(0.16 + _fraction("SIM_SYNC"))
    # conservation: every message on one of the two, the copy once more
    assert control.lockstep.total + daq.lockstep.total == pytest.approx(
        one.lockstep.total + _fraction("SIM_SYNC")
    )
    assert one.realtime.total == pytest.approx(control.realtime.total + daq.realtime.total)


def _frame(t: float, arbitration_id: int, channel: int) -> can.Message:
    return can.Message(
        timestamp=t, arbitration_id=arbitration_id, data=bytes(8), channel=channel
    )


@pytest.mark.parametrize("suffix", [".blf", ".asc"])
def test_measured_per_channel_from_a_two_channel_log(tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"two{suffix}"
    daq = CONTRACT.message("DAQ").frame_id(CONTRACT.node_address["PLANT"])
    sync = CONTRACT.message("SIM_SYNC").frame_id(CONTRACT.node_address["PLANT"])
    sac = CONTRACT.message("SAC_CMD").frame_id(CONTRACT.node_address["TCU"])
    writer = can.Logger(str(path))
    for k in range(1000):  # 1 s: a frame of each every ms
        t = 1000.0 + k / 1000
        writer.on_message_received(_frame(t, sac, 0))
        writer.on_message_received(_frame(t, sync, 0))
        writer.on_message_received(_frame(t, daq, 1))
        writer.on_message_received(_frame(t, sync, 1))
    writer.stop()
    loads = measured_loads_from_log(path)
    assert set(loads) == {0, 1}
    for channel in (0, 1):
        assert loads[channel].frames == 2000
        assert loads[channel].mean == pytest.approx(0.32)  # 2 x 160 bits per ms
    bare = measured_loads_from_log(path, exclude_pgns=[CONTRACT.message("SIM_SYNC").pgn])
    assert bare[0].mean == pytest.approx(0.16) and bare[1].mean == pytest.approx(0.16)
    assert set(bare[1].frame_counts) == {daq}


def test_daq_config_defaults_and_refusals() -> None:
    udp = resolve("udp", "239.74.163.9", {"port": 5000})
    daq = daq_config(udp, "239.74.163.10")
    assert (daq.interface, daq.channel, daq.options["port"]) == (
        "udp_multicast", "239.74.163.10", 5001
    )
    assert daq_config(udp, "239.74.163.10", 6000).options["port"] == 6000
    with pytest.raises(TransportError, match="the control bus's port"):
        daq_config(udp, "239.74.163.10", 5000)
    vcan = BusConfig("socketcan", "vcan0")
    assert daq_config(vcan, "vcan1") == BusConfig("socketcan", "vcan1")
    with pytest.raises(TransportError, match="is the control bus itself"):
        daq_config(vcan, "vcan0")
    with pytest.raises(TransportError, match="--daq-port is for udp_multicast"):
        daq_config(vcan, "vcan1", 5)


def test_daq_sender_routes_daq_there_and_copies_sim_sync() -> None:
    control = can.Bus(interface="virtual", channel="route-control")
    daq_bus = can.Bus(interface="virtual", channel="route-daq")
    control_rx = can.Bus(interface="virtual", channel="route-control")
    daq_rx = can.Bus(interface="virtual", channel="route-daq")
    try:
        send = daq_sender(CONTRACT, control.send, daq_bus)
        plant = CONTRACT.node_address["PLANT"]
        frames = [
            can.Message(arbitration_id=CONTRACT.message(name).frame_id(plant), data=bytes(8))
            for name in ("LMC_STAT", "DAQ")
        ]
        sync = SimFrames(CONTRACT, "PLANT", 7).sync(3, SimState.RUN)
        for msg in [*frames, sync]:
            send(msg)

        def heard(bus: can.BusABC) -> list[int]:
            out = []
            while (msg := bus.recv(0.05)) is not None:
                out.append(msg.arbitration_id)
            return out

        lmc, daq = (m.arbitration_id for m in frames)
        assert heard(control_rx) == [lmc, sync.arbitration_id]
        assert heard(daq_rx) == [daq, sync.arbitration_id]
    finally:
        for bus in (control, daq_bus, control_rx, daq_rx):
            bus.shutdown()
