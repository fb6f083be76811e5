"""The DAQ channel's recording (bench.recorder.ChannelTap): stamped from its own ticks."""

from __future__ import annotations

import time
from pathlib import Path

import can

from bench.logread import read_log
from bench.recorder import DAQ_CHANNEL, ChannelTap, Recorder
from dbc import database
from dbc.enums import SimState
from dbc.runtime.sim_protocol import SimFrames

CONTRACT = database.load()
SESSION = 4711
ORIGIN_S = 1_797_000_000.0  # s since the epoch, a whole second (as the recorder takes)


def test_daq_frames_get_the_tick_of_the_sim_sync_copy_after_them(tmp_path: Path) -> None:
    path = tmp_path / "two.blf"
    recorder = Recorder(path, CONTRACT, origin_s=ORIGIN_S, channels=2)
    tap_bus = can.Bus(interface="virtual", channel="tap-daq")
    plant_bus = can.Bus(interface="virtual", channel="tap-daq")
    tap = ChannelTap(tap_bus, recorder, CONTRACT, SESSION).start()
    sim = SimFrames(CONTRACT, "PLANT", SESSION)
    foreign = SimFrames(CONTRACT, "PLANT", SESSION + 1)
    daq_id = CONTRACT.message("DAQ").frame_id(CONTRACT.node_address["PLANT"])
    try:
        for k in range(20):  # DAQ(k) then the copy of SIM_SYNC(k), as the plant sends
            data = bytes([k]) + bytes(7)
            plant_bus.send(can.Message(arbitration_id=daq_id, data=data))
            plant_bus.send(sim.sync(k, SimState.RUN))
            if k == 5:  # another run's copy: recorded, never obeyed
                plant_bus.send(foreign.sync(900, SimState.RUN))
        # the control bus writes meanwhile, from this thread (the lock keeps them apart)
        for k in range(20):
            recorder.record(sim.sync(k, SimState.RUN), k - 1)
        plant_bus.send(sim.sync(20, SimState.END))
        tap.stop(timeout_s=5.0)
        assert tap.ended.is_set()
    finally:
        tap.close()
        plant_bus.shutdown()
    recorder.close()
    daq = []
    channels = set()
    with can.LogReader(str(path)) as reader:
        for msg in reader:
            channels.add(msg.channel)
            if msg.arbitration_id == daq_id:
                assert msg.channel == DAQ_CHANNEL
                daq.append((round((msg.timestamp - ORIGIN_S) * 1000), msg.data[0]))
    assert channels == {0, DAQ_CHANNEL}
    assert daq == [(k, k) for k in range(20)]  # DAQ(k) at k ms
    assert recorder.frames == 20 + 20 + 1 + 1 + 20  # DAQ, copies, foreign, End; control
    # the log reads as one: the DAQ series merged with the control bus's frames
    log = read_log(path, CONTRACT, ["DAQ", "SIM_SYNC"])
    assert log.frames == recorder.frames
    assert len(log.get("SIM_SYNC")) == 20 + 20 + 1 + 1


def test_realtime_stamps_follow_the_bench_ticks(tmp_path: Path) -> None:
    path = tmp_path / "rt.blf"
    recorder = Recorder(path, CONTRACT, realtime=True, origin_s=ORIGIN_S, channels=2)
    tap_bus = can.Bus(interface="virtual", channel="tap-rt")
    plant_bus = can.Bus(interface="virtual", channel="tap-rt")
    tap = ChannelTap(tap_bus, recorder, CONTRACT, SESSION, realtime=True).start()
    daq_id = CONTRACT.message("DAQ").frame_id(CONTRACT.node_address["PLANT"])
    try:
        plant_bus.send(can.Message(arbitration_id=daq_id, data=bytes(8)))  # before tick 0
        time.sleep(0.2)
        aligned = time.monotonic()
        tap.align(5000)  # the bench is at 5 s on its wall clock
        plant_bus.send(can.Message(arbitration_id=daq_id, data=bytes(8)))
        time.sleep(0.2)
        tap.stop(timeout_s=0.1)
        elapsed_ms = (time.monotonic() - aligned) * 1000
    finally:
        tap.close()
        plant_bus.shutdown()
    recorder.close()
    with can.LogReader(str(path)) as reader:
        stamps = [round((m.timestamp - ORIGIN_S) * 1000) for m in reader]
    assert stamps[0] == 0
    # on the bench's time base (not the tap's, 0.2 s ahead), heard after the align
    assert 5000 <= stamps[1] <= 5000 + elapsed_ms + 1
