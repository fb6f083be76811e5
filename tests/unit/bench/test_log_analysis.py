"""Recorder -> BLF -> log reader -> metrics, on a synthetic bus with known answers."""

from __future__ import annotations

import math
from pathlib import Path

import can
import pytest

from bench.analysis import ANALYSIS_MESSAGES, daq_trace, shifts
from bench.logread import read_log
from bench.recorder import Recorder
from dbc import database
from dbc.codec import Packer

CONTRACT = database.load()


def _tcu_stat(phase: int) -> dict[str, float]:
    values = {
        s.name: 0.0
        for s in CONTRACT.message("TCU_STAT").message.signals
        if s.name not in ("Counter", "CRC")
    }
    values.update(TcuPhase=phase, TcuShiftNumber=1, TcuSourceGear=4, TcuTargetGear=5, TcuStrategy=1)
    return values


def test_a_recorded_shift_gives_its_marks_jerk_and_friction_work(tmp_path: Path) -> None:
    log_path = tmp_path / "run.blf"
    recorder = Recorder(log_path, CONTRACT)
    tcu, plant = Packer(CONTRACT, "TCU"), Packer(CONTRACT, "PLANT")
    phases = {1000: 1, 1060: 2, 1120: 3, 1170: 4, 1200: 5, 1340: 0}
    phase = 0
    for tick in range(2000):
        t = tick / 1000.0
        # acceleration: a slow ramp (jerk 0.5 m/s^3 through the filter), slip 100 rpm at
        # 200 Nm during recovery only
        accel = 0.5 * t
        slipping = 1200 <= tick < 1340
        daq = plant.pack(
            "DAQ",
            {
                "VehicleAccel": accel,
                "ClutchSlipSpeed": 100.0 if slipping else 0.0,
                "ClutchTorque": 200.0 if slipping else 0.0,
            },
        )
        recorder.record(daq, tick - 1)  # heard before SIM_SYNC(tick): stamped tick
        if tick in phases or tick % 10 == 0:
            phase = phases.get(tick, phase)
            recorder.record(tcu.pack("TCU_STAT", _tcu_stat(phase)), tick)
    recorder.close()

    log = read_log(log_path, CONTRACT, ANALYSIS_MESSAGES)
    assert log.rejected == {}
    trace = daq_trace(log)
    assert trace.missing_samples == 0 and trace.t_s[0] == pytest.approx(0.0)
    (shift,) = shifts(log, CONTRACT, trace)
    assert (
        shift.t0_t1_ms,
        shift.t1_t2_ms,
        shift.t2_t3_ms,
        shift.t3_t4_ms,
        shift.engage_ms,
        shift.total_ms,
    ) == (60, 60, 50, 170, 30, 340)
    assert shift.max_jerk == pytest.approx(0.5, abs=0.01)
    # 140 samples of 200 Nm x 100 rpm, trapezoid over the window: 139 full intervals
    # plus the two half steps where slip switches on and off
    assert shift.friction_work_j == pytest.approx(200 * 100 * math.pi / 30 * 0.140, rel=0.01)
    assert shift.completed and (shift.from_gear, shift.to_gear) == (4, 5)


def test_corrupted_frames_in_a_log_are_counted_not_used(tmp_path: Path) -> None:
    log_path = tmp_path / "bad.blf"
    recorder = Recorder(log_path, CONTRACT)
    plant = Packer(CONTRACT, "PLANT")
    for tick in range(100):
        msg = plant.pack("DAQ", {"VehicleAccel": 1.0, "ClutchSlipSpeed": 0.0, "ClutchTorque": 0.0})
        if tick == 50:
            msg = can.Message(arbitration_id=msg.arbitration_id, data=bytes(8))
        recorder.record(msg, tick)
    recorder.close()
    log = read_log(log_path, CONTRACT, ["DAQ"])
    assert len(log.get("DAQ")) == 98  # the garbage one and the one after it (counter skip)
    assert log.rejected == {"DAQ:bad_checksum": 1, "DAQ:counter_skipped": 1}
