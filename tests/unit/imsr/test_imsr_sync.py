"""LQ speed control and disturbance observer (Appendix B)."""

from __future__ import annotations

import math

import pytest

from tcu.imsr.sync_lq import DisturbanceObserver, design, lq_gain, time_to_band_s
from tcu.imsr_params import SyncLqCalibration
from tcu.params import TcuParams


def test_gain_is_sqrt_q_over_r_and_gives_the_wanted_time() -> None:
    cal = SyncLqCalibration(time_to_sync_s=0.05, r_weight=3.0)
    d = design(TcuParams(), cal)
    assert d.gain == pytest.approx(math.sqrt(d.q / d.r))
    t = time_to_band_s(d.alpha, cal.reference_error_rad_s, cal.band_rad_s)
    assert t == pytest.approx(0.05)
    assert lq_gain(d.a, d.b, 0.05, 45.0, 1.0) == pytest.approx(d.gain)


def test_closed_loop_reaches_the_band_in_the_time_of_eq_a13() -> None:
    """Eq. 17 with an unknown constant torque, the law A17 with the observer A15."""
    cal = SyncLqCalibration(time_to_sync_s=0.04, reference_error_rad_s=10.0, band_rad_s=0.5)
    d = design(TcuParams(), cal)
    obs = DisturbanceObserver(d.a, d.b, d.observer_gain)
    d1 = -8.0  # Nm, as the observer's start value (known drag at t0)
    r, x, h = 100.0, 90.0, 1e-5
    obs.reset(x, d1)
    t, reached = 0.0, None
    while t < 0.2:
        u = -d.gain * (x - r) - obs.estimate - d.a / d.b * r
        obs.update(x, u, h)
        x += h * (d.a * x + d.b * (u + d1))
        t += h
        if reached is None and abs(x - r) <= cal.band_rad_s:
            reached = t
    assert reached == pytest.approx(time_to_band_s(d.alpha, 10.0, 0.5), rel=0.02)


def test_observer_error_of_a_constant_disturbance_decays_at_rate_l_b() -> None:
    cal = SyncLqCalibration(observer_bandwidth_1_s=60.0)
    d = design(TcuParams(), cal)
    obs = DisturbanceObserver(d.a, d.b, d.observer_gain)
    d1, x, u, h = 25.0, 50.0, 10.0, 1e-5
    obs.reset(x, 0.0)
    errors = []
    for _ in range(5000):  # 50 ms
        obs.update(x, u, h)
        x += h * (d.a * x + d.b * (u + d1))
        errors.append(obs.estimate - d1)
    rate = math.log(abs(errors[999]) / abs(errors[4999])) / (4000 * h)
    assert rate == pytest.approx(d.observer_gain * d.b, rel=0.02)
    assert rate == pytest.approx(60.0, rel=0.02)
