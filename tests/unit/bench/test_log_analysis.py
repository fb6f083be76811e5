"""Recorder -> BLF -> log reader -> metrics, on a synthetic bus with known answers."""

from __future__ import annotations

import math
from pathlib import Path

import can
import pytest

from bench.analysis import ANALYSIS_MESSAGES, daq_trace, shifts, vehicle_estimate_at
from bench.logread import read_log
from bench.metrics import ShiftMarks, ShiftMetrics
from bench.recorder import Recorder
from dbc import database
from dbc.codec import Packer
from dbc.enums import FailReason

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
                "PlantFltAddressConflict": 0,
            },
        )
        recorder.record(daq, tick - 1)  # heard before SIM_SYNC(tick): stamped tick
        if tick in phases or tick % 10 == 0:
            phase = phases.get(tick, phase)
            recorder.record(tcu.pack("TCU_STAT", _tcu_stat(phase)), tick)
        if tick % 100 == 50:
            # the estimate: still moving before t0 (1000), held from t0 (the TCU gates
            # its estimator off during a shift)
            held = tick > 1000
            recorder.record(tcu.pack("TCU_VEH", {
                "EstVehicleMass": 9_250 if held else 25_000 - 10 * tick,
                "EstRoadGrade": 4.9 if held else 0.0, "EstMassStd": 120,
                "EstState": int(held)}), tick)
    recorder.close()

    log = read_log(log_path, CONTRACT, ANALYSIS_MESSAGES)
    assert log.rejected == {}
    trace = daq_trace(log)
    assert trace.missing_samples == 0 and trace.t_s[0] == pytest.approx(0.0)
    (shift,) = shifts(log, CONTRACT, trace)
    assert shift.vehicle_estimate is None  # no truth given: no estimate figures
    (shift,) = shifts(log, CONTRACT, trace, truth=(9_200.0, 5.0))
    est = shift.vehicle_estimate
    assert est is not None  # the first frame inside the shift (1050), not 950's
    assert (est.mass_kg, est.converged, est.mass_std_kg) == (9_250.0, True, 120.0)
    assert est.state == "converged"
    assert est.as_json()["mass_error_kg"] == 50.0
    assert est.as_json()["mass_error_pct"] == pytest.approx(50 / 92, abs=0.01)
    assert est.as_json()["grade_error_deg"] == pytest.approx(-0.1, abs=1e-3)
    assert ShiftMetrics.from_json(shift.as_json()).vehicle_estimate == est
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
        msg = plant.pack("DAQ", {"VehicleAccel": 1.0, "ClutchSlipSpeed": 0.0, "ClutchTorque": 0.0,
                                 "PlantFltAddressConflict": 0})
        if tick == 50:
            msg = can.Message(arbitration_id=msg.arbitration_id, data=bytes(8))
        recorder.record(msg, tick)
    recorder.close()
    log = read_log(log_path, CONTRACT, ["DAQ"])
    # the garbage one only: the frame after it steps the counter by 2, within the max
    # delta (one frame lost on the way), and is accepted
    assert len(log.get("DAQ")) == 99
    assert log.rejected == {"DAQ:bad_checksum": 1}


def _record_tcu_stat(
    log_path: Path, frames: dict[int, dict[str, float]], ticks: int
) -> list[ShiftMetrics]:
    """A log of ``ticks`` ms: DAQ at rest every tick, TCU_STAT every 10 ms and at each
    tick of ``frames`` (tick -> the signals that change from then on); its shifts."""
    recorder = Recorder(log_path, CONTRACT)
    tcu, plant = Packer(CONTRACT, "TCU"), Packer(CONTRACT, "PLANT")
    stat = _tcu_stat(0)
    for tick in range(ticks):
        daq = {"VehicleAccel": 0.0, "ClutchSlipSpeed": 0.0, "ClutchTorque": 0.0,
               "PlantFltAddressConflict": 0}
        recorder.record(plant.pack("DAQ", daq), tick - 1)
        if tick in frames or tick % 10 == 0:
            stat.update(frames.get(tick, {}))
            recorder.record(tcu.pack("TCU_STAT", stat), tick)
    recorder.close()
    log = read_log(log_path, CONTRACT, ANALYSIS_MESSAGES)
    assert log.rejected == {}
    return shifts(log, CONTRACT)


