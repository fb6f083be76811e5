"""Wet clutch: eq. 3/4 capacity, stick-slip in the plant, hydraulic dead time and lag."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from dbc.enums import ClutchMode, ClutchState, EmMode
from plant_node.clutch import (
    ClutchActuator,
    kinetic_capacity_nm,
    locked_clutch_torque_nm,
    slipping_clutch_torque_nm,
    static_capacity_nm,
)
from plant_node.config import PlantConfig
from plant_node.params import ClutchParams, PlantParams
from plant_node.plant import Plant, PlantCommands, PlantMeasurements

RPM_PER_RAD_S = 30.0 / math.pi


def test_capacity_per_newton_is_eq_3_and_4_with_table_2() -> None:
    p = ClutchParams()
    # 2/3 (0.071^3 - 0.035^3) / (0.071^2 - 0.035^2) * 6 * 0.095, computed by hand.
    np.testing.assert_allclose(p.torque_per_newton_kinetic, 0.031371, rtol=1e-4)
    np.testing.assert_allclose(kinetic_capacity_nm(p, 50_000.0), 1568.5, rtol=1e-4)
    np.testing.assert_allclose(
        static_capacity_nm(p, 50_000.0), 1568.5 * 0.114 / 0.095, rtol=1e-4
    )
    assert p.static_friction_coefficient > p.kinetic_friction_coefficient


def test_slipping_torque_follows_the_slip_sign() -> None:
    assert slipping_clutch_torque_nm(10.0, 500.0, 0.0) == 500.0
    assert slipping_clutch_torque_nm(-10.0, 500.0, 0.0) == -500.0
    assert slipping_clutch_torque_nm(0.0, 500.0, 0.03) == 0.0
    np.testing.assert_allclose(slipping_clutch_torque_nm(100.0, 0.0, 0.03), 3.0)


def test_locked_clutch_torque_is_what_keeps_both_sides_together() -> None:
    alpha, torque = locked_clutch_torque_nm(300.0, -100.0, 1.5, 0.5)
    np.testing.assert_allclose(alpha, 100.0)
    np.testing.assert_allclose(torque, 300.0 - 1.5 * 100.0)


def test_normal_force_has_dead_time_then_first_order_lag() -> None:
    p = ClutchParams()
    actuator = ClutchActuator(p, 0.0)
    dt = 1e-3
    forces = []
    for _ in range(100):
        actuator.update(ClutchMode.FORCE_CONTROL, 40_000.0, 0.0, dt)
        forces.append(actuator.normal_force_n)
    dead_ticks = round(p.dead_time_s / dt)
    assert all(f == 0.0 for f in forces[:dead_ticks])
    for k in range(dead_ticks, 100):
        elapsed = (k + 1 - dead_ticks) * dt
        np.testing.assert_allclose(
            forces[k], 40_000.0 * (1.0 - math.exp(-elapsed / p.force_lag_s)), rtol=1e-9
        )


def test_capacity_request_is_converted_with_the_kinetic_coefficient() -> None:
    p = ClutchParams()
    actuator = ClutchActuator(p, 0.0)
    for _ in range(400):
        actuator.update(ClutchMode.CAPACITY_CONTROL, 0.0, 1000.0, 1e-3)
    np.testing.assert_allclose(kinetic_capacity_nm(p, actuator.normal_force_n), 1000.0, rtol=1e-6)


def _crank_engine_with_em(force_n: float) -> tuple[list[PlantMeasurements], PlantParams]:
    """Neutral, fuel off, clutch locked at idle; the EM drives both sides with 400 Nm."""
    params = PlantParams()
    plant = Plant(params, PlantConfig(gear=0, engine_on=True))
    commands = PlantCommands(
        engine_fuel_enable=False, em_mode=EmMode.TORQUE, em_torque_request_nm=400.0,
        clutch_force_request_n=force_n,
    )
    rows = []
    for _ in range(300):
        plant.advance(commands, 1e-3)
        rows.append(plant.measurements())
    return rows, params


def test_locked_clutch_carries_torque_below_capacity_without_slip() -> None:
    rows, params = _crank_engine_with_em(force_n=30_000.0)
    j_e = params.engine.inertia_kg_m2
    for before, now in itertools.pairwise(rows[200:]):
        assert now.clutch_state == ClutchState.LOCKED
        assert now.clutch_slip_speed_rpm == 0.0
        # T_cl = T_e - J_e d(omega_e)/dt: the engine side is driven only by the clutch.
        alpha = (now.engine_speed_rpm - before.engine_speed_rpm) / RPM_PER_RAD_S / 1e-3
        np.testing.assert_allclose(
            now.clutch_torque_nm, now.engine_torque_nm - j_e * alpha, rtol=0.01, atol=2.0
        )
        assert abs(now.clutch_torque_nm) < now.clutch_static_capacity_nm


def test_clutch_slips_above_capacity_with_the_kinetic_torque() -> None:
    rows, params = _crank_engine_with_em(force_n=5_000.0)
    drag = params.clutch.drag_nm_per_rad_s
    for now in rows[200:]:
        assert now.clutch_state == ClutchState.SLIPPING
        slip = now.clutch_slip_speed_rpm / RPM_PER_RAD_S
        assert slip < -1.0  # the EM side runs ahead of the engine
        np.testing.assert_allclose(
            now.clutch_torque_nm, -now.clutch_torque_capacity_nm + drag * slip, rtol=0.01
        )
    # Below capacity (the locked case above) the same torque demand did not slip: the
    # static capacity 0.0376 Nm/N * 5 kN = 188 Nm is below the ~380 Nm needed.
    assert rows[-1].clutch_static_capacity_nm < 250.0


@pytest.mark.parametrize("force_n", [0.0, 20_000.0])
def test_clutch_state_reports_open_and_locked(force_n: float) -> None:
    plant = Plant(PlantParams(), PlantConfig(gear=0, engine_on=True))
    for _ in range(200):
        plant.advance(PlantCommands(clutch_force_request_n=force_n), 1e-3)
    expected = ClutchState.OPEN if force_n == 0.0 else ClutchState.LOCKED
    assert plant.measurements().clutch_state == expected
