"""Small reusable control blocks, each with ``reset()`` and ``update()``.

They hold their own state and take the time step in, never reading a clock (docs/design.md
section 2), so they behave the same on the bench's 1 ms tick and in a test.
"""

from __future__ import annotations

import math


def clamp(value: float, low: float, high: float) -> float:
    """``value`` limited to ``[low, high]``.

    :param value: the value.
    :param low: lower bound.
    :param high: upper bound (>= low).
    """
    return low if value < low else high if value > high else value


class FirstOrderFilter:
    """Discrete first-order low-pass ``y += (x - y) (1 - exp(-dt / tau))`` (exact for a
    held input).

    :param time_constant_s: tau, > 0.
    :param initial: output before the first update.
    :raises ValueError: if the time constant is not positive.
    """

    __slots__ = ("_initial", "time_constant_s", "value")

    def __init__(self, time_constant_s: float, initial: float = 0.0) -> None:
        if not time_constant_s > 0.0:
            raise ValueError(f"time constant must be > 0, got {time_constant_s}")
        self.time_constant_s = time_constant_s
        self._initial = initial
        self.value = initial

    def reset(self, value: float | None = None) -> None:
        """Set the output (to the initial value if ``None``).

        :param value: new output.
        """
        self.value = self._initial if value is None else value

    def update(self, x: float, dt_s: float) -> float:
        """Advance by one step and return the new output.

        :param x: input.
        :param dt_s: step, s.
        """
        self.value += (x - self.value) * (1.0 - math.exp(-dt_s / self.time_constant_s))
        return self.value


class RateLimiter:
    """Output follows the input with a bounded rate of change.

    :param rise_per_s: largest increase per second, > 0.
    :param fall_per_s: largest decrease per second, > 0 (``rise_per_s`` if ``None``).
    :param initial: output before the first update.
    :raises ValueError: if a rate is not positive.
    """

    __slots__ = ("fall_per_s", "rise_per_s", "value")

    def __init__(
        self, rise_per_s: float, fall_per_s: float | None = None, initial: float = 0.0
    ) -> None:
        fall = rise_per_s if fall_per_s is None else fall_per_s
        if not (rise_per_s > 0.0 and fall > 0.0):
            raise ValueError(f"rates must be > 0, got {rise_per_s}, {fall}")
        self.rise_per_s = rise_per_s
        self.fall_per_s = fall
        self.value = initial

    def reset(self, value: float) -> None:
        """Set the output.

        :param value: new output.
        """
        self.value = value

    def update(self, x: float, dt_s: float) -> float:
        """Move towards ``x`` by at most the allowed rate and return the new output.

        :param x: input (target).
        :param dt_s: step, s.
        """
        low = self.value - self.fall_per_s * dt_s
        self.value = clamp(x, low, self.value + self.rise_per_s * dt_s)
        return self.value


class Ramp:
    """Linear ramp from a start value to an end value over a fixed duration.

    Time is an integer count of ms from the ramp's start, as the TCU's tick.

    :param duration_ms: ramp length, >= 0 (0: a step).
    :raises ValueError: if the duration is negative.
    """

    __slots__ = ("duration_ms", "end", "start", "start_ms")

    def __init__(self, duration_ms: int) -> None:
        if duration_ms < 0:
            raise ValueError(f"ramp duration must be >= 0, got {duration_ms}")
        self.duration_ms = duration_ms
        self.start = 0.0
        self.end = 0.0
        self.start_ms = 0

    def reset(self, start: float, end: float, now_ms: int) -> None:
        """Start a new ramp.

        :param start: value at ``now_ms``.
        :param end: value after the duration.
        :param now_ms: start time, ms.
        """
        self.start, self.end, self.start_ms = start, end, now_ms

    def update(self, now_ms: int) -> float:
        """Ramp value at a time (held at the ends).

        :param now_ms: time, ms.
        """
        elapsed = now_ms - self.start_ms
        if self.duration_ms == 0 or elapsed >= self.duration_ms:
            return self.end
        if elapsed <= 0:
            return self.start
        return self.start + (self.end - self.start) * elapsed / self.duration_ms

    def done(self, now_ms: int) -> bool:
        """Whether the ramp has reached its end value.

        :param now_ms: time, ms.
        """
        return now_ms - self.start_ms >= self.duration_ms


