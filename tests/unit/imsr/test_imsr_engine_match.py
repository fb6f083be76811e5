"""The speed request of imsr's engine speed match (tcu.imsr.engine_match), closed form."""

from __future__ import annotations

import math
from collections import deque

import pytest

from dbc.enums import EngineOverrideMode, Phase
from tcu.imsr.engine_match import (
    EngineSpeedMatch,
    MatchedPhase,
    least_squares_slope,
    predicted_speed_rpm,
    speed_request_rpm,
    time_to_close_s,
)
from tcu.imsr_params import EngineMatchCalibration, ImsrParams
from tcu.params import TcuParams
from tcu.signals import ActuatorCommands, PhaseInputs, ShiftContext, TcuInputs, TorqueSplit
from tcu.strategies import imsr
from tcu.strategies.base import PhaseController

CAL = EngineMatchCalibration()


def test_prediction_is_speed_plus_rate_times_horizon() -> None:
    assert predicted_speed_rpm(300.0, -20.0, 0.15) == pytest.approx(297.0)
    assert predicted_speed_rpm(300.0, -20.0, -1.0) == 300.0  # no look back


def test_request_is_the_target_gears_input_speed_at_the_closing() -> None:
    # i (n_out + n_out' t): 4->5 at 540 rpm output, -10 rpm/s, 150 ms ahead
    ratio = 2.0
    assert speed_request_rpm(ratio, 540.0, -10.0, 0.15, 600.0, 1900.0) == pytest.approx(
        2.0 * (540.0 - 1.5))
    # within the governor's range: idle and rated speed
    assert speed_request_rpm(ratio, 100.0, 0.0, 0.1, 600.0, 1900.0) == 600.0
    assert speed_request_rpm(ratio, 1500.0, 0.0, 0.1, 600.0, 1900.0) == 1900.0


def test_time_to_close_adds_the_phases_still_to_come() -> None:
    p, s, e, c = CAL.pickup_ms, CAL.sync_ms, CAL.engage_ms, CAL.close_ms
    assert time_to_close_s(Phase.TORQUE_UNLOAD, 80, CAL) == pytest.approx(1e-3 * (p + s + e + c))
    assert time_to_close_s(Phase.PICKUP, 10, CAL) == pytest.approx(1e-3 * (p - 10 + s + e + c))
    # a phase that lasts longer than expected leaves only what follows it
    assert time_to_close_s(Phase.ENGAGE, e + 30, CAL) == pytest.approx(1e-3 * c)
    assert time_to_close_s(Phase.TORQUE_RECOVERY, 5, CAL) == pytest.approx(1e-3 * (c - 5))
    assert time_to_close_s(Phase.IDLE, 0, CAL) == 0.0


def test_least_squares_slope_of_a_line_and_of_a_constant() -> None:
    line = deque((t, 1000.0 - 0.25 * t) for t in range(0, 60, 10))  # -0.25 rpm/ms
    assert least_squares_slope(line) == pytest.approx(-250.0)
    assert least_squares_slope(deque([(0, 5.0), (10, 5.0)])) == 0.0
    assert least_squares_slope(deque([(0, 5.0)])) == 0.0
    # a symmetric oscillation about a line does not bias the slope
    wave = deque((t, 100.0 + 0.1 * t + (3.0 if t % 20 else -3.0)) for t in range(0, 41, 10))
    assert least_squares_slope(wave) == pytest.approx(100.0, abs=1e-9)


def _inputs(now_ms: int, out_rpm: float, phase_start_ms: int = 0, engine_rpm: float = 1500.0,
            connected: bool = True, target: int = 5) -> PhaseInputs:
    return PhaseInputs(
        tcu=TcuInputs(engine_speed_rpm=engine_rpm, engine_valid=True,
                      output_shaft_speed_rpm=out_rpm, input_shaft_speed_rpm=0.0),
        context=ShiftContext(number=1, source_gear=4, target_gear=target, t0_ms=0,
                             engine_running_at_start=True),
        targets=TorqueSplit(engine_torque_nm=900.0, em_torque_nm=200.0,
                            engine_connected=connected),
        previous=ActuatorCommands(), phase_start_ms=phase_start_ms, now_ms=now_ms, dt_s=1e-3,
    )


def test_request_follows_a_decelerating_output_shaft() -> None:
    params = TcuParams()
    match = EngineSpeedMatch(params, CAL)
    rate = -8.0  # rpm/s at the output shaft: 0.1 m/s^2, within the plausible bound
    value = 0.0
    for k in range(0, 61, 10):  # SPEED_SYNC from t = 0, output shaft every 10 ms
        value = match.request(_inputs(k, 540.0 + rate * k * 1e-3), Phase.SPEED_SYNC)
    horizon = time_to_close_s(Phase.SPEED_SYNC, 60, CAL)
    expected = params.plant.gearbox.ratio(5) * (540.0 + rate * 0.06 + rate * horizon)
    assert value == pytest.approx(expected, rel=1e-9)


def test_the_driveline_shuffle_is_not_taken_for_the_vehicle() -> None:
    params = TcuParams()
    g = params.plant.gearbox
    match = EngineSpeedMatch(params, CAL)
    for k in range(0, 61, 10):  # 500 rpm/s at the output shaft: a shuffle, 6 m/s^2
        value = match.request(_inputs(k, 540.0 - 0.5 * k), Phase.PICKUP)
    top = CAL.max_acceleration_m_s2 / g.wheel_radius_m * g.final_drive_ratio * 30.0 / math.pi
    horizon = time_to_close_s(Phase.PICKUP, 60, CAL)
    assert value == pytest.approx(g.ratio(5) * (540.0 - 30.0 - top * horizon), rel=1e-9)


class _Fixed(PhaseController):
    def reset(self, inputs: PhaseInputs) -> None:
        pass

    def update(self, inputs: PhaseInputs) -> ActuatorCommands:
        return ActuatorCommands(em_torque_request_nm=123.0, shift_motor_voltage_v=4.0)


def test_matched_phase_puts_the_engine_in_speed_control_only_when_it_applies() -> None:
    params = TcuParams()
    phase = MatchedPhase(_Fixed(), EngineSpeedMatch(params, CAL), Phase.SPEED_SYNC)
    phase.reset(_inputs(0, 540.0))
    c = phase.update(_inputs(0, 540.0))
    assert c.engine_override_mode is EngineOverrideMode.SPEED_CONTROL
    assert c.engine_speed_request_rpm == pytest.approx(params.plant.gearbox.ratio(5) * 540.0)
    assert (c.em_torque_request_nm, c.shift_motor_voltage_v) == (123.0, 4.0)
    # engine stopped, drive mode without it, or a shift to neutral: nothing to match
    for inputs in (_inputs(0, 540.0, engine_rpm=0.0), _inputs(0, 540.0, connected=False),
                   _inputs(0, 540.0, target=0)):
        assert phase.update(inputs) == _Fixed().update(inputs)


def test_the_strategy_matches_in_the_disconnected_phases_and_can_be_switched_off() -> None:
    s = imsr.build(TcuParams())
    for p in (Phase.PICKUP, Phase.SPEED_SYNC, Phase.ENGAGE):
        assert isinstance(s.controller(p), MatchedPhase)
    off = imsr.build(TcuParams(), ImsrParams(engine_match=EngineMatchCalibration(enabled=False)))
    c = off.controller(Phase.SPEED_SYNC)
    c.reset(_inputs(0, 540.0))
    assert c.update(_inputs(0, 540.0)).engine_override_mode is EngineOverrideMode.TORQUE_CONTROL
