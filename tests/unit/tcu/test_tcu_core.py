"""TcuCore with scripted feedback (no plant): glue, status, refusals, aborts, safe state."""

from __future__ import annotations

import dataclasses

import pytest

from dbc.enums import (
    ClutchMode,
    ClutchState,
    DriveMode,
    EngagedGear,
    FailReason,
    Phase,
    RunState,
    StrategyId,
)
from tcu.core import MAX_CONSECUTIVE_ABORTS, TcuCore, TcuOutputs
from tcu.params import TcuParams
from tcu.signals import TcuInputs
from tcu.strategies.registry import StrategyUnavailableError

P = TcuParams()
SQ = P.sequencer


def driving(**changes: object) -> TcuInputs:
    """Steady in 4th at 45 km/h, hybrid, 800 Nm demand, everything valid."""
    base = TcuInputs(
        engine_speed_rpm=1830.0, engine_torque_nm=640.0, em_speed_rpm=1830.0,
        em_torque_nm=160.0, clutch_capacity_nm=860.0, clutch_state=ClutchState.LOCKED,
        shift_motor_angle_rad=P.plant.sleeve.angle_rad(8.0), input_shaft_speed_rpm=1830.0,
        output_shaft_speed_rpm=654.0, sleeve_position_mm=8.0, gear_code=4, vehicle_speed_kmh=45.0,
        battery_soc_pct=60.0, battery_charge_limit_w=120e3, battery_discharge_limit_w=150e3,
        requested_gear=4, drive_mode_request=DriveMode.HYBRID, driver_torque_demand_nm=800.0,
        run_state=RunState.RUN, engine_valid=True, em_valid=True, clutch_valid=True,
        actuator_valid=True, gearbox_valid=True, bench_valid=True,
    )
    return dataclasses.replace(base, **changes)  # type: ignore[arg-type]


UNLOADED = {"engine_torque_nm": 0.0, "em_torque_nm": 0.0, "clutch_capacity_nm": 10.0,
            "clutch_state": ClutchState.OPEN}
NEUTRAL = {**UNLOADED, "gear_code": 0, "sleeve_position_mm": 0.2, "shift_motor_angle_rad": 0.25}
SYNCED = {**NEUTRAL, "input_shaft_speed_rpm": 654.0 * P.plant.gearbox.ratio(5)}
ENGAGED = {**SYNCED, "gear_code": 5, "sleeve_position_mm": -7.8,
           "shift_motor_angle_rad": P.plant.sleeve.angle_rad(-7.8)}
RECOVERED = {**ENGAGED, "engine_torque_nm": 640.0, "em_torque_nm": 160.0,
             "clutch_capacity_nm": 860.0, "clutch_state": ClutchState.LOCKED}


class Script:
    """A core fed tick by tick."""

    def __init__(self, strategy: str = "pid") -> None:
        self.core = TcuCore(P, strategy)
        self.now = 0
        self.out = TcuOutputs()

    def run(self, ticks: int, **changes: object) -> TcuOutputs:
        for _ in range(ticks):
            self.out = self.core.update(driving(**changes), self.now)
            self.now += 1
        return self.out

    def run_until(self, phase: Phase, ticks: int, **changes: object) -> TcuOutputs:
        for _ in range(ticks):
            if self.run(1, **changes).phase is phase:
                break
        return self.out


def test_strategies_and_construction() -> None:
    assert TcuCore(P, "none").strategy.id is StrategyId.NONE
    assert TcuCore().strategy.id is StrategyId.PID
    assert TcuCore(P, "imsr").strategy.id is StrategyId.IMSR
    with pytest.raises(StrategyUnavailableError):
        TcuCore(P, "fuzzy")


def test_start_up_without_any_message_is_safe() -> None:
    core = TcuCore(P, "pid")
    out = core.update(TcuInputs(), 0)
    assert out.phase is Phase.IDLE and not out.shift_in_process
    assert out.faults.feedback_timeout and out.faults.bench_timeout
    assert out.commands.engine_torque_request_nm == 0.0 and out.commands.em_torque_request_nm == 0.0
    assert out.commands.clutch_mode is ClutchMode.OPEN and not out.commands.shift_motor_enable


