"""The per-phase strategy interface and the none/pid phase controllers in isolation."""

from __future__ import annotations

import dataclasses

import pytest

from dbc.enums import ClutchMode, ClutchState, DriveMode, Phase, StrategyId
from tcu.params import RAD_S_PER_RPM, TcuParams
from tcu.ramps import TorqueRecoveryRamps, TorqueUnloadRamps
from tcu.sequencer import SHIFT_PHASES
from tcu.signals import ActuatorCommands, PhaseInputs, ShiftContext, TcuInputs, TorqueSplit
from tcu.strategies.base import PhaseController
from tcu.strategies.none import EngageProfile, PickupProfile, SyncPulse
from tcu.strategies.pid import PositionPid, SpeedPid
from tcu.strategies.registry import (
    STRATEGIES,
    STRATEGY_NAMES,
    StrategyUnavailableError,
    make_strategy,
)

P = TcuParams()
SLEEVE = P.plant.sleeve


def tcu(**changes: object) -> TcuInputs:
    base = TcuInputs(
        engine_speed_rpm=1800.0, engine_torque_nm=640.0, em_speed_rpm=1800.0,
        em_torque_nm=160.0, clutch_capacity_nm=860.0, clutch_state=ClutchState.LOCKED,
        shift_motor_angle_rad=SLEEVE.angle_rad(8.0), input_shaft_speed_rpm=1800.0,
        output_shaft_speed_rpm=644.0, sleeve_position_mm=8.0, gear_code=4,
        battery_soc_pct=60.0, battery_charge_limit_w=120e3, battery_discharge_limit_w=150e3,
        drive_mode_request=DriveMode.HYBRID, engine_valid=True, em_valid=True, clutch_valid=True,
        actuator_valid=True, gearbox_valid=True, bench_valid=True,
    )
    return dataclasses.replace(base, **changes)  # type: ignore[arg-type]


TARGETS = TorqueSplit(engine_torque_nm=640.0, em_torque_nm=160.0, engine_connected=True,
                      clutch_lock_capacity_nm=860.0, drive_mode=DriveMode.HYBRID,
                      engine_needed=True)
PREVIOUS = ActuatorCommands(engine_torque_request_nm=640.0, em_torque_request_nm=160.0,
                            clutch_mode=ClutchMode.CAPACITY_CONTROL,
                            clutch_capacity_request_nm=860.0)


def phase_inputs(now_ms: int = 0, start_ms: int = 0, target: int = 5, **changes: object
                 ) -> PhaseInputs:
    return PhaseInputs(
        tcu=tcu(**changes), context=ShiftContext(1, 4, target, 0, True), targets=TARGETS,
        previous=PREVIOUS, phase_start_ms=start_ms, now_ms=now_ms, dt_s=1e-3,
    )


def test_registry_and_unavailable_strategies() -> None:
    assert STRATEGY_NAMES == tuple(STRATEGIES) == ("none", "pid", "imsr")
    with pytest.raises(StrategyUnavailableError, match="unknown strategy"):
        make_strategy("fuzzy", P)
    assert make_strategy("none", P).id is StrategyId.NONE
    assert make_strategy("pid", P).id is StrategyId.PID
    assert make_strategy("imsr", P).id is StrategyId.IMSR


def test_every_bus_strategy_id_is_registered_under_its_dbc_label() -> None:
    """One entry per TCU_STAT TcuStrategy value, named by its label; the builder makes
    a strategy of that id."""
    assert {r.id: name for name, r in STRATEGIES.items()} == {
        s: s.name.lower() for s in StrategyId
    }
    for registered in STRATEGIES.values():
        assert registered.build(P).id is registered.id


@pytest.mark.parametrize("name", STRATEGY_NAMES)
@pytest.mark.parametrize("phase", sorted(SHIFT_PHASES))
def test_every_phase_has_a_controller_behind_the_common_interface(name: str, phase: Phase) -> None:
    controller = make_strategy(name, P).controller(phase)
    assert isinstance(controller, PhaseController)
    inputs = phase_inputs()
    controller.reset(inputs)
    for k in range(5):
        commands = controller.update(dataclasses.replace(inputs, now_ms=k))
        assert isinstance(commands, ActuatorCommands)
        assert abs(commands.shift_motor_voltage_v) <= P.plant.shift_motor.supply_voltage_v
        assert abs(commands.em_torque_request_nm) <= P.plant.electric_machine.peak_torque_nm


