"""From a decoded run log to the metrics of docs/design.md section 8."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from bench.logread import RunLog
from bench.metrics import (
    PhaseRecord,
    ShiftMarks,
    ShiftMetrics,
    TrackingMetrics,
    VehicleEstimate,
    jerk,
    settle_end_ms,
    shift_marks,
    shift_metrics,
    tracking_metrics,
)
from dbc.database import Contract
from dbc.enums import MassEstimateState

DAQ_RATE_HZ = 1000.0  # DAQ cycle time 1 ms (DBC)
#: messages a run's analysis and plots read from the log
ANALYSIS_MESSAGES = (
    "TCU_STAT",
    "TCU_VEH",
    "DAQ",
    "EEC1",
    "MG1_STAT",
    "CLU_STAT",
    "EMT_SENS1",
    "EMT_SENS2",
    "LMC_STAT",
    "ETC2",
    "TSC1",
    "MG1_CMD",
    "SAC_CMD",
)


@dataclass(frozen=True)
class DaqTrace:
    """The DAQ stream on a uniform 1 ms grid, with the filtered jerk."""

    t_s: np.ndarray
    accel_m_s2: np.ndarray
    slip_rpm: np.ndarray
    clutch_torque_nm: np.ndarray
    jerk_m_s3: np.ndarray
    missing_samples: int


def daq_trace(log: RunLog) -> DaqTrace:
    """Resample DAQ onto its 1 ms grid (a lost frame is interpolated and counted)."""
    daq = log.get("DAQ")
    if len(daq) < 16:
        empty = np.zeros(0)
        return DaqTrace(empty, empty, empty, empty, empty, 0)
    t = np.round(daq.t_s * DAQ_RATE_HZ) / DAQ_RATE_HZ
    grid = np.arange(t[0], t[-1] + 0.5 / DAQ_RATE_HZ, 1.0 / DAQ_RATE_HZ)
    missing = int(grid.size - np.unique(t).size)

    def on_grid(values: np.ndarray) -> np.ndarray:
        return np.interp(grid, t, values)

    accel = on_grid(daq["VehicleAccel"])
    return DaqTrace(
        t_s=grid,
        accel_m_s2=accel,
        slip_rpm=on_grid(daq["ClutchSlipSpeed"]),
        clutch_torque_nm=on_grid(daq["ClutchTorque"]),
        jerk_m_s3=jerk(accel, DAQ_RATE_HZ),
        missing_samples=missing,
    )


def fail_reason_names(contract: Contract) -> list[str]:
    """TCU_STAT TcuFailReason value names, indexed by value (from the DBC)."""
    choices = contract.message("TCU_STAT").message.get_signal_by_name("TcuFailReason").choices
    if not choices:
        return []
    names = [""] * (max(int(k) for k in choices) + 1)
    for value, name in choices.items():
        names[int(value)] = str(name)
    return names


def phase_records(log: RunLog) -> list[PhaseRecord]:
    """TCU_STAT frames in time order."""
    stat = log.get("TCU_STAT")
    return [
        PhaseRecord(
            t_ms=round(float(t) * 1000),
            phase=int(stat["TcuPhase"][i]),
            shift_number=int(stat["TcuShiftNumber"][i]),
            source_gear=int(stat["TcuSourceGear"][i]),
            target_gear=int(stat["TcuTargetGear"][i]),
            fail_reason=int(stat["TcuFailReason"][i]),
            shift_aborted=bool(stat["TcuFltShiftAborted"][i]),
            admission_refused=bool(stat["TcuFltAdmissionRefused"][i]),
            safe_state=bool(stat["TcuFltSafeState"][i]),
        )
        for i, t in enumerate(stat.t_s)
    ]


def shifts(
    log: RunLog,
    contract: Contract,
    trace: DaqTrace | None = None,
    truth: tuple[float, float] | None = None,
) -> list[ShiftMetrics]:
    """Metrics of every shift in the log (each settle window ends at the next t0).

    :param truth: the plant's mass (kg) and grade (deg), for the error of the TCU's
        estimate at each t0 (``None``: no estimate figures).
    """
    trace = trace or daq_trace(log)
    names = fail_reason_names(contract)
    marks = shift_marks(phase_records(log))
    return [
        dataclasses.replace(
            shift_metrics(
                m,
                trace.t_s,
                trace.jerk_m_s3,
                trace.clutch_torque_nm,
                trace.slip_rpm,
                names,
                next_t0_ms=next_t0,
            ),
            vehicle_estimate=vehicle_estimate_at(log, m, truth) if truth else None,
        )
        for m, next_t0 in zip(marks, next_starts(marks), strict=True)
    ]


def vehicle_estimate_at(
    log: RunLog, marks: ShiftMarks, truth: tuple[float, float]
) -> VehicleEstimate | None:
    """The TCU's estimate at a shift's t0: the first TCU_VEH frame in [t0, end] (the
    estimator is held from t0 through the shift, so it carries the value the shift
    used), else the last one before t0; ``None`` if the log holds none.

    :param truth: the plant's mass (kg) and grade (deg).
    """
    veh = log.series.get("TCU_VEH")
    if veh is None or len(veh) == 0:
        return None
    t_ms = veh.t_s * 1e3
    inside = np.flatnonzero((t_ms >= marks.t0 - 0.5) & (t_ms <= marks.end + 0.5))
    before = np.flatnonzero(t_ms < marks.t0 - 0.5)
    if inside.size:
        i = int(inside[0])
    elif before.size:
        i = int(before[-1])
    else:
        return None
    return VehicleEstimate(
        mass_kg=float(veh["EstVehicleMass"][i]),
        grade_deg=float(veh["EstRoadGrade"][i]),
        mass_std_kg=float(veh["EstMassStd"][i]),
        state=MassEstimateState(int(veh["EstState"][i])).name.lower(),
        true_mass_kg=truth[0],
        true_grade_deg=truth[1],
    )


def next_starts(marks: list[ShiftMarks]) -> list[int | None]:
    """The t0 of the shift after each one, ms (``None`` after the last)."""
    return [later.t0 for later in marks[1:]] + ([None] if marks else [])


@dataclass(frozen=True)
class ShiftWindow:
    """Where a shift's figures come from, ms: the shift window [t0, end] (end = t4 for
    a completed shift) and the settle window [end, settle_end]."""

    marks: ShiftMarks
    settle_end_ms: int


def shift_windows(log: RunLog, trace: DaqTrace) -> list[ShiftWindow]:
    """The windows of every shift in the log, as :func:`shifts` uses them (for plots)."""
    marks = shift_marks(phase_records(log))
    return [
        ShiftWindow(m, settle_end_ms(m, next_t0, trace.t_s))
        for m, next_t0 in zip(marks, next_starts(marks), strict=True)
    ]


#: time after the end of the pickup (t2) kept in the tracking window, s: the overshoot
#: and settling of the angle at neutral
TRACKING_TAIL_S = 0.1


@dataclass(frozen=True)
class AngleTrace:
    """The shift motor angle and its expected curve over the pickup window."""

    t_s: np.ndarray
    angle_rad: np.ndarray
    reference_rad: np.ndarray


def pickup_trace(log: RunLog, rate_rad_s: float) -> AngleTrace | None:
    """Angle (EMT_SENS1) and the expected curve of the first shift's pickup: from the
    angle at t1 towards neutral (0 rad) at ``rate_rad_s``; window [t1, t2 + 0.1 s]."""
    marks = shift_marks(phase_records(log))
    if not marks or marks[0].t1 is None:
        return None
    first = marks[0]
    assert first.t1 is not None
    t1 = first.t1 / 1000.0
    t_end = (first.t2 / 1000.0 if first.t2 is not None else first.end / 1000.0) + TRACKING_TAIL_S
    sens = log.get("EMT_SENS1")
    mask = (sens.t_s >= t1) & (sens.t_s <= t_end)
    t = sens.t_s[mask]
    angle = sens["SacMotorAngle"][mask]
    if t.size == 0:
        return None
    start = float(angle[0])
    remaining = np.maximum(abs(start) - rate_rad_s * (t - t1), 0.0)
    return AngleTrace(t, angle, np.sign(start) * remaining)


def actuator_tracking(log: RunLog, rate_rad_s: float) -> TrackingMetrics | None:
    """RMSE, max |error| and overshoot of the pickup against its expected curve."""
    trace = pickup_trace(log, rate_rad_s)
    if trace is None:
        return None
    return tracking_metrics(trace.angle_rad, trace.reference_rad)