def test_steady_driving_status() -> None:
    s = Script()
    out = s.run(500)
    assert out.phase is Phase.IDLE and out.fail_reason is FailReason.NONE
    assert not out.faults.admission_refused and not any(dataclasses.astuple(out.faults))
    assert out.drive_mode is DriveMode.HYBRID and out.driveline_engaged
    assert out.current_gear == out.selected_gear == 4 and out.shift_rail == 2
    assert out.actual_ratio == pytest.approx(1830.0 / 654.0)
    c = out.commands
    assert c.engine_torque_request_nm + c.em_torque_request_nm == pytest.approx(800.0)
    assert out.clutch_slip_pct == 0.0


def test_refused_request_is_reported_and_nothing_moves() -> None:
    s = Script()
    s.run(10)
    out = s.run(5, requested_gear=2)  # 4->2 at 45 km/h: 3.9 times 654 rpm
    assert out.phase is Phase.IDLE and out.fail_reason is FailReason.OVERSPEED_RISK
    assert out.faults.admission_refused
    assert out.selected_gear == 4 and out.shift_number == 0
    out = s.run(5, requested_gear=5, shift_inhibit=True)
    assert out.fail_reason is FailReason.SHIFT_INHIBITED and out.phase is Phase.IDLE
    out = s.run(5, requested_gear=4)
    assert out.fail_reason is FailReason.NONE and not out.faults.admission_refused


def test_a_scripted_shift_through_all_phases_with_marks_and_rail_selection() -> None:
    s = Script("pid")
    s.run(300)  # the demand limiter reaches the 800 Nm (4000 Nm/s)
    out = s.run(1, requested_gear=5)
    t0 = s.now - 1
    assert out.phase is Phase.TORQUE_UNLOAD and out.phase_changed and out.shift_in_process
    assert out.shift_number == 1 and out.source_gear == 4 and out.target_gear == 5
    assert out.selected_gear == 5 and out.marks.t0_ms == t0
    out = s.run(3, requested_gear=5, **UNLOADED)
    assert out.phase is Phase.PICKUP and out.marks.t1_ms == t0 + 1
    assert out.shift_rail == 2 and out.commands.shift_motor_enable
    out = s.run(1, requested_gear=5, **NEUTRAL)
    assert out.phase is Phase.SPEED_SYNC and out.shift_rail == 3
    # the finger moves to rail 3 (in transit), the speeds are already synchronized
    out = s.run(20, requested_gear=5, **{**SYNCED, "gear_code": EngagedGear.IN_TRANSIT})
    assert out.phase is Phase.SPEED_SYNC
    out = s.run(5, requested_gear=5, **SYNCED)
    assert out.phase is Phase.SPEED_SYNC  # select time (30 ms) not over yet
    out = s.run(10, requested_gear=5, **SYNCED)
    assert out.phase is Phase.ENGAGE
    assert out.marks.t3_ms is not None
    assert out.marks.t3_ms - out.marks.t2_ms >= P.plant.sleeve.select_time_ms  # type: ignore[operator]
    out = s.run(1, requested_gear=5, **ENGAGED)
    assert out.phase is Phase.TORQUE_RECOVERY
    out = s.run(2, requested_gear=5, **RECOVERED)
    assert out.phase is Phase.IDLE and not out.shift_in_process
    record = s.core.shift_log[-1]
    assert record.completed and record.reason is FailReason.NONE
    assert record.strategy is StrategyId.PID
    m = record.marks
    assert m.t0_ms < m.t1_ms < m.t2_ms < m.t3_ms < m.t3e_ms < m.t4_ms  # type: ignore[operator]
    assert out.marks == m and out.current_gear == 5


def test_a_second_request_during_a_shift_is_refused_but_the_shift_goes_on() -> None:
    s = Script()
    s.run(10)
    s.run(1, requested_gear=5)
    out = s.run(3, requested_gear=6, **UNLOADED)
    assert out.phase is Phase.PICKUP and out.target_gear == 5
    assert out.fail_reason is FailReason.SHIFT_IN_PROGRESS