def test_idle_and_safe_state_are_not_strategy_phases() -> None:
    strategy = make_strategy("none", P)
    for phase in (Phase.IDLE, Phase.SAFE_STATE):
        with pytest.raises(KeyError):
            strategy.controller(phase)


def test_unload_ramps_torque_to_zero_and_opens_the_clutch_behind_it() -> None:
    unload = TorqueUnloadRamps(P)
    unload.reset(phase_inputs())
    half = unload.update(phase_inputs(now_ms=25))
    assert half.engine_torque_request_nm == pytest.approx(320.0)
    assert half.em_torque_request_nm == pytest.approx(80.0)
    # the clutch trails the engine ramp by 20 ms: 1.1 * 640 * (1 - 5/50) + reserve 100
    assert half.clutch_capacity_request_nm == pytest.approx((1.1 * 576.0 + 100.0) / 1.2)
    end = unload.update(phase_inputs(now_ms=80))
    assert end.engine_torque_request_nm == 0.0 and end.em_torque_request_nm == 0.0
    assert end.clutch_mode is ClutchMode.OPEN and end.clutch_capacity_request_nm == 0.0


def test_unload_in_ev_keeps_the_clutch_open() -> None:
    unload = TorqueUnloadRamps(P)
    ev = dataclasses.replace(phase_inputs(), previous=ActuatorCommands(em_torque_request_nm=300.0))
    unload.reset(ev)
    assert unload.update(ev).clutch_mode is ClutchMode.OPEN


def test_pickup_profile_drives_to_neutral_and_cuts_off() -> None:
    pickup = PickupProfile(P)
    pickup.reset(phase_inputs())
    assert pickup.update(phase_inputs()).shift_motor_voltage_v == -P.pickup.breakaway_voltage_v
    out = phase_inputs(shift_motor_angle_rad=SLEEVE.angle_rad(P.pickup.out_of_mesh_mm - 0.01))
    assert pickup.update(out).shift_motor_voltage_v == -P.pickup.voltage_v
    near = phase_inputs(shift_motor_angle_rad=SLEEVE.angle_rad(P.pickup.cutoff_mm - 0.01))
    c = pickup.update(near)
    assert c.shift_motor_voltage_v == 0.0 and c.shift_motor_enable  # shorted bridge brakes
    # from an odd gear (negative side) it drives positive
    odd = phase_inputs(shift_motor_angle_rad=SLEEVE.angle_rad(-8.0))
    pickup.reset(odd)
    assert pickup.update(odd).shift_motor_voltage_v == P.pickup.breakaway_voltage_v


def test_sync_pulse_is_sized_by_the_nominal_inertia() -> None:
    sync = SyncPulse(P)
    start = phase_inputs(gear_code=0, sleeve_position_mm=0.0)
    sync.reset(start)
    step_rad_s = (P.plant.gearbox.ratio(5) * 644.0 - 1800.0) * RAD_S_PER_RPM
    duration_ms = round(P.plant.gearbox.input_inertia_kg_m2 * abs(step_rad_s)
                        / P.sync.pulse_torque_nm * 1e3)
    drag = P.plant.gearbox.input_drag_nm(1800.0)
    first = sync.update(start)
    assert first.em_torque_request_nm == pytest.approx(-P.sync.pulse_torque_nm + drag)
    after = sync.update(dataclasses.replace(start, now_ms=duration_ms))
    assert after.em_torque_request_nm == pytest.approx(drag)
    # still far off after the settle time: a correction pulse
    late = dataclasses.replace(start, now_ms=duration_ms + P.sync.settle_ms)
    assert sync.update(late).em_torque_request_nm < drag - 1.0


def test_engage_profile_direction_and_cutoff() -> None:
    engage = EngageProfile(P)
    neutral = phase_inputs(target=5, shift_motor_angle_rad=0.0, gear_code=0)
    engage.reset(neutral)
    c = engage.update(neutral)
    assert c.shift_motor_voltage_v == -P.engage.voltage_v  # 5th is on the negative side
    assert c.em_torque_request_nm > 0.0  # drag feed-forward until the teeth mesh
    deep = phase_inputs(target=5, shift_motor_angle_rad=SLEEVE.angle_rad(-7.5), gear_code=5)
    c = engage.update(deep)
    assert c.shift_motor_voltage_v == 0.0 and c.em_torque_request_nm == 0.0
    even = phase_inputs(target=6, shift_motor_angle_rad=0.0, gear_code=0)
    engage.reset(even)
    assert engage.update(even).shift_motor_voltage_v == P.engage.voltage_v


