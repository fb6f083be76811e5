"""Shift metrics from recorded bus data only (docs/design.md section 8).

Every number here comes from frames on the bus: phase marks from TCU_STAT
(sent at once on every phase change, so 1 ms resolution), vehicle
acceleration, clutch slip speed and clutch torque from the 1 kHz DAQ stream.

* Phase durations: t0 (phase 1 entered) .. t1 (pickup) .. t2 (speed sync) ..
  t3 (engage) .. t3e (torque recovery) .. t4 (back to idle), in ms.
* Windows, in ms, both ends included (a sample on a boundary counts for both
  sides):

  - the *shift window* [t0, t4]. A shift that did not complete has no t4: its
    shift window ends where it ended (:attr:`ShiftMarks.end`: the TCU back to
    idle, after the safe state if it went there, or the end of the record);
  - the *settle window* [t4, t4 + :data:`SETTLE_WINDOW_MS`] (from ``end`` for a
    shift that did not complete). It ends earlier at the next shift's t0 or at
    the end of the DAQ record, whichever comes first (:func:`settle_end_ms`;
    ``settle_ms`` in the metrics says how long it was).

* Maximum jerk: the acceleration is low-pass filtered (zero-phase, 2nd-order
  Butterworth at 10 Hz) over the whole record, then differentiated; the signed
  value of largest magnitude over the shift and settle windows is ``max_jerk``
  (the contract's figure), over the shift window only ``max_jerk_shift``, and
  per phase and the settle window ``max_jerk_by_phase``, in m/s^3.
* Friction work: the integral of |T_cl (omega_e - omega_EM)| over the shift and
  settle windows (``friction_work_j``), and over the shift window only
  (``friction_work_shift_j``), J. The settle window is included because the clutch
  can still slip after t4 and that slip is felt and wears the clutch: the
  supervisor closes it in idle (an EV to hybrid engine start right after the
  shift) and a locked clutch breaks away when the recovered torque exceeds its
  static capacity (bench-accel 2->3 of the first build: 184 rpm and 1.1 kJ in
  the 300 ms after t4).
* Completion: a shift is completed only if the TCU went back to idle from torque
  recovery (from the pickup for a shift to neutral) and reported no abort
  between t0 and that return to idle: no fail reason of this shift, no
  ShiftAborted flag, no safe state (phase or flag); see :func:`shift_marks`.
  ``abort`` then names the reason by its DBC FailReason label.

Pure functions on arrays and records; the recorder and the report call them.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from dbc.enums import FailReason, Phase

JERK_FILTER_HZ = 10.0  # Butterworth cut-off of the contract
JERK_FILTER_ORDER = 2
RAD_S_PER_RPM = math.pi / 30.0

#: Settling time after t4 that belongs to the shift, ms (docs/design.md section 8: a clunk
#: right after the clutch locks is part of the shift). The clunk is the first swing of
#: the driveline's shuffle mode once the dog teeth and the clutch carry the torque
#: again; 300 ms holds its first half period in every gear (1.7 Hz in 1st: 294 ms;
#: 4.4 Hz in 4th: 114 ms; 15 Hz in 8th: 33 ms; docs/model.md, driveline spring).
SETTLE_WINDOW_MS = 300

#: ``abort`` of a shift the TCU flagged as aborted (TcuFltShiftAborted) without giving
#: a fail reason: the flag's name, as there is no FailReason label to give.
ABORT_FLAG_ONLY = "ShiftAborted"
#: ``abort`` of a shift that did not complete and had nothing reported against it: the
#: record ended during the shift, or the TCU went back to idle from a phase that does
#: not end a shift.
ABORT_INCOMPLETE = "incomplete"


def filtered_acceleration(accel: np.ndarray, sample_rate_hz: float) -> np.ndarray:
    """Zero-phase 2nd-order Butterworth low pass at 10 Hz (``filtfilt``).

    :raises ValueError: if the record is too short for the filter's padding.
    """
    # imported here: scipy.signal costs about 1 s of start-up (it imports scipy.stats),
    # which the commands that compute no jerk (bench --help, send, report) need not pay
    from scipy import signal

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
    phase: int  # TcuPhase
    shift_number: int
    source_gear: int
    target_gear: int
    fail_reason: int  # TcuFailReason, 0 = none
    shift_aborted: bool  # TcuFltShiftAborted
    admission_refused: bool  # TcuFltAdmissionRefused
    safe_state: bool  # TcuFltSafeState

    @property
    def reports_abort(self) -> bool:
        """Whether this frame says the running shift failed: the safe state (phase or
        flag), the ShiftAborted flag, or a fail reason that is not only the refusal of
        another request (TcuFailReason with TcuFltAdmissionRefused set and ShiftAborted
        clear: e.g. ShiftInProgress when the bench asked for another gear meanwhile;
        the DBC's TcuFailReason is why "the last shift request was refused or the last
        shift aborted")."""
        refusal_only = self.admission_refused and not self.shift_aborted
        return (
            self.phase == Phase.SAFE_STATE
            or self.safe_state
            or self.shift_aborted
            or (self.fail_reason != FailReason.NONE and not refusal_only)
        )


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
    #: back to idle after a completed shift; ``None`` if it did not complete
    t4: int | None
    #: the last tick of the shift: t4, or where the TCU returned to idle after an
    #: abort (after the safe state if it went there), or where the record ended
    end: int
    completed: bool
    #: the first fail reason reported against this shift (TcuFailReason), 0 if none
    fail_reason: int
    #: the TCU reported the safe state during the shift (TcuPhase or TcuFltSafeState)
    safe_state: bool
    #: the TCU set TcuFltShiftAborted during the shift
    shift_aborted: bool

    def duration(self, start: int | None, stop: int | None) -> int | None:
        return None if start is None or stop is None else stop - start


#: the mark a shift takes when its phase (TcuPhase value) is entered
_MARK_OF_PHASE: dict[int, str] = {
    Phase.PICKUP: "t1",
    Phase.SPEED_SYNC: "t2",
    Phase.ENGAGE: "t3",
    Phase.TORQUE_RECOVERY: "t3e",
}


@dataclass
class _OpenShift:
    """A shift being read off the TCU_STAT stream (mutable; private to shift_marks)."""

    first: PhaseRecord
    marks: dict[str, int] = field(default_factory=dict)
    fail_reason: int = FailReason.NONE
    safe_state: bool = False
    shift_aborted: bool = False

    def note(self, rec: PhaseRecord) -> None:
        """Take what ``rec`` reports against the shift (the first reason is kept)."""
        if not rec.reports_abort:
            return
        self.safe_state |= rec.phase == Phase.SAFE_STATE or rec.safe_state
        self.shift_aborted |= rec.shift_aborted
        if self.fail_reason == FailReason.NONE:
            self.fail_reason = rec.fail_reason

    def close(self, end: int, finished: bool) -> ShiftMarks:
        """The marks of the shift ending at ``end``; ``finished``: it went back to idle
        from the phase that ends a shift."""
        failed = self.fail_reason != FailReason.NONE or self.safe_state or self.shift_aborted
        completed = finished and not failed
        return ShiftMarks(
            shift_number=self.first.shift_number,
            source_gear=self.first.source_gear,
            target_gear=self.first.target_gear,
            t0=self.first.t_ms,
            t1=self.marks.get("t1"),
            t2=self.marks.get("t2"),
            t3=self.marks.get("t3"),
            t3e=self.marks.get("t3e"),
            t4=end if completed else None,
            end=end,
            completed=completed,
            fail_reason=self.fail_reason,
            safe_state=self.safe_state,
            shift_aborted=self.shift_aborted,
        )


def shift_marks(records: Iterable[PhaseRecord]) -> list[ShiftMarks]:
    """Cut the TCU_STAT stream into shifts and read their time marks.

    A shift starts when the phase leaves idle for torque unload and ends when the
    phase returns to idle (through the safe state, if the TCU went there), or when
    the record ends. It is completed only if it returned to idle from torque
    recovery (for a shift to neutral, from the pickup, which is then t2 and t4) and
    no frame from its t0 to its return to idle reported an abort
    (:attr:`PhaseRecord.reports_abort`), whatever phase followed: a torque recovery
    that times out goes back to idle with PhaseTimeout and is not completed.
    """
    out: list[ShiftMarks] = []
    current: _OpenShift | None = None
    previous_phase: int = Phase.IDLE
    last_t = 0
    for rec in records:
        last_t = rec.t_ms
        if current is None:
            if rec.phase == Phase.TORQUE_UNLOAD and previous_phase != Phase.TORQUE_UNLOAD:
                current = _OpenShift(rec)
                current.note(rec)
        else:
            current.note(rec)
            if rec.phase != previous_phase:
                mark = _MARK_OF_PHASE.get(rec.phase)
                if mark is not None and mark not in current.marks:
                    current.marks[mark] = rec.t_ms
                elif rec.phase == Phase.IDLE:
                    to_neutral = (
                        current.first.target_gear == 0 and previous_phase == Phase.PICKUP
                    )
                    if to_neutral:  # a shift to neutral ends with the pickup (t2)
                        current.marks["t2"] = rec.t_ms
                    finished = previous_phase == Phase.TORQUE_RECOVERY or to_neutral
                    out.append(current.close(rec.t_ms, finished))
                    current = None
        previous_phase = rec.phase
    if current is not None:
        out.append(current.close(last_t, finished=False))
    return out


def settle_end_ms(marks: ShiftMarks, next_t0_ms: int | None, daq_t_s: np.ndarray) -> int:
    """End of the settle window of ``marks``, ms: t4 (or ``end``) + :data:`SETTLE_WINDOW_MS`,
    or the next shift's t0, or the last DAQ sample, whichever comes first (never before
    ``end``; ``end`` itself without DAQ samples).

    :param next_t0_ms: t0 of the next shift in the record, ``None`` for the last one.
    :param daq_t_s: sample times of the DAQ record, s.
    """
    stop = marks.end + SETTLE_WINDOW_MS
    if next_t0_ms is not None:
        stop = min(stop, next_t0_ms)
    if daq_t_s.size == 0:
        return marks.end
    return max(marks.end, min(stop, round(float(daq_t_s[-1]) * 1e3)))


@dataclass(frozen=True)
class VehicleEstimate:
    """The TCU's mass and grade estimate a shift started with (TCU_VEH, held from t0
    through the shift) and its error against the run's truth (the scenario's
    settings: the plant's mass and grade)."""

    mass_kg: float
    grade_deg: float
    mass_std_kg: float
    true_mass_kg: float
    true_grade_deg: float
    #: EstState's name, lower case: ``nominal``, ``converged`` or ``lighter`` (the
    #: jerk bound used mass_kg + ``lighter_sigmas`` (2) mass_std_kg, under nominal)
    state: str = "nominal"

    @property
    def converged(self) -> bool:
        """The TCU took the estimate itself for its jerk bound (EstState Converged)."""
        return self.state == "converged"

    @property
    def mass_error_kg(self) -> float:
        return self.mass_kg - self.true_mass_kg

    @property
    def grade_error_deg(self) -> float:
        return self.grade_deg - self.true_grade_deg

    @classmethod
    def from_json(cls, item: Mapping[str, object]) -> VehicleEstimate:
        def number(key: str) -> float:
            return float(item[key])  # type: ignore[arg-type]

        return cls(
            mass_kg=number("mass_kg"),
            grade_deg=number("grade_deg"),
            mass_std_kg=number("mass_std_kg"),
            true_mass_kg=number("mass_kg") - number("mass_error_kg"),
            true_grade_deg=number("grade_deg") - number("grade_error_deg"),
            state=str(item.get("state", "converged" if item["converged"] else "nominal")),
        )

    def as_json(self) -> dict[str, object]:
        return {
            "mass_kg": round(self.mass_kg, 1),
            "grade_deg": round(self.grade_deg, 3),
            "mass_std_kg": round(self.mass_std_kg, 1),
            "converged": self.converged,
            "state": self.state,
            "mass_error_kg": round(self.mass_error_kg, 1),
            "mass_error_pct": round(100.0 * self.mass_error_kg / self.true_mass_kg, 2)
            if self.true_mass_kg > 0
            else None,
            "grade_error_deg": round(self.grade_error_deg, 3),
        }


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
    #: signed jerk of largest magnitude over the shift and settle windows, m/s^3
    max_jerk: float
    #: the same over the shift window [t0, t4] only, m/s^3
    max_jerk_shift: float
    #: length of the settle window after t4, ms (:data:`SETTLE_WINDOW_MS` unless the
    #: next shift or the record's end cut it)
    settle_ms: int
    #: clutch friction work over the shift and settle windows, J
    friction_work_j: float
    #: the same over the shift window only, J
    friction_work_shift_j: float
    completed: bool
    abort: str | None
    #: the signed jerk of largest magnitude within each phase the shift went through
    #: (:data:`JERK_PHASES`) and the settle window (``settle``), m/s^3: where
    #: :attr:`max_jerk` comes from
    max_jerk_by_phase: dict[str, float]
    #: the TCU's mass and grade estimate at t0 and its error (``None``: the log holds
    #: no TCU_VEH during the shift, or the run has no truth)
    vehicle_estimate: VehicleEstimate | None = None

    @classmethod
    def from_json(cls, item: Mapping[str, object]) -> ShiftMetrics:
        """From one entry of ``metrics.json``'s ``shifts``."""

        def opt_int(key: str) -> int | None:
            value = item[key]
            return None if value is None else int(value)  # type: ignore[call-overload]

        def number(key: str) -> float:
            return float(item[key])  # type: ignore[arg-type]

        abort = item["abort"]
        phases = item.get("max_jerk_by_phase")
        by_phase = phases if isinstance(phases, Mapping) else {}
        estimate = item.get("vehicle_estimate")
        return cls(
            from_gear=int(item["from"]),  # type: ignore[call-overload]
            to_gear=int(item["to"]),  # type: ignore[call-overload]
            completed=bool(item["completed"]),
            abort=None if abort is None else str(abort),
            t0_t1_ms=opt_int("t0_t1_ms"),
            t1_t2_ms=opt_int("t1_t2_ms"),
            t2_t3_ms=opt_int("t2_t3_ms"),
            t3_t4_ms=opt_int("t3_t4_ms"),
            engage_ms=opt_int("engage_ms"),
            total_ms=opt_int("total_ms"),
            max_jerk=number("max_jerk"),
            max_jerk_shift=number("max_jerk_shift"),
            settle_ms=int(item["settle_ms"]),  # type: ignore[call-overload]
            friction_work_j=number("friction_work_j"),
            friction_work_shift_j=number("friction_work_shift_j"),
            max_jerk_by_phase={str(k): float(v) for k, v in by_phase.items()},
            vehicle_estimate=VehicleEstimate.from_json(estimate)
            if isinstance(estimate, Mapping)
            else None,
        )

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
            "max_jerk_shift": round(self.max_jerk_shift, 3),
            "settle_ms": self.settle_ms,
            "friction_work_j": round(self.friction_work_j, 1),
            "friction_work_shift_j": round(self.friction_work_shift_j, 1),
            "completed": self.completed,
            "abort": self.abort,
            "max_jerk_by_phase": {k: round(v, 3) for k, v in self.max_jerk_by_phase.items()},
            "vehicle_estimate": None
            if self.vehicle_estimate is None
            else self.vehicle_estimate.as_json(),
        }


