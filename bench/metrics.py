"""Shift metrics from recorded bus data only (DESIGN.md section 8).

Every number here comes from frames on the bus: phase marks from TCU_STAT
(sent at once on every phase change, so 1 ms resolution), vehicle
acceleration, clutch slip speed and clutch torque from the 1 kHz DAQ stream.

* Phase durations: t0 (phase 1 entered) .. t1 (pickup) .. t2 (speed sync) ..
  t3 (engage) .. t3e (torque recovery) .. t4 (back to idle), in ms.
* Maximum jerk: the acceleration is low-pass filtered (zero-phase, 2nd-order
  Butterworth at 10 Hz) over the whole record, then differentiated; the
  reported value is the signed value of largest magnitude in the shift window
  [t0, t4], in m/s^3.
* Friction work: the integral of |T_cl (omega_e - omega_EM)| over [t0, t4], J.

Pure functions on arrays and records; the recorder and the report call them.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy import signal

JERK_FILTER_HZ = 10.0  # Butterworth cut-off of the contract
JERK_FILTER_ORDER = 2
RAD_S_PER_RPM = math.pi / 30.0

# TCU_STAT TcuPhase values (DBC VAL_ table)
PHASE_IDLE = 0
PHASE_TORQUE_UNLOAD = 1
PHASE_PICKUP = 2
PHASE_SPEED_SYNC = 3
PHASE_ENGAGE = 4
PHASE_TORQUE_RECOVERY = 5
PHASE_SAFE_STATE = 6


def filtered_acceleration(accel: np.ndarray, sample_rate_hz: float) -> np.ndarray:
    """Zero-phase 2nd-order Butterworth low pass at 10 Hz (``filtfilt``).

    :raises ValueError: if the record is too short for the filter's padding.
    """
    b, a = signal.butter(JERK_FILTER_ORDER, JERK_FILTER_HZ, fs=sample_rate_hz)
    return np.asarray(signal.filtfilt(b, a, accel))


def jerk(accel: np.ndarray, sample_rate_hz: float) -> np.ndarray:
    """Jerk in m/s^3: the derivative of the filtered acceleration (central differences)."""
    return np.gradient(filtered_acceleration(accel, sample_rate_hz)) * sample_rate_hz


def max_abs_signed(values: np.ndarray) -> float:
    """The signed value of largest magnitude (0.0 for an empty array)."""
    if values.size == 0:
        return 0.0
    return float(values[int(np.argmax(np.abs(values)))])


def window(t_s: np.ndarray, start_s: float, end_s: float) -> np.ndarray:
    """Boolean mask of the samples with ``start_s <= t <= end_s``."""
    return (t_s >= start_s) & (t_s <= end_s)


def friction_work_j(
    t_s: np.ndarray, clutch_torque_nm: np.ndarray, slip_speed_rpm: np.ndarray
) -> float:
    """Integral of |T_cl * slip| dt (trapezoidal), J."""
    if t_s.size < 2:
        return 0.0
    power_w = np.abs(clutch_torque_nm * slip_speed_rpm * RAD_S_PER_RPM)
    return float(np.trapezoid(power_w, t_s))


@dataclass(frozen=True)
class PhaseRecord:
    """One TCU_STAT frame as the metrics need it."""

    t_ms: int
    phase: int
    shift_number: int
    source_gear: int
    target_gear: int
    fail_reason: int


@dataclass(frozen=True)
class ShiftMarks:
    """Time marks of one shift (ms); ``None`` for a phase the shift never reached."""

    shift_number: int
    source_gear: int
    target_gear: int
    t0: int
    t1: int | None
    t2: int | None
    t3: int | None
    t3e: int | None
    t4: int | None
    #: the last tick seen in the shift (t4, or where it aborted or the record ended)
    end: int
    completed: bool
    fail_reason: int

    def duration(self, start: int | None, stop: int | None) -> int | None:
        return None if start is None or stop is None else stop - start


def shift_marks(records: Iterable[PhaseRecord]) -> list[ShiftMarks]:
    """Cut the TCU_STAT stream into shifts and read their time marks.

    A shift starts when the phase leaves idle for torque unload and ends when it
    returns to idle after torque recovery (completed; for a shift to neutral, after
    the pickup, which is then t2 and t4), or goes to the safe state or back to idle
    from any other phase (aborted), or the record ends.
    """
    out: list[ShiftMarks] = []
    current: dict[str, int | None] | None = None
    meta: tuple[int, int, int] = (0, 0, 0)
    previous_phase = PHASE_IDLE
    last_t = 0
    reason = 0

    def close(end: int, completed: bool) -> None:
        nonlocal current
        assert current is not None
        out.append(
            ShiftMarks(
                shift_number=meta[0],
                source_gear=meta[1],
                target_gear=meta[2],
                t0=int(current["t0"] or 0),
                t1=current["t1"],
                t2=current["t2"],
                t3=current["t3"],
                t3e=current["t3e"],
                t4=end if completed else None,
                end=end,
                completed=completed,
                fail_reason=reason,
            )
        )
        current = None

    for rec in records:
        last_t = rec.t_ms
        if rec.phase != previous_phase:
            if current is None and rec.phase == PHASE_TORQUE_UNLOAD:
                current = {"t0": rec.t_ms, "t1": None, "t2": None, "t3": None, "t3e": None}
                meta = (rec.shift_number, rec.source_gear, rec.target_gear)
                reason = 0
            elif current is not None:
                mark = {
                    PHASE_PICKUP: "t1",
                    PHASE_SPEED_SYNC: "t2",
                    PHASE_ENGAGE: "t3",
                    PHASE_TORQUE_RECOVERY: "t3e",
                }.get(rec.phase)
                if mark is not None and current[mark] is None:
                    current[mark] = rec.t_ms
                elif rec.phase == PHASE_IDLE:
                    to_neutral = meta[2] == 0 and previous_phase == PHASE_PICKUP
                    if to_neutral:  # a shift to neutral ends with the pickup (t2)
                        current["t2"] = rec.t_ms
                    close(rec.t_ms, completed=previous_phase == PHASE_TORQUE_RECOVERY or to_neutral)
                elif rec.phase == PHASE_SAFE_STATE:
                    reason = rec.fail_reason
                    close(rec.t_ms, completed=False)
            previous_phase = rec.phase
        if current is not None and rec.fail_reason:
            reason = rec.fail_reason
    if current is not None:
        close(last_t, completed=False)
    return out


@dataclass(frozen=True)
class ShiftMetrics:
    """The metrics of one shift, as written to ``metrics.json``."""

    from_gear: int
    to_gear: int
    t0_t1_ms: int | None
    t1_t2_ms: int | None
    t2_t3_ms: int | None
    t3_t4_ms: int | None
    engage_ms: int | None
    total_ms: int | None
    max_jerk: float
    friction_work_j: float
    completed: bool
    abort: str | None
    #: the signed jerk of largest magnitude within each phase the shift went through
    #: (:data:`JERK_PHASES`), m/s^3: where :attr:`max_jerk` comes from
    max_jerk_by_phase: dict[str, float] = field(default_factory=dict)

    def as_json(self) -> dict[str, object]:
        """The contract's field names (``from``/``to``, not Python's)."""
        return {
            "from": self.from_gear,
            "to": self.to_gear,
            "t0_t1_ms": self.t0_t1_ms,
            "t1_t2_ms": self.t1_t2_ms,
            "t2_t3_ms": self.t2_t3_ms,
            "t3_t4_ms": self.t3_t4_ms,
            "engage_ms": self.engage_ms,
            "total_ms": self.total_ms,
            "max_jerk": round(self.max_jerk, 3),
            "friction_work_j": round(self.friction_work_j, 1),
            "completed": self.completed,
            "abort": self.abort,
            "max_jerk_by_phase": {k: round(v, 3) for k, v in self.max_jerk_by_phase.items()},
        }


#: phases of a shift between its marks: name, start mark, end mark
JERK_PHASES = (
    ("unload", "t0", "t1"),
    ("pickup", "t1", "t2"),
    ("sync", "t2", "t3"),
    ("engage", "t3", "t3e"),
    ("recovery", "t3e", "t4"),
)


def jerk_by_phase(marks: ShiftMarks, daq_t_s: np.ndarray, jerk_m_s3: np.ndarray
                  ) -> dict[str, float]:
    """Signed jerk of largest magnitude per phase (phases with both marks only; a
    sample on a boundary counts for both neighbours)."""
    out = {}
    for name, start, stop in JERK_PHASES:
        a, b = getattr(marks, start), getattr(marks, stop)
        if a is None or b is None:
            continue
        out[name] = max_abs_signed(jerk_m_s3[window(daq_t_s, a / 1e3, b / 1e3)])
    return out


def shift_metrics(
    marks: ShiftMarks,
    daq_t_s: np.ndarray,
    jerk_m_s3: np.ndarray,
    clutch_torque_nm: np.ndarray,
    slip_speed_rpm: np.ndarray,
    reason_names: Sequence[str] | None = None,
) -> ShiftMetrics:
    """Metrics of one shift from its marks and the (already filtered) DAQ signals."""
    mask = window(daq_t_s, marks.t0 / 1e3, marks.end / 1e3)
    abort = None
    if not marks.completed:
        names = reason_names or ()
        abort = (
            names[marks.fail_reason]
            if 0 <= marks.fail_reason < len(names)
            else f"reason {marks.fail_reason}"
        )
        if marks.fail_reason == 0:
            abort = "incomplete"
    return ShiftMetrics(
        from_gear=marks.source_gear,
        to_gear=marks.target_gear,
        t0_t1_ms=marks.duration(marks.t0, marks.t1),
        t1_t2_ms=marks.duration(marks.t1, marks.t2),
        t2_t3_ms=marks.duration(marks.t2, marks.t3),
        t3_t4_ms=marks.duration(marks.t3, marks.t4),
        engage_ms=marks.duration(marks.t3, marks.t3e),
        total_ms=marks.duration(marks.t0, marks.t4),
        max_jerk=max_abs_signed(jerk_m_s3[mask]),
        friction_work_j=friction_work_j(
            daq_t_s[mask], clutch_torque_nm[mask], slip_speed_rpm[mask]
        ),
        completed=marks.completed,
        abort=abort,
        max_jerk_by_phase=jerk_by_phase(marks, daq_t_s, jerk_m_s3),
    )


@dataclass(frozen=True)
class TrackingMetrics:
    """Actuator angle tracking (sim3-* scenarios), rad."""

    rmse_rad: float
    max_abs_error_rad: float
    overshoot_rad: float

    def as_json(self) -> dict[str, float]:
        return {
            "rmse_rad": round(self.rmse_rad, 5),
            "max_abs_error_rad": round(self.max_abs_error_rad, 5),
            "overshoot_rad": round(self.overshoot_rad, 5),
        }


def tracking_metrics(angle_rad: np.ndarray, reference_rad: np.ndarray) -> TrackingMetrics:
    """RMSE, max |error|, and overshoot: how far the angle goes past the final
    reference, in the direction of the move (0 if it never does)."""
    error = angle_rad - reference_rad
    final = float(reference_rad[-1]) if reference_rad.size else 0.0
    start = float(reference_rad[0]) if reference_rad.size else 0.0
    direction = 1.0 if final >= start else -1.0
    overshoot = max(0.0, float(np.max(direction * (angle_rad - final)))) if angle_rad.size else 0.0
    return TrackingMetrics(
        rmse_rad=float(np.sqrt(np.mean(error**2))) if error.size else 0.0,
        max_abs_error_rad=float(np.max(np.abs(error))) if error.size else 0.0,
        overshoot_rad=overshoot,
    )
