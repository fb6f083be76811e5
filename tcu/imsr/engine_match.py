"""Engine speed matched before the clutch closes (DESIGN.md section 6, issue 15 item 3).

While the clutch is open during an ``imsr`` shift with the engine running and needed
after it (from the moment the unload has opened the clutch, through pickup, speed
synchronization and engage, until the recovery closes the clutch), the TCU commands the
engine by TSC1 speed control (override mode ``SPEED_CONTROL``, the ECU's own speed
governor) with the requested speed

    n_req = i_target (n_out + n_out' t_close)                              (closed form)

the input-shaft speed in the target gear predicted to the moment the clutch will
close: ``n_out`` the output-shaft speed, ``n_out'`` its rate (least-squares slope over
the last ``slope_window_ms``), ``t_close`` the expected time until the clutch closes
(the rest of the present phase plus the expected durations of the phases still to
come, :class:`tcu.imsr_params.EngineMatchCalibration`). In recovery, in gear, the
prediction is of the input shaft itself: ``n_in + n_in' t_close``. So the recovery
finds the engine at the input speed and locks the clutch near zero slip: the friction
work of pulling the engine onto the input speed through the clutch (1/2 J_e dw^2 and
more) is not spent. Neither baseline does this (decided, DESIGN.md section 6).

Control code: no I/O, time from the inputs.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import replace

from dbc.enums import EngineOverrideMode, Phase
from tcu.blocks import clamp
from tcu.imsr_params import EngineMatchCalibration
from tcu.params import TcuParams
from tcu.signals import ActuatorCommands, PhaseInputs, engine_running
from tcu.strategies.base import PhaseController


def predicted_speed_rpm(speed_rpm: float, rate_rpm_s: float, horizon_s: float) -> float:
    """A speed predicted ``horizon_s`` ahead at a constant rate: ``n + n' t``, rpm.

    :param speed_rpm: speed now, rpm.
    :param rate_rpm_s: its rate, rpm/s.
    :param horizon_s: time ahead, s (>= 0).
    """
    return speed_rpm + rate_rpm_s * max(horizon_s, 0.0)


def speed_request_rpm(
    ratio: float, output_rpm: float, output_rate_rpm_s: float, horizon_s: float,
    low_rpm: float, high_rpm: float,
) -> float:
    """TSC1 speed request: the target gear's input speed ``i (n_out + n_out' t)`` at the
    clutch's closing, within ``[low_rpm, high_rpm]`` (the governor's useful range).

    :param ratio: target gear ratio.
    :param output_rpm: output-shaft speed now, rpm.
    :param output_rate_rpm_s: its rate, rpm/s.
    :param horizon_s: expected time until the clutch closes, s.
    :param low_rpm: lowest request (idle), rpm.
    :param high_rpm: highest request (rated speed), rpm.
    """
    return clamp(ratio * predicted_speed_rpm(output_rpm, output_rate_rpm_s, horizon_s),
                 low_rpm, high_rpm)


def time_to_close_s(phase: Phase, time_in_phase_ms: int, cal: EngineMatchCalibration) -> float:
    """Expected time until the recovery closes the clutch, s: the rest of the present
    phase (its expected duration less the time spent, at least 0) plus the expected
    durations of the phases after it.

    :param phase: present phase (UNLOAD .. RECOVERY; others: 0).
    :param time_in_phase_ms: time spent in it, ms.
    :param cal: expected durations.
    """
    order = (Phase.TORQUE_UNLOAD, Phase.PICKUP, Phase.SPEED_SYNC, Phase.ENGAGE,
             Phase.TORQUE_RECOVERY)
    expected = (0, cal.pickup_ms, cal.sync_ms, cal.engage_ms, cal.close_ms)
    if phase not in order:
        return 0.0
    k = order.index(phase)
    rest = max(expected[k] - time_in_phase_ms, 0) if k else 0
    return 1e-3 * (rest + sum(expected[k + 1:]))


def least_squares_slope(samples: deque[tuple[int, float]]) -> float:
    """Slope of ``(t_ms, value)`` samples by least squares, value per second (0 for
    fewer than two distinct times).

    :param samples: time (ms) and value pairs.
    """
    n = len(samples)
    if n < 2:
        return 0.0
    t_mean = sum(t for t, _ in samples) / n
    v_mean = sum(v for _, v in samples) / n
    sxx = sum((t - t_mean) ** 2 for t, _ in samples)
    if sxx <= 0.0:
        return 0.0
    sxv = sum((t - t_mean) * (v - v_mean) for t, v in samples)
    return 1e3 * sxv / sxx


class EngineSpeedMatch:
    """The engine command of the phases in which the engine is disconnected (shared by
    the ``imsr`` phase controllers of one strategy).

    :param params: TCU parameters.
    :param cal: calibration.
    """

    def __init__(self, params: TcuParams, cal: EngineMatchCalibration) -> None:
        self.params, self.cal = params, cal
        self._output: deque[tuple[int, float]] = deque()
        self._input: deque[tuple[int, float]] = deque()
        #: Last speed request sent, rpm (0: none this shift).
        self.request_rpm = 0.0

    def active(self, inputs: PhaseInputs) -> bool:
        """Whether the engine is to be matched: it runs, the drive mode after the shift
        connects it, and the shift goes to a gear.

        :param inputs: phase inputs.
        """
        return (
            self.cal.enabled
            and inputs.context.target_gear != 0
            and inputs.targets.engine_connected
            and engine_running(inputs.tcu, self.params)
        )

    def _remember(self, window: deque[tuple[int, float]], now_ms: int, value: float) -> float:
        if window and window[-1][0] == now_ms:
            window.pop()
        window.append((now_ms, value))
        while window and window[0][0] < now_ms - self.cal.slope_window_ms:
            window.popleft()
        return least_squares_slope(window)

    def request(self, inputs: PhaseInputs, phase: Phase) -> float:
        """The speed request of this tick, rpm.

        :param inputs: phase inputs.
        :param phase: the phase running.
        """
        tcu, e, g = inputs.tcu, self.params.plant.engine, self.params.plant.gearbox
        horizon = time_to_close_s(phase, inputs.time_in_phase_ms, self.cal)
        low, high = e.idle_speed_rpm, e.rated_speed_rpm
        # the output shaft's largest plausible rate, rpm/s (the vehicle's, not the shuffle)
        top = self.cal.max_acceleration_m_s2 / g.wheel_radius_m * g.final_drive_ratio * (
            30.0 / math.pi)
        ratio = g.ratio(inputs.context.target_gear)
        if phase is Phase.TORQUE_RECOVERY:
            rate = clamp(self._remember(self._input, inputs.now_ms,
                                        tcu.input_shaft_speed_rpm), -ratio * top, ratio * top)
            value = clamp(predicted_speed_rpm(tcu.input_shaft_speed_rpm, rate, horizon),
                          low, high)
        else:
            rate = clamp(self._remember(self._output, inputs.now_ms,
                                        tcu.output_shaft_speed_rpm), -top, top)
            value = speed_request_rpm(ratio, tcu.output_shaft_speed_rpm, rate, horizon,
                                      low, high)
        self.request_rpm = value
        return value

    def apply(self, inputs: PhaseInputs, phase: Phase, commands: ActuatorCommands
              ) -> ActuatorCommands:
        """``commands`` with the engine in speed control at the request, if matching
        applies; else unchanged.

        :param inputs: phase inputs.
        :param phase: the phase running.
        :param commands: the phase controller's commands.
        """
        if not self.active(inputs):
            return commands
        return _with_speed(commands, self.request(inputs, phase))

    def reset(self) -> None:
        """A new phase: forget the rate windows (a speed of another regime)."""
        self._output.clear()
        self._input.clear()


def _with_speed(commands: ActuatorCommands, speed_rpm: float) -> ActuatorCommands:
    return replace(commands, engine_override_mode=EngineOverrideMode.SPEED_CONTROL,
                   engine_speed_request_rpm=speed_rpm, engine_torque_request_nm=0.0)


class MatchedPhase(PhaseController):
    """A phase controller of the disconnected phases (pickup, synchronization, engage)
    with the engine speed matched on top of its commands.

    :param inner: the phase's controller.
    :param match: the shared :class:`EngineSpeedMatch`.
    :param phase: which phase it runs.
    """

    def __init__(self, inner: PhaseController, match: EngineSpeedMatch, phase: Phase) -> None:
        self.inner, self.match, self.phase = inner, match, phase

    def reset(self, inputs: PhaseInputs) -> None:
        self.inner.reset(inputs)
        self.match.reset()

    def update(self, inputs: PhaseInputs) -> ActuatorCommands:
        return self.match.apply(inputs, self.phase, self.inner.update(inputs))
