"""Engine: full-load curve, drag, delay and lags, turbo, governors, limits."""

from __future__ import annotations

import math

import numpy as np

from dbc.enums import ClutchState, EmMode, EngineOverrideMode
from plant_node.config import PlantConfig
from plant_node.engine import Engine, drag_torque_nm, fuel_torque_limit_nm, full_load_torque_nm
from plant_node.params import EngineParams, PlantParams
from plant_node.plant import Plant, PlantCommands

RPM_PER_RAD_S = 30.0 / math.pi
DT = 1e-3


def rad_s(rpm: float) -> float:
    return rpm / RPM_PER_RAD_S


def test_full_load_curve_of_a_40_t_engine() -> None:
    p = EngineParams()
    for rpm in (1000.0, 1200.0, 1400.0):
        np.testing.assert_allclose(full_load_torque_nm(p, rad_s(rpm)), 2300.0)
    # Above high idle: no fuel, only the (negative) drag.
    assert fuel_torque_limit_nm(p, rad_s(2200.0)) == 0.0
    np.testing.assert_allclose(
        full_load_torque_nm(p, rad_s(2200.0)), drag_torque_nm(p, rad_s(2200.0))
    )
    # Governor droop between rated speed and high idle.
    assert 0.0 < fuel_torque_limit_nm(p, rad_s(2000.0)) < fuel_torque_limit_nm(p, rad_s(1900.0))


def test_drag_torque_opposes_rotation() -> None:
    p = EngineParams()
    np.testing.assert_allclose(drag_torque_nm(p, rad_s(1500.0)), -(60.0 + 0.08 * 1500.0), rtol=1e-6)
    assert drag_torque_nm(p, 0.0) == 0.0
    assert drag_torque_nm(p, -rad_s(100.0)) > 0.0


def _steady_engine(speed_rpm: float) -> tuple[Engine, float]:
    p = EngineParams()
    drag = drag_torque_nm(p, rad_s(speed_rpm))
    engine = Engine(p, running=True, fuel_torque_nm=-drag)  # zero brake torque
    for _ in range(100):
        engine.update(EngineOverrideMode.TORQUE_CONTROL, 0.0, 0.0, 0.0, True, rad_s(speed_rpm), DT)
    return engine, drag


def test_torque_follows_request_after_the_delay_with_first_order_lags() -> None:
    p = EngineParams()
    engine, drag = _steady_engine(1200.0)
    start = engine.fuel_torque_nm
    goal = 600.0 - drag  # fuel torque for 600 Nm of brake torque (within the boost-free range)
    delay = round(p.torque_delay_s / DT)
    up = []
    for _ in range(200):
        engine.update(EngineOverrideMode.TORQUE_CONTROL, 600.0, 0.0, 0.0, True, rad_s(1200.0), DT)
        up.append(engine.fuel_torque_nm)
    np.testing.assert_allclose(up[: delay], start, rtol=1e-9)
    for k in (delay + 10, delay + 60, delay + 150):
        elapsed = (k + 1 - delay) * DT
        expected = goal + (start - goal) * math.exp(-elapsed / p.torque_lag_up_s)
        np.testing.assert_allclose(up[k], expected, rtol=1e-6)
    # Falling back is faster than rising.
    down = []
    for _ in range(200):
        engine.update(EngineOverrideMode.TORQUE_CONTROL, 0.0, 0.0, 0.0, True, rad_s(1200.0), DT)
        down.append(engine.fuel_torque_nm)
    high = up[-1]
    rise_63 = next(k for k, f in enumerate(up) if f - start >= (1 - math.exp(-1)) * (goal - start))
    fall_63 = next(k for k, f in enumerate(down) if high - f >= (1 - math.exp(-1)) * (high - start))
    assert fall_63 < rise_63
    np.testing.assert_allclose((rise_63 - delay) * DT, p.torque_lag_up_s, atol=1.5e-3)
    np.testing.assert_allclose((fall_63 - delay) * DT, p.torque_lag_down_s, atol=1.5e-3)