def test_position_pid_tracks_a_rate_limited_reference_within_the_supply() -> None:
    loop = PositionPid(P)
    loop.reset(10.0, 0.0)
    voltage = loop.voltage_v(10.0, 1e-3)
    assert loop.reference.value == pytest.approx(10.0 - P.pid.position_reference_rate_rad_s * 1e-3)
    assert -P.plant.shift_motor.supply_voltage_v <= voltage < 0.0
    for _ in range(100):
        voltage = loop.voltage_v(10.0, 1e-3)  # stuck: saturates, does not wind up
    assert voltage == -P.plant.shift_motor.supply_voltage_v
    assert abs(loop.pid.integral) <= P.plant.shift_motor.supply_voltage_v


def test_speed_pid_pushes_towards_the_target_speed_within_the_em_limits() -> None:
    loop = SpeedPid(P)
    loop.reset()
    down = loop.torque_nm(phase_inputs(gear_code=0))
    assert down == pytest.approx(-P.plant.electric_machine.peak_torque_nm)
    loop.reset()
    up = loop.torque_nm(phase_inputs(gear_code=0, target=3))
    assert 0.0 < up <= P.plant.electric_machine.peak_torque_nm
    loop.reset()
    weak_battery = loop.torque_nm(phase_inputs(gear_code=0, target=3,
                                               battery_discharge_limit_w=10e3))
    assert weak_battery == pytest.approx(10e3 * 0.93 / (1800.0 * RAD_S_PER_RPM))


def test_recovery_clutch_first_then_engine() -> None:
    rec = TorqueRecoveryRamps(P)
    engaged = phase_inputs(gear_code=5, clutch_capacity_nm=0.0, clutch_state=ClutchState.OPEN,
                           engine_torque_nm=0.0, em_torque_nm=0.0)
    engaged = dataclasses.replace(engaged, previous=ActuatorCommands())
    rec.reset(engaged)
    c = rec.update(dataclasses.replace(engaged, now_ms=60))
    assert c.clutch_capacity_request_nm == pytest.approx(860.0 * 60 / P.recovery.clutch_ramp_ms)
    assert c.em_torque_request_nm == pytest.approx(160.0 * 60 / P.recovery.em_ramp_ms)
    assert c.engine_torque_request_nm == 0.0  # clutch slipping, delay not over
    locked = dataclasses.replace(engaged, now_ms=70, tcu=dataclasses.replace(
        engaged.tcu, clutch_state=ClutchState.LOCKED))
    rec.update(locked)  # the engine ramp starts at the lock
    c = rec.update(dataclasses.replace(locked, now_ms=70 + P.recovery.engine_ramp_ms))
    assert c.engine_torque_request_nm == pytest.approx(640.0)


def test_recovery_ev_to_hybrid_starts_the_engine_with_em_compensation() -> None:
    rec = TorqueRecoveryRamps(P)
    off = phase_inputs(gear_code=5, engine_speed_rpm=0.0, engine_torque_nm=0.0,
                       clutch_capacity_nm=0.0, clutch_state=ClutchState.OPEN, em_torque_nm=0.0,
                       input_shaft_speed_rpm=1300.0)
    off = dataclasses.replace(off, previous=ActuatorCommands(), targets=dataclasses.replace(
        TARGETS, engine_torque_nm=240.0, em_torque_nm=60.0, clutch_lock_capacity_nm=430.0))
    rec.reset(off)
    cranking = dataclasses.replace(off, now_ms=100, tcu=dataclasses.replace(
        off.tcu, clutch_state=ClutchState.SLIPPING, clutch_capacity_nm=450.0,
        engine_speed_rpm=200.0))
    c = rec.update(cranking)
    assert c.clutch_capacity_request_nm == pytest.approx(P.supervisor.start_clutch_capacity_nm)
    # EM: the whole demand (300 Nm, the engine delivers nothing yet) plus the 450 Nm the
    # clutch takes, within the 600 Nm peak
    assert c.em_torque_request_nm == pytest.approx(600.0)
    assert c.engine_torque_request_nm == 0.0
