"""Metric functions against synthetic signals with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bench.analysis import fail_reason_names
from bench.metrics import (
    SETTLE_WINDOW_MS,
    PhaseRecord,
    ShiftMarks,
    ShiftMetrics,
    friction_work_j,
    jerk,
    max_abs_signed,
    shift_marks,
    shift_metrics,
    tracking_metrics,
)
from dbc import database

FS = 1000.0
#: TcuFailReason labels from the DBC, indexed by value
NAMES = fail_reason_names(database.load())


def test_jerk_of_a_cubic_acceleration() -> None:
    # a(t) = c t^3 is far below the 10 Hz corner: jerk = 3 c t^2 away from the ends
    t = np.arange(0.0, 3.0, 1 / FS)
    c = 0.8
    j = jerk(c * t**3, FS)
    middle = (t > 0.5) & (t < 2.5)
    np.testing.assert_allclose(j[middle], 3 * c * t[middle] ** 2, rtol=2e-3, atol=2e-3)


@pytest.mark.parametrize("freq", [2.0, 10.0, 20.0])
def test_jerk_of_a_sine_follows_the_filter_gain(freq: float) -> None:
    # filtfilt of a 2nd-order Butterworth: |H|^2 = 1 / (1 + (f / fc)^4)
    t = np.arange(0.0, 4.0, 1 / FS)
    amplitude = 0.5
    j = jerk(amplitude * np.sin(2 * math.pi * freq * t), FS)
    gain = 1.0 / (1.0 + (freq / 10.0) ** 4)
    expected = amplitude * 2 * math.pi * freq * gain
    middle = (t > 1.0) & (t < 3.0)
    assert np.max(np.abs(j[middle])) == pytest.approx(expected, rel=0.01)


def test_max_abs_keeps_the_sign() -> None:
    assert max_abs_signed(np.array([1.0, -7.58, 3.0])) == -7.58
    assert max_abs_signed(np.array([])) == 0.0


def test_friction_work_of_constant_slip() -> None:
    t = np.arange(0.0, 0.5 + 1e-9, 1 / FS)
    torque = np.full_like(t, 100.0)  # Nm
    slip = np.full_like(t, -100.0)  # rpm, sign does not matter
    assert friction_work_j(t, torque, slip) == pytest.approx(100 * 100 * math.pi / 30 * 0.5)


def test_friction_work_of_a_linear_slip_ramp() -> None:
    # slip 300 -> 0 rpm over 0.2 s at 500 Nm: W = 500 * (300 pi/30) / 2 * 0.2
    t = np.arange(0.0, 0.2 + 1e-9, 1 / FS)
    slip = 300.0 * (1 - t / 0.2)
    work = friction_work_j(t, np.full_like(t, 500.0), slip)
    assert work == pytest.approx(500 * 300 * math.pi / 30 / 2 * 0.2, rel=1e-6)


def _records(marks: list[tuple[int, int]], shift: int = 1, reason: int = 0) -> list[PhaseRecord]:
    """TCU_STAT frames of one shift; ``reason`` on the safe-state frames, with the
    ShiftAborted and SafeState flags the TCU sets with it."""
    out = []
    for t, p in marks:
        r = reason if p == 6 else 0
        out.append(PhaseRecord(t, p, shift, 4, 5, r, bool(r), False, p == 6))
    return out


def _metrics(
    marks: ShiftMarks, t: np.ndarray, jerk_signal: np.ndarray, next_t0_ms: int | None = None
) -> ShiftMetrics:
    zeros = np.zeros_like(t)
    return shift_metrics(marks, t, jerk_signal, zeros, zeros, NAMES, next_t0_ms=next_t0_ms)


def test_phase_durations_from_known_marks() -> None:
    records = _records(
        [
            (990, 0),
            (1000, 1),
            (1060, 2),
            (1120, 3),
            (1170, 4),
            (1200, 5),
            (1210, 5),
            (1340, 0),
            (1350, 0),
        ]
    )
    (marks,) = shift_marks(records)
    assert (marks.t0, marks.t1, marks.t2, marks.t3, marks.t3e, marks.t4) == (
        1000,
        1060,
        1120,
        1170,
        1200,
        1340,
    )
    assert marks.completed
    t = np.arange(0.0, 2.0, 1 / FS)
    metrics = _metrics(marks, t, np.zeros_like(t))
    assert metrics.as_json() == {
        "from": 4,
        "to": 5,
        "t0_t1_ms": 60,
        "t1_t2_ms": 60,
        "t2_t3_ms": 50,
        "t3_t4_ms": 170,
        "engage_ms": 30,
        "total_ms": 340,
        "max_jerk": 0.0,
        "max_jerk_shift": 0.0,
        "settle_ms": SETTLE_WINDOW_MS,
        "friction_work_j": 0.0,
        "friction_work_shift_j": 0.0,
        "completed": True,
        "abort": None,
        "max_jerk_by_phase": dict.fromkeys(
            ("unload", "pickup", "sync", "engage", "recovery", "settle"), 0.0),
        "vehicle_estimate": None,  # shift_metrics knows no truth: bench.analysis adds it
    }


def test_aborted_shift_reports_its_reason_and_no_total() -> None:
    records = _records([(0, 0), (100, 1), (150, 2), (900, 6), (950, 0)], reason=8)
    (marks,) = shift_marks(records)
    assert not marks.completed and marks.t4 is None and marks.fail_reason == 8
    assert marks.end == 950  # the shift lasts until the TCU is back to idle
    t = np.arange(0.0, 1.0, 1 / FS)
    metrics = _metrics(marks, t, np.zeros_like(t))
    assert metrics.total_ms is None and metrics.t1_t2_ms is None and metrics.t0_t1_ms == 50
    assert metrics.abort == "PhaseTimeout"


def test_two_shifts_and_the_window_of_each() -> None:
    records = _records([(0, 0), (100, 1), (150, 2), (200, 3), (250, 4), (260, 5), (400, 0)])
    records += _records([(1000, 1), (1050, 2), (1100, 3), (1150, 4), (1160, 5), (1300, 0)], 2)
    first, second = shift_marks(records)
    assert (first.shift_number, second.shift_number) == (1, 2)
    t = np.arange(0.0, 2.0, 1 / FS)
    jerk_signal = (
        np.where((t > 1.2) & (t < 1.21), -9.0, 0.0)  # in the second shift
        + np.where((t > 1.5) & (t < 1.55), 50.0, 0.0)  # in its settle window (to 1.6 s)
        + np.where(t > 1.65, 70.0, 0.0)  # after it
    )
    assert _metrics(first, t, jerk_signal, next_t0_ms=second.t0).max_jerk == 0.0
    m = _metrics(second, t, jerk_signal)
    assert (m.max_jerk, m.max_jerk_shift, m.max_jerk_by_phase["settle"]) == (50.0, -9.0, 50.0)


def test_jerk_by_phase_puts_each_peak_in_its_phase() -> None:
    # marks t0..t4 = 1000, 1060, 1120, 1170, 1200, 1340 ms; one peak inside each phase
    records = _records([(0, 0), (1000, 1), (1060, 2), (1120, 3), (1170, 4), (1200, 5),
                        (1340, 0)])
    (marks,) = shift_marks(records)
    t = np.arange(0.0, 2.0, 1 / FS)
    peaks = {"unload": (1.03, -4.0), "pickup": (1.09, 2.0), "sync": (1.15, -1.0),
             "engage": (1.185, 3.0), "recovery": (1.30, -7.0), "settle": (1.50, 5.0)}
    jerk_signal = np.zeros_like(t)
    for at, value in peaks.values():
        jerk_signal[round(at * FS)] = value
    jerk_signal[round(1.7 * FS)] = 99.0  # after t4 + 300 ms: in no window
    m = _metrics(marks, t, jerk_signal)
    assert m.max_jerk_by_phase == {name: v for name, (_, v) in peaks.items()}
    assert m.max_jerk == -7.0 and m.max_jerk_shift == -7.0
    # a shift that never reached sync has no sync, engage or recovery entries
    aborted = _records([(0, 0), (100, 1), (150, 2), (900, 6), (950, 0)], reason=8)
    (a,) = shift_marks(aborted)
    assert set(_metrics(a, t, jerk_signal).max_jerk_by_phase) == {"unload", "settle"}


# ----------------------------------------------------------------- jerk window, closed form
#: marks of the shift of the window tests, ms (t0, t1, t2, t3, t3e, t4)
T0, T1, T2, T3, T3E, T4 = 1000, 1060, 1120, 1170, 1200, 1340
PULSE_SIGMA_S = 0.02  # width of the jerk pulses: 20 ms, well inside the filter's band


def _shift_records(next_t0: int | None = None) -> list[PhaseRecord]:
    records = _records([(0, 0), (T0, 1), (T1, 2), (T2, 3), (T3, 4), (T3E, 5), (T4, 0)])
    if next_t0 is not None:
        records += _records([(next_t0, 1), (next_t0 + 60, 2), (next_t0 + 400, 0)], shift=2)
    return records


def _accel_of_jerk_pulses(t: np.ndarray, pulses: list[tuple[float, float]]) -> np.ndarray:
    """Acceleration whose exact jerk is a sum of Gaussian pulses j(t) = J exp(-(t - tp)^2 /
    (2 sigma^2)): a(t) = J sigma sqrt(pi / 2) (1 + erf((t - tp) / (sigma sqrt 2)))."""
    sigma = PULSE_SIGMA_S
    accel = np.zeros_like(t)
    for at_s, amplitude in pulses:
        erf = np.vectorize(math.erf)((t - at_s) / (sigma * math.sqrt(2.0)))
        accel += amplitude * sigma * math.sqrt(math.pi / 2.0) * (1.0 + erf)
    return accel


def _filtered_pulse_peak(amplitude: float) -> float:
    """The peak of one Gaussian jerk pulse after the zero-phase 10 Hz Butterworth,
    computed in the frequency domain (independent of filtfilt): the pulse's spectrum is
    J sigma sqrt(2 pi) exp(-2 pi^2 sigma^2 f^2), real and even; filtfilt applies
    |H(f)|^2 of the digital 2nd-order Butterworth (bilinear with pre-warping),
    1 / (1 + (tan(pi f / fs) / tan(pi fc / fs))^4). At its centre the filtered pulse is
    the integral of their product over all frequencies."""
    from scipy.integrate import quad

    sigma = PULSE_SIGMA_S
    warp = math.tan(math.pi * 10.0 / FS)

    def density(f: float) -> float:
        gain = 1.0 / (1.0 + (math.tan(math.pi * f / FS) / warp) ** 4)
        spectrum = amplitude * sigma * math.sqrt(2 * math.pi)
        return spectrum * math.exp(-2 * math.pi**2 * sigma**2 * f**2) * gain

    value, _ = quad(density, 0.0, FS / 2, limit=200)
    return 2.0 * value


def test_the_pulse_oracle_is_what_the_jerk_code_computes() -> None:
    # the closed form above against jerk() on an isolated pulse: the filter takes about
    # a quarter of a 20 ms pulse's peak, so the oracle is not the trivial answer
    t = np.arange(0.0, 2.0, 1 / FS)
    j = jerk(_accel_of_jerk_pulses(t, [(1.0, 8.0)]), FS)
    expected = _filtered_pulse_peak(8.0)
    assert 0.6 * 8.0 < expected < 0.9 * 8.0
    assert float(np.max(j)) == pytest.approx(expected, rel=2e-3)


def test_a_jerk_peak_after_t4_within_the_settle_window_is_max_jerk_not_max_jerk_shift() -> None:
    (marks,) = shift_marks(_shift_records())
    t = np.arange(0.0, 3.0, 1 / FS)
    # -3 m/s^3 in torque recovery, +8 m/s^3 150 ms after t4 (the clunk after the lock)
    accel = _accel_of_jerk_pulses(t, [(1.25, -3.0), (T4 / 1e3 + 0.15, 8.0)])
    m = _metrics(marks, t, jerk(accel, FS))
    # pulses 240 ms (12 sigma) apart: each one's value at the other's peak is below
    # 1e-4 of it, far inside the tolerance
    assert m.max_jerk == pytest.approx(_filtered_pulse_peak(8.0), rel=2e-3)
    assert m.max_jerk_shift == pytest.approx(_filtered_pulse_peak(-3.0), rel=2e-3)
    assert m.max_jerk_by_phase["settle"] == m.max_jerk
    assert m.max_jerk_by_phase["recovery"] == m.max_jerk_shift
    assert m.settle_ms == SETTLE_WINDOW_MS


def test_a_jerk_peak_after_the_settle_window_is_in_no_figure() -> None:
    (marks,) = shift_marks(_shift_records())
    t = np.arange(0.0, 3.0, 1 / FS)
    late = T4 / 1e3 + SETTLE_WINDOW_MS / 1e3 + 0.15  # 150 ms after the settle window
    alone = _metrics(marks, t, jerk(_accel_of_jerk_pulses(t, [(1.25, -3.0)]), FS))
    m = _metrics(marks, t, jerk(_accel_of_jerk_pulses(t, [(1.25, -3.0), (late, 8.0)]), FS))
    small = _filtered_pulse_peak(-3.0)
    assert m.max_jerk == pytest.approx(small, rel=2e-3)
    assert m.max_jerk_shift == pytest.approx(small, rel=2e-3)
    # the late pulse changes no figure: at the end of the settle window, 150 ms (7.5 sigma)
    # before its peak, the filtered pulse is below 0.01 m/s^3 (the settle figure is the
    # small pulse's filter overshoot at t4, about 0.07 m/s^3, with or without it)
    assert m.max_jerk_by_phase["settle"] == pytest.approx(
        alone.max_jerk_by_phase["settle"], abs=0.01
    )
    assert abs(m.max_jerk_by_phase["settle"]) < 0.02 * _filtered_pulse_peak(8.0)


def test_the_next_shift_cuts_the_settle_window() -> None:
    next_t0 = T4 + 50
    first, second = shift_marks(_shift_records(next_t0))
    t = np.arange(0.0, 3.0, 1 / FS)
    # +8 m/s^3 at t4 + 200 ms: inside t4 + 300 ms, but 150 ms into the next shift
    accel = _accel_of_jerk_pulses(t, [(1.25, -3.0), (T4 / 1e3 + 0.2, 8.0)])
    j = jerk(accel, FS)
    m1 = _metrics(first, t, j, next_t0_ms=second.t0)
    assert m1.settle_ms == 50
    assert m1.max_jerk == pytest.approx(_filtered_pulse_peak(-3.0), rel=2e-3)
    assert _metrics(second, t, j).max_jerk == pytest.approx(_filtered_pulse_peak(8.0), rel=2e-3)


def test_the_end_of_the_record_cuts_the_settle_window() -> None:
    (marks,) = shift_marks(_shift_records())
    t = np.arange(0.0, (T4 + 120) / 1e3 + 1e-9, 1 / FS)  # the DAQ ends 120 ms after t4
    m = _metrics(marks, t, np.zeros_like(t))
    assert m.settle_ms == 120


def test_friction_work_covers_the_settle_window() -> None:
    (marks,) = shift_marks(_shift_records())
    t = np.arange(0.0, 3.0, 1 / FS)
    # 100 Nm at 100 rpm from t4 + 100 ms to t4 + 200 ms only: after the shift window
    tick = np.arange(t.size)
    slipping = (tick >= T4 + 100) & (tick <= T4 + 200)
    torque = np.where(slipping, 100.0, 0.0)
    slip = np.where(slipping, 100.0, 0.0)
    m = shift_metrics(marks, t, np.zeros_like(t), torque, slip, NAMES, next_t0_ms=None)
    assert m.friction_work_shift_j == 0.0
    # trapezoid over the switched pulse: 100 intervals of full power plus two half steps
    assert m.friction_work_j == pytest.approx(100 * 100 * math.pi / 30 * 0.101, rel=1e-6)


# ----------------------------------------------------------------- completion rule
def _rec(
    t: int,
    phase: int,
    reason: int = 0,
    aborted: bool = False,
    refused: bool = False,
    safe: bool = False,
) -> PhaseRecord:
    return PhaseRecord(t, phase, 1, 4, 5, reason, aborted, refused, safe or phase == 6)


def _one(records: list[PhaseRecord]) -> tuple[ShiftMarks, ShiftMetrics]:
    (marks,) = shift_marks(records)
    t = np.arange(0.0, 5.0, 1 / FS)
    return marks, _metrics(marks, t, np.zeros_like(t))


PHASE_TIMEOUT = NAMES.index("PhaseTimeout")
FEEDBACK_LOST = NAMES.index("FeedbackLost")
SHIFT_IN_PROGRESS = NAMES.index("ShiftInProgress")
UP_TO_RECOVERY = [_rec(0, 0), _rec(1000, 1), _rec(1060, 2), _rec(1120, 3), _rec(1170, 4),
                  _rec(1200, 5), _rec(1300, 5)]


def test_a_recovery_time_out_is_not_completed() -> None:
    # the TCU's torque recovery times out after 1500 ms: back to idle with PhaseTimeout
    # and ShiftAborted in the same frame (tcu.sequencer.next_phase)
    records = [*UP_TO_RECOVERY, _rec(2700, 0, PHASE_TIMEOUT, aborted=True),
               _rec(2710, 0, PHASE_TIMEOUT, aborted=True)]
    marks, m = _one(records)
    assert not m.completed and m.abort == "PhaseTimeout"
    assert marks.t4 is None and m.total_ms is None and marks.end == 2700


def test_a_safe_state_entry_mid_shift_is_not_completed() -> None:
    records = [_rec(0, 0), _rec(1000, 1), _rec(1060, 2),
               _rec(1100, 6, FEEDBACK_LOST, aborted=True), _rec(1500, 6, FEEDBACK_LOST, True),
               _rec(1600, 0, FEEDBACK_LOST, aborted=True)]
    marks, m = _one(records)
    assert not m.completed and m.abort == "FeedbackLost"
    assert marks.safe_state and marks.end == 1600  # the shift lasts until back to idle


@pytest.mark.parametrize(
    ("during_sync", "abort"),
    [
        (_rec(1150, 3, safe=True), "SafeState"),  # the flag without phase or reason
        (_rec(1150, 6), "SafeState"),  # the safe-state phase without a reason
        (_rec(1150, 3, aborted=True), "ShiftAborted"),  # the flag without a reason
        (_rec(1150, 3, PHASE_TIMEOUT), "PhaseTimeout"),  # a reason without the flag
    ],
)
def test_any_report_of_an_abort_fails_the_shift_whatever_phase_follows(
    during_sync: PhaseRecord, abort: str
) -> None:
    # the report comes in sync; the phases then go on to a normal end of recovery
    records = [*UP_TO_RECOVERY[:4], during_sync, *UP_TO_RECOVERY[4:], _rec(1400, 0)]
    _, m = _one(records)
    assert not m.completed and m.abort == abort


def test_the_refusal_of_another_request_during_a_shift_does_not_fail_it() -> None:
    # the bench asks for another gear during sync: refused with ShiftInProgress
    # (TcuFltAdmissionRefused), the running shift goes on (tcu.admission.admit)
    refusal = _rec(1150, 3, SHIFT_IN_PROGRESS, refused=True)
    records = [*UP_TO_RECOVERY[:4], refusal, *UP_TO_RECOVERY[4:], _rec(1400, 0)]
    marks, m = _one(records)
    assert m.completed and m.abort is None and marks.t4 == 1400


def test_a_shift_cut_by_the_end_of_the_record_is_incomplete() -> None:
    _, m = _one(UP_TO_RECOVERY)
    assert not m.completed and m.abort == "incomplete"


def test_tracking_metrics() -> None:
    reference = np.full(100, 10.0)
    angle = np.concatenate([np.linspace(0.0, 10.5, 50), np.full(50, 10.0)])
    m = tracking_metrics(angle, reference)
    assert m.overshoot_rad == pytest.approx(0.5)
    assert m.max_abs_error_rad == pytest.approx(10.0)
    expected_rmse = math.sqrt(np.mean((angle - reference) ** 2))
    assert m.rmse_rad == pytest.approx(expected_rmse)


def test_a_shift_to_neutral_ends_with_its_pickup() -> None:
    records = [PhaseRecord(t, p, 1, 4, 0, 0, False, False, False)
               for t, p in [(0, 0), (500, 1), (560, 2), (620, 0)]]
    (marks,) = shift_marks(records)
    assert marks.completed and (marks.t1, marks.t2, marks.t4) == (560, 620, 620)
    assert marks.t3 is None and marks.t3e is None
