"""Torque supervisor: split per drive mode, limits, clutch capacity, engine connection."""

from __future__ import annotations

import dataclasses

import pytest

from dbc.enums import ClutchMode, ClutchState, DriveMode, EngineOverrideMode, RunState
from tcu.params import TcuParams
from tcu.signals import ActuatorCommands, TcuInputs
from tcu.supervisor import (
    ConnectStage,
    EngineConnect,
    Supervisor,
    TorqueLimits,
    lock_capacity_nm,
    split_demand,
    torque_limits,
)

P = TcuParams()
LIMITS = TorqueLimits(engine_max_nm=2300.0, em_max_nm=600.0, em_min_nm=-600.0)


def driving(**changes: object) -> TcuInputs:
    """4th gear at 45 km/h, engine running and connected, everything valid."""
    base = TcuInputs(
        engine_speed_rpm=1800.0, engine_torque_nm=600.0,
        em_speed_rpm=1800.0, clutch_capacity_nm=800.0, clutch_state=ClutchState.LOCKED,
        input_shaft_speed_rpm=1800.0, output_shaft_speed_rpm=644.0, sleeve_position_mm=8.0,
        gear_code=4, battery_soc_pct=60.0, battery_charge_limit_w=120e3,
        battery_discharge_limit_w=150e3, requested_gear=4, drive_mode_request=DriveMode.HYBRID,
        driver_torque_demand_nm=800.0, run_state=RunState.RUN, engine_valid=True, em_valid=True,
        clutch_valid=True, actuator_valid=True, gearbox_valid=True, bench_valid=True,
    )
    return dataclasses.replace(base, **changes)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("demand", "mode", "soc", "expected"),
    [
        (800.0, DriveMode.EV, 60.0, (0.0, 600.0)),  # EM limit
        (-900.0, DriveMode.EV, 60.0, (0.0, -600.0)),
        (800.0, DriveMode.ENGINE, 60.0, (800.0, 0.0)),
        (-300.0, DriveMode.ENGINE, 60.0, (0.0, 0.0)),  # engine braking is its drag
        (3000.0, DriveMode.ENGINE, 60.0, (2300.0, 0.0)),
        (1000.0, DriveMode.HYBRID, 60.0, (800.0, 200.0)),  # 20 % assist
        (3000.0, DriveMode.HYBRID, 60.0, (2300.0, 600.0)),  # EM tops up to its limit
        (1000.0, DriveMode.HYBRID, 28.0, (1000.0, 0.0)),  # no assist below 30 % SOC
        (1000.0, DriveMode.HYBRID, 20.0, (1150.0, -150.0)),  # charging below 25 %
        (-400.0, DriveMode.HYBRID, 60.0, (0.0, -400.0)),  # regeneration
    ],
)
def test_split(demand: float, mode: DriveMode, soc: float, expected: tuple[float, float]) -> None:
    engine, em = split_demand(demand, mode, LIMITS, soc, P)
    assert (engine, em) == pytest.approx(expected)


def test_em_limits_follow_speed_power_and_battery() -> None:
    # 1800 rpm: 120 kW / 188.5 rad/s = 637 Nm > 600 Nm peak
    limits = torque_limits(driving(), P)
    assert limits.em_max_nm == pytest.approx(600.0)
    # 3000 rpm: peak power 382 Nm
    limits = torque_limits(driving(em_speed_rpm=3000.0), P)
    assert limits.em_max_nm == pytest.approx(120e3 / (3000.0 * 3.14159265 / 30.0), rel=1e-6)
    # the battery can give only 20 kW: 20e3 * 0.93 / 188.5 rad/s
    limits = torque_limits(driving(battery_discharge_limit_w=20e3), P)
    assert limits.em_max_nm == pytest.approx(20e3 * 0.93 / (1800.0 * 3.14159265 / 30.0), rel=1e-6)
    assert limits.em_min_nm == pytest.approx(-600.0)
    # full battery: no charge power, no regeneration
    assert torque_limits(driving(battery_charge_limit_w=0.0), P).em_min_nm == 0.0
    # no EM feedback: no EM torque; engine off: no engine torque
    assert torque_limits(driving(em_valid=False), P).em_max_nm == 0.0
    assert torque_limits(driving(engine_speed_rpm=0.0), P).engine_max_nm == 0.0
    assert torque_limits(driving(), P).engine_max_nm == pytest.approx(1850.0)


def test_lock_capacity_margin_and_reserve() -> None:
    # static 1.3 * 1000 + 200 = 1500 Nm -> kinetic 1250 Nm
    assert lock_capacity_nm(1000.0, P) == pytest.approx(1250.0)
    assert lock_capacity_nm(-1000.0, P) == pytest.approx(1250.0)
    assert lock_capacity_nm(5000.0, P) == pytest.approx(P.plant.clutch.max_capacity_nm)