def test_a_recorded_recovery_time_out_is_not_completed(tmp_path: Path) -> None:
    # torque recovery from 1200 ms, timed out after 1500 ms: back to idle with
    # PhaseTimeout and ShiftAborted, as the TCU sends it
    phases = {1000: 1, 1060: 2, 1120: 3, 1170: 4, 1200: 5}
    frames: dict[int, dict[str, float]] = {t: {"TcuPhase": p} for t, p in phases.items()}
    frames[2700] = {"TcuPhase": 0, "TcuFailReason": FailReason.PHASE_TIMEOUT,
                    "TcuFltShiftAborted": 1}
    (shift,) = _record_tcu_stat(tmp_path / "timeout.blf", frames, 3200)
    assert not shift.completed and shift.abort == "PhaseTimeout"
    assert shift.total_ms is None and shift.t3_t4_ms is None and shift.engage_ms == 30


def test_a_recorded_safe_state_mid_shift_is_not_completed(tmp_path: Path) -> None:
    frames: dict[int, dict[str, float]] = {
        1000: {"TcuPhase": 1},
        1060: {"TcuPhase": 2},
        1120: {"TcuPhase": 6, "TcuFailReason": FailReason.FEEDBACK_LOST, "TcuFltShiftAborted": 1,
               "TcuFltSafeState": 1},
        1400: {"TcuPhase": 0, "TcuFltSafeState": 0},
    }
    (shift,) = _record_tcu_stat(tmp_path / "safe.blf", frames, 2000)
    assert not shift.completed and shift.abort == "FeedbackLost"


@pytest.mark.parametrize(
    ("in_sync", "completed", "abort"),
    [
        # the bench asked for another gear meanwhile: refused, the shift goes on
        ({"TcuFailReason": FailReason.SHIFT_IN_PROGRESS, "TcuFltAdmissionRefused": 1}, True,
         None),
        ({"TcuFltShiftAborted": 1}, False, "ShiftAborted"),
        ({"TcuFltSafeState": 1}, False, "SafeState"),
    ],
)
def test_the_recorded_flags_decide_completion(
    tmp_path: Path, in_sync: dict[str, float], completed: bool, abort: str | None
) -> None:
    cleared = dict.fromkeys(in_sync, 0)
    frames: dict[int, dict[str, float]] = {
        1000: {"TcuPhase": 1},
        1060: {"TcuPhase": 2},
        1120: {"TcuPhase": 3},
        1150: in_sync,
        1160: cleared,
        1170: {"TcuPhase": 4},
        1200: {"TcuPhase": 5},
        1340: {"TcuPhase": 0},
    }
    (shift,) = _record_tcu_stat(tmp_path / "flags.blf", frames, 2000)
    assert (shift.completed, shift.abort) == (completed, abort)


def test_a_log_without_a_shift_has_no_shift_metrics(tmp_path: Path) -> None:
    # e.g. a run whose TCU died before the first request (found by the udp kill test)
    assert _record_tcu_stat(tmp_path / "none.blf", {}, 500) == []


@pytest.mark.parametrize(("raw", "state", "converged"), [
    (0, "nominal", False), (1, "converged", True), (2, "lighter", False)])
def test_estimate_state_decoded_from_tcu_veh(
    raw: int, state: str, converged: bool, tmp_path: Path
) -> None:
    """TCU_VEH EstState 0/1/2 reach metrics.json as nominal / converged / lighter."""
    log_path = tmp_path / "veh.blf"
    recorder = Recorder(log_path, CONTRACT)
    tcu = Packer(CONTRACT, "TCU")
    for tick in (50, 150):
        recorder.record(tcu.pack("TCU_VEH", {
            "EstVehicleMass": 9_600, "EstRoadGrade": 0.0, "EstMassStd": 300,
            "EstState": raw}), tick)
    recorder.close()
    log = read_log(log_path, CONTRACT, ["TCU_VEH"])
    marks = ShiftMarks(shift_number=1, source_gear=2, target_gear=3, t0=100, t1=None, t2=None,
                       t3=None, t3e=None, t4=200, end=200, completed=True, fail_reason=0,
                       safe_state=False, shift_aborted=False)
    est = vehicle_estimate_at(log, marks, (9_000.0, 0.0))
    assert est is not None
    assert (est.state, est.converged, est.mass_kg) == (state, converged, 9_600.0)
    assert est.as_json()["state"] == state
    assert type(est).from_json(est.as_json()) == est