#: phases of a shift between its marks: name, start mark, end mark
JERK_PHASES = (
    ("unload", "t0", "t1"),
    ("pickup", "t1", "t2"),
    ("sync", "t2", "t3"),
    ("engage", "t3", "t3e"),
    ("recovery", "t3e", "t4"),
)
#: the name of the settle window in :attr:`ShiftMetrics.max_jerk_by_phase`
SETTLE = "settle"


def jerk_by_phase(
    marks: ShiftMarks, settle_end: int, daq_t_s: np.ndarray, jerk_m_s3: np.ndarray
) -> dict[str, float]:
    """Signed jerk of largest magnitude per phase (phases with both marks only) and in
    the settle window ``[end, settle_end]`` (if it is not empty); a sample on a
    boundary counts for both neighbours."""
    out = {}
    for name, start, stop in JERK_PHASES:
        a, b = getattr(marks, start), getattr(marks, stop)
        if a is None or b is None:
            continue
        out[name] = max_abs_signed(jerk_m_s3[window(daq_t_s, a / 1e3, b / 1e3)])
    if settle_end > marks.end:
        out[SETTLE] = max_abs_signed(
            jerk_m_s3[window(daq_t_s, marks.end / 1e3, settle_end / 1e3)]
        )
    return out


def abort_label(marks: ShiftMarks, reason_names: Sequence[str]) -> str | None:
    """``abort`` of a shift: ``None`` if it completed, else the DBC FailReason label of
    its first reason, SafeState's label for a safe state without a reason,
    :data:`ABORT_FLAG_ONLY` or :data:`ABORT_INCOMPLETE`.

    :param reason_names: TcuFailReason labels indexed by value (from the DBC).
    """

    def label(value: int) -> str:
        named = 0 <= value < len(reason_names) and reason_names[value]
        return reason_names[value] if named else f"reason {value}"

    if marks.completed:
        return None
    if marks.fail_reason != FailReason.NONE:
        return label(marks.fail_reason)
    if marks.safe_state:
        return label(FailReason.SAFE_STATE)
    if marks.shift_aborted:
        return ABORT_FLAG_ONLY
    return ABORT_INCOMPLETE