def test_full_load_builds_up_with_the_turbo_lag() -> None:
    p = EngineParams()
    engine, _ = _steady_engine(1200.0)
    limit = fuel_torque_limit_nm(p, rad_s(1200.0))
    fuel = []
    for _ in range(1500):
        engine.update(EngineOverrideMode.TORQUE_CONTROL, 5000.0, 0.0, 0.0, True, rad_s(1200.0), DT)
        fuel.append(engine.fuel_torque_nm)
    delay = round(p.torque_delay_s / DT)
    # The unboosted half comes within the fuel lag; the rest with the boost lag: at one
    # boost time constant the limit is 0.5 + 0.5 (1 - 1/e) = 0.82 of full load.
    assert 0.5 < fuel[delay + 200] / limit < 0.75
    assert fuel[delay + round(p.boost_lag_s / DT)] / limit < 0.82
    np.testing.assert_allclose(fuel[-1], limit, rtol=0.02)




def test_idle_governor_holds_idle_speed() -> None:
    plant = Plant(PlantParams(), PlantConfig(gear=0, engine_on=True))
    for _ in range(3000):
        plant.advance(PlantCommands(), DT)  # clutch opens, no demand
    np.testing.assert_allclose(plant.measurements().engine_speed_rpm, 600.0, atol=5.0)


def test_overspeed_limit_the_free_engine_settles_below_high_idle() -> None:
    plant = Plant(PlantParams(), PlantConfig(gear=0, engine_on=True))
    peak = 0.0
    for _ in range(4000):
        plant.advance(PlantCommands(driver_demand_torque_nm=2300.0), DT)
        peak = max(peak, plant.measurements().engine_speed_rpm)
    high_idle = EngineParams().high_idle_speed_rpm
    assert 1900.0 < plant.measurements().engine_speed_rpm < high_idle
    assert peak < high_idle + 50.0  # overshoot of the fuel delay and lag


def test_speed_mode_governs_to_the_requested_speed() -> None:
    plant = Plant(PlantParams(), PlantConfig(gear=0, engine_on=True))
    commands = PlantCommands(
        engine_override_mode=EngineOverrideMode.SPEED_CONTROL, engine_speed_request_rpm=1300.0
    )
    for _ in range(4000):
        plant.advance(commands, DT)
    np.testing.assert_allclose(plant.measurements().engine_speed_rpm, 1300.0, atol=3.0)


def test_limit_mode_caps_the_driver_demand() -> None:
    engine, _ = _steady_engine(1200.0)
    for _ in range(2000):
        engine.update(
            EngineOverrideMode.SPEED_TORQUE_LIMIT_CONTROL,
            300.0, 0.0, 1500.0, True, rad_s(1200.0), DT,
        )
    np.testing.assert_allclose(engine.brake_torque_nm, 300.0, rtol=1e-3)


def test_engine_fires_when_cranked_and_stops_without_fuel() -> None:
    p = EngineParams()
    engine = Engine(p, running=False)
    engine.update(EngineOverrideMode.NO_OVERRIDE, 0.0, 0.0, 0.0, True, rad_s(300.0), DT)
    assert not engine.running  # below the firing speed
    engine.update(EngineOverrideMode.NO_OVERRIDE, 0.0, 0.0, 0.0, True, rad_s(450.0), DT)
    assert engine.running
    engine.update(EngineOverrideMode.NO_OVERRIDE, 0.0, 0.0, 0.0, False, rad_s(450.0), DT)
    assert not engine.running


def _start_through_clutch(fuel_enable: bool) -> tuple[float, float, bool, bool]:
    """EV driving in 5th, the EM holds its speed while the clutch cranks the engine."""
    plant = Plant(PlantParams(), PlantConfig(gear=5, engine_on=False, vehicle_speed_kmh=40.0))
    speed = plant.measurements().em_speed_rpm
    commands = PlantCommands(
        engine_fuel_enable=fuel_enable, em_mode=EmMode.SPEED, em_speed_request_rpm=speed,
        clutch_force_request_n=8_000.0,
    )
    for _ in range(1500):
        plant.advance(commands, DT)
    m = plant.measurements()
    return (
        m.clutch_friction_work_j, rad_s(m.engine_speed_rpm),
        m.clutch_state == ClutchState.LOCKED, m.engine_running,
    )


def test_em_starts_the_engine_through_the_clutch() -> None:
    j_e = EngineParams().inertia_kg_m2
    work_cranked, omega, locked, running = _start_through_clutch(fuel_enable=False)
    assert locked and not running
    # Dragging an inertia up to the speed of a (nearly) constant-speed side dissipates
    # 1/2 J omega^2 plus what the engine's drag adds.
    assert work_cranked > 0.98 * 0.5 * j_e * omega**2
    work_fired, _, locked, running = _start_through_clutch(fuel_enable=True)
    assert locked and running
    assert work_fired < work_cranked  # combustion takes over part of the run-up