class Pid:
    """PID controller with output limits, anti-windup and a filtered derivative.

    ``u = kp e + ki integral(e) + kd d/dt(filtered)`` where the derivative acts on the
    measurement, not on the error (no kick on reference steps), through a first-order
    filter of time constant ``derivative_filter_s``. Anti-windup by conditional
    integration (clamping): the integrator does not move further in the direction that
    would push a saturated output deeper into saturation, and it is kept within the
    output limits. An optional feed-forward adds to the output before the limits.

    :param kp: proportional gain.
    :param ki: integral gain, per s.
    :param kd: derivative gain, s.
    :param derivative_filter_s: derivative filter time constant, > 0.
    :param output_min: lower output limit.
    :param output_max: upper output limit.
    :raises ValueError: on a non-positive filter time constant or crossed limits.
    """

    __slots__ = (
        "_d_filter",
        "_last_measurement",
        "integral",
        "kd",
        "ki",
        "kp",
        "output",
        "output_max",
        "output_min",
        "saturated",
    )

    def __init__(
        self,
        kp: float,
        ki: float,
        kd: float,
        derivative_filter_s: float,
        output_min: float,
        output_max: float,
    ) -> None:
        if output_min > output_max:
            raise ValueError(f"output limits crossed: {output_min} > {output_max}")
        self.kp, self.ki, self.kd = kp, ki, kd
        self.output_min, self.output_max = output_min, output_max
        self._d_filter = FirstOrderFilter(derivative_filter_s)
        self._last_measurement: float | None = None
        self.integral = 0.0
        self.output = 0.0
        self.saturated = False

    def reset(self, integral: float = 0.0) -> None:
        """Clear the state; the integrator starts at ``integral`` (bumpless transfer).

        :param integral: initial integrator output.
        """
        self.integral = integral
        self._d_filter.reset(0.0)
        self._last_measurement = None
        self.output = integral
        self.saturated = False

    def set_limits(self, output_min: float, output_max: float) -> None:
        """Change the output limits (e.g. torque limits that depend on speed).

        :param output_min: lower limit.
        :param output_max: upper limit.
        :raises ValueError: if the limits are crossed.
        """
        if output_min > output_max:
            raise ValueError(f"output limits crossed: {output_min} > {output_max}")
        self.output_min, self.output_max = output_min, output_max

    def update(
        self, reference: float, measurement: float, dt_s: float, feed_forward: float = 0.0
    ) -> float:
        """One controller step.

        :param reference: set point.
        :param measurement: measured value.
        :param dt_s: step, s, > 0.
        :param feed_forward: added to the output before the limits.
        :returns: the limited output.
        """
        error = reference - measurement
        if self._last_measurement is None:
            rate = 0.0
        else:
            rate = (measurement - self._last_measurement) / dt_s
        self._last_measurement = measurement
        derivative = -self.kd * self._d_filter.update(rate, dt_s)
        proportional = self.kp * error
        candidate = self.integral + self.ki * error * dt_s
        unlimited = proportional + candidate + derivative + feed_forward
        pushing_up = unlimited > self.output_max and error > 0.0
        pushing_down = unlimited < self.output_min and error < 0.0
        if not (pushing_up or pushing_down):
            self.integral = clamp(candidate, self.output_min, self.output_max)
        unlimited = proportional + self.integral + derivative + feed_forward
        self.output = clamp(unlimited, self.output_min, self.output_max)
        self.saturated = self.output != unlimited
        return self.output
