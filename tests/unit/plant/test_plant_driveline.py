"""Vehicle, road load (eq. 6) and driveline compliance against closed forms."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dbc.enums import EmMode
from plant_node.config import PlantConfig
from plant_node.driveline import (
    aerodynamic_drag_force_n,
    equivalent_mass_kg,
    grade_force_n,
    load_torque_nm,
    road_load_force_n,
    rolling_resistance_force_n,
)
from plant_node.params import GRAVITY_M_S2, PlantParams, VehicleParams
from plant_node.plant import Plant, PlantCommands

DT = 1e-3


def test_road_load_is_eq_6() -> None:
    p = VehicleParams()
    m, alpha, v = 25_000.0, math.radians(5.0), 20.0
    expected = (
        m * 9.8 * 0.004 * math.cos(alpha) + m * 9.8 * math.sin(alpha)
        + 0.5 * 0.5 * 6.5 * 1.2258 * v**2
    )
    np.testing.assert_allclose(road_load_force_n(p, m, alpha, v), expected, rtol=1e-6)
    np.testing.assert_allclose(
        load_torque_nm(expected, p.wheel_radius_m, 2.87), expected * 0.528 / 2.87
    )
    np.testing.assert_allclose(grade_force_n(m, alpha), m * GRAVITY_M_S2 * math.sin(alpha))


def _total_equivalent_mass(params: PlantParams, mass: float) -> float:
    """Everything that coasts with the wheels in neutral: vehicle, wheels, output shaft."""
    kv = params.driveline.final_drive_ratio / params.vehicle.wheel_radius_m
    return equivalent_mass_kg(params.vehicle, mass) + params.gearbox.output_inertia_kg_m2 * kv**2


def _coast(grade_deg: float, speed_kmh: float) -> tuple[float, float]:
    """Coast in neutral for 0.5 s; return (speed, acceleration) at the end."""
    config = PlantConfig(gear=0, engine_on=False, vehicle_speed_kmh=speed_kmh, grade_deg=grade_deg)
    plant = Plant(PlantParams(), config)
    for _ in range(500):
        plant.advance(PlantCommands(), DT)
    m = plant.measurements()
    return m.vehicle_speed_m_s, m.vehicle_acceleration_m_s2


def test_coast_down_on_a_flat_road_is_eq_6_over_the_equivalent_mass() -> None:
    params = PlantParams()
    speed, accel = _coast(0.0, 60.0)
    mid_tick_speed = speed - 0.5 * accel * DT
    force = road_load_force_n(params.vehicle, 25_000.0, 0.0, mid_tick_speed)
    np.testing.assert_allclose(accel, -force / _total_equivalent_mass(params, 25_000.0), rtol=2e-3)


def test_grade_force_is_m_g_sin_alpha() -> None:
    params = PlantParams()
    alpha = math.radians(5.0)
    speed_0, accel_0 = _coast(0.0, 30.0)
    speed_5, accel_5 = _coast(5.0, 30.0)
    m_total = _total_equivalent_mass(params, 25_000.0)
    vp = params.vehicle
    # Remove the speed-dependent parts; what is left is the grade force.
    rest_0 = rolling_resistance_force_n(vp, 25_000.0, 0.0, speed_0) + aerodynamic_drag_force_n(
        vp, speed_0
    )
    rest_5 = rolling_resistance_force_n(vp, 25_000.0, alpha, speed_5) + aerodynamic_drag_force_n(
        vp, speed_5
    )
    grade = -(accel_5 * m_total + rest_5) + (accel_0 * m_total + rest_0)
    np.testing.assert_allclose(grade, 25_000.0 * GRAVITY_M_S2 * math.sin(alpha), rtol=3e-3)


def test_torque_step_rings_at_the_driveline_shuffle_frequency() -> None:
    """EM torque step in 4th, engine off and declutched: the input side (reflected through
    the ratio) and output shaft ring against the vehicle through the driveline spring. The
    lowest mode of the three-inertia chain (input side - teeth - output shaft - driveline
    spring - vehicle), damped, is the closed form."""
    params = PlantParams()
    gb, dl, dog = params.gearbox, params.driveline, params.dog_clutch
    ratio = gb.ratio(4)
    kv = dl.final_drive_ratio / params.vehicle.wheel_radius_m
    j_input = (params.electric_machine.inertia_kg_m2 + gb.input_inertia_kg_m2) * ratio**2
    j_vehicle = equivalent_mass_kg(params.vehicle, 25_000.0) / kv**2
    inertia = np.diag([j_input, gb.output_inertia_kg_m2, j_vehicle])
    k1, k2 = dog.contact_stiffness_nm_per_rad, dl.driveshaft_stiffness_nm_per_rad
    c1, c2 = dog.contact_damping_nm_s_per_rad, dl.driveshaft_damping_nm_s_per_rad
    stiffness = np.array([[k1, -k1, 0.0], [-k1, k1 + k2, -k2], [0.0, -k2, k2]])
    damping = np.array([[c1, -c1, 0.0], [-c1, c1 + c2, -c2], [0.0, -c2, c2]])
    inv = np.linalg.inv(inertia)
    state = np.block([[np.zeros((3, 3)), np.eye(3)], [-inv @ stiffness, -inv @ damping]])
    damped = sorted(abs(e.imag) for e in np.linalg.eigvals(state) if abs(e.imag) > 1.0)
    expected_hz = damped[0] / (2.0 * math.pi)

    plant = Plant(params, PlantConfig(gear=4, engine_on=False))
    accel = []
    for _ in range(700):
        plant.advance(PlantCommands(em_mode=EmMode.TORQUE, em_torque_request_nm=300.0), DT)
        accel.append(plant.measurements().vehicle_acceleration_m_s2)
    signal = np.array(accel[100:]) - np.mean(accel[400:])
    crossings = np.flatnonzero(np.diff(np.sign(signal)) > 0)
    measured_hz = (len(crossings) - 1) / ((crossings[-1] - crossings[0]) * DT)
    np.testing.assert_allclose(measured_hz, expected_hz, rtol=0.03)
    assert 5.0 < expected_hz < 15.0


def test_load_motor_settings_change_the_emulated_vehicle() -> None:
    params = PlantParams()
    plant = Plant(params, PlantConfig(gear=0, engine_on=False, vehicle_speed_kmh=30.0))
    plant.set_load(9_200.0, 5.0, 0.0)
    for _ in range(300):
        plant.advance(PlantCommands(), DT)
    m = plant.measurements()
    speed = m.vehicle_speed_m_s - 0.5 * m.vehicle_acceleration_m_s2 * DT
    force = road_load_force_n(params.vehicle, 9_200.0, math.radians(5.0), speed)
    np.testing.assert_allclose(
        m.vehicle_acceleration_m_s2, -force / _total_equivalent_mass(params, 9_200.0), rtol=2e-3
    )
    kv = params.driveline.final_drive_ratio / params.vehicle.wheel_radius_m
    np.testing.assert_allclose(m.load_torque_nm, road_load_force_n(
        params.vehicle, 9_200.0, math.radians(5.0), m.vehicle_speed_m_s) / kv)
    with pytest.raises(ValueError, match="mass_kg"):
        plant.set_load(-5.0, 0.0, 0.0)