def test_supervisor_hybrid_commands_within_limits_and_rate() -> None:
    sup = Supervisor(P)
    sup.handover(driving(), ActuatorCommands(engine_torque_request_nm=640.0,
                                             em_torque_request_nm=160.0))
    assert sup.connected
    inputs = driving()
    for k in range(1000):  # the demand limiter reaches 800 Nm at 4000 Nm/s in 0.2 s
        split = sup.update(inputs, True, 0.001)
        commands = sup.commands(inputs, split, True, k, 0.001)
    assert split.drive_mode is DriveMode.HYBRID and split.engine_connected
    assert split.total_nm == pytest.approx(800.0)
    assert commands.engine_torque_request_nm == pytest.approx(640.0)
    assert commands.em_torque_request_nm == pytest.approx(160.0)
    assert commands.clutch_mode is ClutchMode.CAPACITY_CONTROL
    assert commands.clutch_capacity_request_nm == pytest.approx(lock_capacity_nm(640.0, P))


def test_demand_is_rate_limited_and_zero_when_the_bench_stops() -> None:
    sup = Supervisor(P)
    split = sup.update(driving(), True, 0.001)
    assert sup.demand_nm == pytest.approx(4.0)  # 4000 Nm/s for 1 ms
    for _ in range(300):
        sup.update(driving(), True, 0.001)
    assert sup.demand_nm == pytest.approx(800.0)
    for _ in range(300):
        split = sup.update(driving(run_state=RunState.STOP), True, 0.001)
    assert sup.demand_nm == 0.0 and split.total_nm == 0.0
    for _ in range(300):
        sup.update(driving(bench_valid=False), True, 0.001)
    assert sup.demand_nm == 0.0


def test_engine_is_disconnected_below_its_connect_speed_with_hysteresis() -> None:
    sup = Supervisor(P)
    assert sup.update(driving(input_shaft_speed_rpm=690.0), True, 0.001).drive_mode is DriveMode.EV
    assert sup.update(driving(input_shaft_speed_rpm=710.0), True, 0.001).engine_connected
    assert sup.update(driving(input_shaft_speed_rpm=660.0), True, 0.001).engine_connected
    assert not sup.update(driving(input_shaft_speed_rpm=640.0), True, 0.001).engine_connected


def test_idle_without_gear_or_feedback_commands_nothing() -> None:
    sup = Supervisor(P)
    split = sup.update(driving(), True, 0.001)
    for inputs, gear in ((driving(), False), (driving(clutch_valid=False), True)):
        c = sup.commands(inputs, split, gear, 0, 0.001)
        assert c.engine_torque_request_nm == 0.0 and c.em_torque_request_nm == 0.0
        assert c.clutch_mode is ClutchMode.OPEN and not c.shift_motor_enable


def test_engine_start_through_the_clutch_stages() -> None:
    """EV to hybrid: crank with the clutch (EM compensating), fire, lock."""
    start = EngineConnect(P, speed_control=True)
    off = driving(engine_speed_rpm=0.0, engine_torque_nm=0.0, clutch_capacity_nm=0.0,
                  clutch_state=ClutchState.OPEN, input_shaft_speed_rpm=1300.0)
    start.reset(off, 0)
    assert start.stage is ConnectStage.CRANK
    c = start.update(off, 400.0, 20)
    assert c.clutch_capacity_nm == pytest.approx(P.supervisor.start_clutch_capacity_nm / 2)
    assert c.engine_torque_nm == 0.0  # not fired yet
    cranking = dataclasses.replace(off, engine_speed_rpm=200.0, clutch_capacity_nm=450.0,
                                   clutch_state=ClutchState.SLIPPING)
    c = start.update(cranking, 400.0, 60)
    assert c.em_compensation_nm == pytest.approx(450.0)  # the clutch drags the input shaft
    fired = dataclasses.replace(cranking, engine_speed_rpm=900.0)
    c = start.update(fired, 400.0, 200)
    assert c.engine_torque_nm == P.supervisor.start_engine_torque_nm
    synced = dataclasses.replace(fired, engine_speed_rpm=1290.0)
    c = start.update(synced, 400.0, 300)
    assert start.stage is ConnectStage.LOCK
    locked = dataclasses.replace(synced, engine_speed_rpm=1300.0, clutch_state=ClutchState.LOCKED,
                                 clutch_capacity_nm=460.0)
    c = start.update(locked, 400.0, 400)
    assert start.done and c.em_compensation_nm == 0.0


def test_running_engine_is_speed_matched_before_locking() -> None:
    start = EngineConnect(P, speed_control=True)
    idling = driving(engine_speed_rpm=600.0, clutch_capacity_nm=0.0, clutch_state=ClutchState.OPEN)
    start.reset(idling, 0)
    c = start.update(idling, 800.0, 1)
    assert start.stage is ConnectStage.SYNC
    assert c.engine_override_mode is EngineOverrideMode.SPEED_CONTROL
    assert c.engine_speed_rpm == pytest.approx(1800.0) and c.clutch_capacity_nm == 0.0
    start.update(dataclasses.replace(idling, engine_speed_rpm=1780.0), 800.0, 200)
    assert start.stage is ConnectStage.LOCK


def test_engine_start_gives_up_after_its_time_out() -> None:
    start = EngineConnect(P)
    off = driving(engine_speed_rpm=0.0, clutch_state=ClutchState.SLIPPING)
    start.reset(off, 0)
    c = start.update(off, 400.0, P.supervisor.start_timeout_ms)
    assert c.stage is ConnectStage.FAILED and c.clutch_capacity_nm == 0.0
