"""Metric functions against synthetic signals with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from bench.metrics import (
    PhaseRecord,
    friction_work_j,
    jerk,
    max_abs_signed,
    shift_marks,
    shift_metrics,
    tracking_metrics,
)

FS = 1000.0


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
    return [PhaseRecord(t, p, shift, 4, 5, reason if p == 6 else 0) for t, p in marks]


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
    zeros = np.zeros_like(t)
    metrics = shift_metrics(marks, t, zeros, zeros, zeros)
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
        "friction_work_j": 0.0,
        "completed": True,
        "abort": None,
        "max_jerk_by_phase": dict.fromkeys(
            ("unload", "pickup", "sync", "engage", "recovery"), 0.0),
    }


def test_aborted_shift_reports_its_reason_and_no_total() -> None:
    records = _records([(0, 0), (100, 1), (150, 2), (900, 6), (950, 0)], reason=8)
    (marks,) = shift_marks(records)
    assert not marks.completed and marks.t4 is None and marks.fail_reason == 8
    t = np.arange(0.0, 1.0, 1 / FS)
    zeros = np.zeros_like(t)
    names = ["None"] * 8 + ["PhaseTimeout"]
    metrics = shift_metrics(marks, t, zeros, zeros, zeros, names)
    assert metrics.total_ms is None and metrics.t1_t2_ms is None and metrics.t0_t1_ms == 50
    assert metrics.abort == "PhaseTimeout"


def test_two_shifts_and_the_window_of_each() -> None:
    records = _records([(0, 0), (100, 1), (150, 2), (200, 3), (250, 4), (260, 5), (400, 0)])
    records += _records([(1000, 1), (1050, 2), (1100, 3), (1150, 4), (1160, 5), (1300, 0)], 2)
    first, second = shift_marks(records)
    assert (first.shift_number, second.shift_number) == (1, 2)
    t = np.arange(0.0, 2.0, 1 / FS)
    jerk_signal = np.where((t > 1.2) & (t < 1.21), -9.0, 0.0) + np.where(t > 1.5, 50.0, 0.0)
    zeros = np.zeros_like(t)
    assert shift_metrics(first, t, jerk_signal, zeros, zeros).max_jerk == 0.0
    assert shift_metrics(second, t, jerk_signal, zeros, zeros).max_jerk == -9.0  # 1.5 s is after t4


def test_jerk_by_phase_puts_each_peak_in_its_phase() -> None:
    # marks t0..t4 = 1000, 1060, 1120, 1170, 1200, 1340 ms; one peak inside each phase
    records = _records([(0, 0), (1000, 1), (1060, 2), (1120, 3), (1170, 4), (1200, 5),
                        (1340, 0)])
    (marks,) = shift_marks(records)
    t = np.arange(0.0, 2.0, 1 / FS)
    peaks = {"unload": (1.03, -4.0), "pickup": (1.09, 2.0), "sync": (1.15, -1.0),
             "engage": (1.185, 3.0), "recovery": (1.30, -7.0)}
    jerk_signal = np.zeros_like(t)
    for at, value in peaks.values():
        jerk_signal[round(at * FS)] = value
    jerk_signal[round(1.6 * FS)] = 99.0  # after t4: in no phase
    zeros = np.zeros_like(t)
    m = shift_metrics(marks, t, jerk_signal, zeros, zeros)
    assert m.max_jerk_by_phase == {name: v for name, (_, v) in peaks.items()}
    assert m.max_jerk == -7.0
    # a shift that never reached sync has no sync, engage or recovery entries
    aborted = _records([(0, 0), (100, 1), (150, 2), (900, 6), (950, 0)], reason=8)
    (a,) = shift_marks(aborted)
    assert set(shift_metrics(a, t, jerk_signal, zeros, zeros).max_jerk_by_phase) == {"unload"}


def test_tracking_metrics() -> None:
    reference = np.full(100, 10.0)
    angle = np.concatenate([np.linspace(0.0, 10.5, 50), np.full(50, 10.0)])
    m = tracking_metrics(angle, reference)
    assert m.overshoot_rad == pytest.approx(0.5)
    assert m.max_abs_error_rad == pytest.approx(10.0)
    expected_rmse = math.sqrt(np.mean((angle - reference) ** 2))
    assert m.rmse_rad == pytest.approx(expected_rmse)


def test_a_shift_to_neutral_ends_with_its_pickup() -> None:
    records = [PhaseRecord(t, p, 1, 4, 0, 0) for t, p in [(0, 0), (500, 1), (560, 2), (620, 0)]]
    (marks,) = shift_marks(records)
    assert marks.completed and (marks.t1, marks.t2, marks.t4) == (560, 620, 620)
    assert marks.t3 is None and marks.t3e is None