def test_feedback_loss_mid_shift_goes_to_the_safe_state_and_resumes() -> None:
    s = Script()
    s.run(10)
    s.run(1, requested_gear=5)
    s.run(3, requested_gear=5, **UNLOADED)
    out = s.run(1, requested_gear=5, **UNLOADED, gearbox_valid=False)
    assert out.phase is Phase.SAFE_STATE and out.phase_changed
    assert out.fail_reason is FailReason.FEEDBACK_LOST
    assert out.faults.safe_state and out.faults.feedback_timeout and out.faults.shift_aborted
    assert out.commands.engine_torque_request_nm == 0.0 and out.commands.em_torque_request_nm == 0.0
    assert out.commands.clutch_mode is ClutchMode.OPEN
    # the sleeve is still in gear at 8 mm: held, never pushed
    assert not out.commands.shift_motor_enable
    record = s.core.shift_log[-1]
    assert not record.completed and record.reason is FailReason.FEEDBACK_LOST
    # half way out: returned towards neutral (positive side: negative voltage)
    out = s.run(5, requested_gear=5, **{**UNLOADED, "gear_code": 4, "sleeve_position_mm": 4.0,
                                        "shift_motor_angle_rad": P.plant.sleeve.angle_rad(4.0)})
    assert out.commands.shift_motor_enable and out.commands.shift_motor_voltage_v < 0.0
    # back in neutral, feedback valid: resumes after resume_after_ms, then shifts again
    out = s.run(SQ.resume_after_ms - 10, requested_gear=5, **NEUTRAL)
    assert out.phase is Phase.SAFE_STATE and out.fail_reason is FailReason.FEEDBACK_LOST
    out = s.run(15, requested_gear=5, **NEUTRAL)
    assert out.phase in (Phase.TORQUE_UNLOAD, Phase.PICKUP, Phase.SPEED_SYNC)
    assert out.shift_number == 2 and out.source_gear == 0
    assert out.fail_reason is FailReason.NONE and not out.faults.shift_aborted


def test_phase_timeout_aborts_and_repeated_aborts_lock_the_request_out() -> None:
    s = Script()
    s.run(10, requested_gear=0, **NEUTRAL)
    for attempt in range(MAX_CONSECUTIVE_ABORTS):
        out = s.run(1, requested_gear=5, **NEUTRAL)  # from neutral
        assert out.phase is Phase.TORQUE_UNLOAD and out.shift_number == attempt + 1
        # the speeds never synchronize: SPEED_SYNC times out
        out = s.run_until(Phase.SAFE_STATE, SQ.sync_timeout_ms + 5, requested_gear=5, **NEUTRAL)
        assert out.phase is Phase.SAFE_STATE, attempt
        assert out.fail_reason is FailReason.PHASE_TIMEOUT and out.faults.shift_aborted
        assert s.core.shift_log[-1].marks.t2_ms is not None  # it got to SPEED_SYNC
        # the safe state holds resume_after_ms even with valid feedback
        out = s.run(SQ.resume_after_ms - 1, requested_gear=5, **NEUTRAL)
        assert out.phase is Phase.SAFE_STATE
        out = s.run(1, requested_gear=5, **NEUTRAL)
        assert out.phase is Phase.IDLE
    out = s.run(50, requested_gear=5, **NEUTRAL)
    assert out.phase is Phase.IDLE and out.fail_reason is FailReason.PHASE_TIMEOUT
    assert len(s.core.shift_log) == MAX_CONSECUTIVE_ABORTS
    # a new request (another gear) lifts the lock-out
    out = s.run(1, requested_gear=6, **NEUTRAL)
    assert out.shift_number == MAX_CONSECUTIVE_ABORTS + 1


def test_disengage_request_shifts_to_neutral() -> None:
    s = Script()
    s.run(10)
    out = s.run(1, disengage_request=True)
    assert out.phase is Phase.TORQUE_UNLOAD and out.target_gear == 0
    s.run(3, disengage_request=True, **UNLOADED)
    out = s.run(1, disengage_request=True, **NEUTRAL)
    assert out.phase is Phase.IDLE
    record = s.core.shift_log[-1]
    assert record.completed and record.target_gear == 0 and record.marks.t2_ms is not None


def test_bench_loss_stops_new_shifts_and_node_faults_pass_through() -> None:
    s = Script()
    s.run(10)
    out = s.run(5, requested_gear=5, bench_valid=False, e2e_error=True, foreign_source=True,
                deadline_miss=True)
    assert out.phase is Phase.IDLE and out.faults.bench_timeout
    assert out.faults.e2e_error and out.faults.foreign_source and out.faults.deadline_miss
    assert not out.faults.admission_refused


def test_reset_clears_the_log() -> None:
    s = Script()
    s.run(10)
    s.run(1, disengage_request=True)
    s.run(3, disengage_request=True, **UNLOADED)
    s.run(1, disengage_request=True, **NEUTRAL)
    assert s.core.shift_log
    s.core.reset()
    assert s.core.shift_log == () and s.core.phase is Phase.IDLE