def shift_metrics(
    marks: ShiftMarks,
    daq_t_s: np.ndarray,
    jerk_m_s3: np.ndarray,
    clutch_torque_nm: np.ndarray,
    slip_speed_rpm: np.ndarray,
    reason_names: Sequence[str],
    *,
    next_t0_ms: int | None,
) -> ShiftMetrics:
    """Metrics of one shift from its marks and the (already filtered) DAQ signals.

    :param reason_names: TcuFailReason labels indexed by value (from the DBC).
    :param next_t0_ms: t0 of the next shift in the record (``None`` for the last one):
        the settle window ends there at the latest.
    """
    settle_end = settle_end_ms(marks, next_t0_ms, daq_t_s)
    shift = window(daq_t_s, marks.t0 / 1e3, marks.end / 1e3)
    whole = window(daq_t_s, marks.t0 / 1e3, settle_end / 1e3)
    return ShiftMetrics(
        from_gear=marks.source_gear,
        to_gear=marks.target_gear,
        t0_t1_ms=marks.duration(marks.t0, marks.t1),
        t1_t2_ms=marks.duration(marks.t1, marks.t2),
        t2_t3_ms=marks.duration(marks.t2, marks.t3),
        t3_t4_ms=marks.duration(marks.t3, marks.t4),
        engage_ms=marks.duration(marks.t3, marks.t3e),
        total_ms=marks.duration(marks.t0, marks.t4),
        max_jerk=max_abs_signed(jerk_m_s3[whole]),
        max_jerk_shift=max_abs_signed(jerk_m_s3[shift]),
        settle_ms=settle_end - marks.end,
        friction_work_j=friction_work_j(
            daq_t_s[whole], clutch_torque_nm[whole], slip_speed_rpm[whole]
        ),
        friction_work_shift_j=friction_work_j(
            daq_t_s[shift], clutch_torque_nm[shift], slip_speed_rpm[shift]
        ),
        completed=marks.completed,
        abort=abort_label(marks, reason_names),
        max_jerk_by_phase=jerk_by_phase(marks, settle_end, daq_t_s, jerk_m_s3),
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
