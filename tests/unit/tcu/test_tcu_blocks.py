"""The small control blocks: filter, rate limiter, ramp, PID with anti-windup."""

from __future__ import annotations

import math

import pytest

from tcu.blocks import FirstOrderFilter, Pid, Ramp, RateLimiter, clamp


def test_clamp() -> None:
    assert clamp(5.0, 0.0, 1.0) == 1.0
    assert clamp(-5.0, 0.0, 1.0) == 0.0
    assert clamp(0.5, 0.0, 1.0) == 0.5


def test_first_order_filter_is_exact_for_a_held_step() -> None:
    f = FirstOrderFilter(0.01)
    for _ in range(10):
        f.update(1.0, 0.001)
    assert f.value == pytest.approx(1.0 - math.exp(-1.0), rel=1e-12)
    f.reset()
    assert f.value == 0.0
    with pytest.raises(ValueError):
        FirstOrderFilter(0.0)


def test_rate_limiter_rise_and_fall() -> None:
    r = RateLimiter(1000.0, 2000.0)
    assert r.update(10.0, 0.001) == pytest.approx(1.0)
    r.reset(10.0)
    assert r.update(0.0, 0.001) == pytest.approx(8.0)
    assert r.update(7.9, 0.001) == pytest.approx(7.9)
    with pytest.raises(ValueError):
        RateLimiter(-1.0)


def test_ramp() -> None:
    ramp = Ramp(100)
    ramp.reset(0.0, 10.0, 1000)
    assert ramp.update(999) == 0.0
    assert ramp.update(1050) == pytest.approx(5.0)
    assert not ramp.done(1099) and ramp.done(1100)
    assert ramp.update(5000) == 10.0
    step = Ramp(0)
    step.reset(3.0, 4.0, 0)
    assert step.update(0) == 4.0
    with pytest.raises(ValueError):
        Ramp(-1)


def test_pid_proportional_integral_and_limits() -> None:
    pid = Pid(kp=2.0, ki=10.0, kd=0.0, derivative_filter_s=0.01, output_min=-5.0, output_max=5.0)
    u = pid.update(1.0, 0.0, 0.001)
    assert u == pytest.approx(2.0 + 10.0 * 1.0 * 0.001)
    assert not pid.saturated
    u = pid.update(100.0, 0.0, 0.001)
    assert u == 5.0 and pid.saturated


def test_pid_anti_windup_keeps_the_integrator_out_of_saturation() -> None:
    pid = Pid(kp=1.0, ki=100.0, kd=0.0, derivative_filter_s=0.01, output_min=-1.0, output_max=1.0)
    for _ in range(10_000):  # 10 s pushed against the limit
        pid.update(10.0, 0.0, 0.001)
    integral_saturated = pid.integral
    assert integral_saturated <= 1.0
    # error reverses: the output leaves the limit at once (no wound-up integrator)
    u = pid.update(-0.5, 0.0, 0.001)
    assert u < 1.0


def test_pid_derivative_acts_on_the_measurement_without_a_kick() -> None:
    pid = Pid(kp=0.0, ki=0.0, kd=1.0, derivative_filter_s=0.001, output_min=-1e9, output_max=1e9)
    assert pid.update(0.0, 0.0, 0.001) == 0.0
    # reference step: no derivative kick
    assert pid.update(100.0, 0.0, 0.001) == 0.0
    # measurement rises at 1000 units/s: the filtered derivative opposes it
    u = 0.0
    for k in range(1, 50):
        u = pid.update(100.0, k * 1.0, 0.001)
    assert u == pytest.approx(-1000.0, rel=1e-3)


def test_pid_bumpless_reset_and_limit_change() -> None:
    pid = Pid(kp=0.0, ki=1.0, kd=0.0, derivative_filter_s=0.01, output_min=-10.0, output_max=10.0)
    pid.reset(3.0)
    assert pid.update(0.0, 0.0, 0.001) == pytest.approx(3.0)
    pid.set_limits(-1.0, 1.0)
    assert pid.update(0.0, 0.0, 0.001) == 1.0
    with pytest.raises(ValueError):
        pid.set_limits(2.0, 1.0)
    with pytest.raises(ValueError):
        Pid(1.0, 0.0, 0.0, 0.01, 1.0, -1.0)
