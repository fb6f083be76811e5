"""EM inverter (lag, limits, speed mode) and battery (SOC, voltage, power limits)."""

from __future__ import annotations

import math

import numpy as np

from dbc.enums import EmMode
from plant_node.battery import Battery
from plant_node.config import PlantConfig
from plant_node.electric_machine import ElectricMachine, electric_power_w, torque_limit_nm
from plant_node.params import BatteryParams, ElectricMachineParams, PlantParams
from plant_node.plant import Plant, PlantCommands

RPM_PER_RAD_S = 30.0 / math.pi
DT = 1e-3


def test_em_torque_follows_with_its_lag() -> None:
    p = ElectricMachineParams()
    em = ElectricMachine(p)
    omega = 100.0
    for k in range(1, 20):
        em.update(EmMode.TORQUE, 300.0, 0.0, omega, 1e6, 1e6, DT)
        np.testing.assert_allclose(em.torque_nm, 300.0 * (1 - math.exp(-k * DT / p.torque_lag_s)))


def test_em_torque_and_power_limits() -> None:
    p = ElectricMachineParams()
    assert torque_limit_nm(p, 100.0) == p.peak_torque_nm
    omega = 3000.0 / RPM_PER_RAD_S
    np.testing.assert_allclose(torque_limit_nm(p, omega), p.peak_power_w / omega)
    assert torque_limit_nm(p, 4000.0 / RPM_PER_RAD_S) == 0.0
    em = ElectricMachine(p)
    for _ in range(100):
        em.update(EmMode.TORQUE, 5000.0, 0.0, omega, 1e6, 1e6, DT)
    np.testing.assert_allclose(em.torque_nm, p.peak_power_w / omega, rtol=1e-6)


def test_em_respects_the_battery_discharge_limit() -> None:
    p = ElectricMachineParams()
    em = ElectricMachine(p)
    omega = 150.0
    for _ in range(100):
        em.update(EmMode.TORQUE, 600.0, 0.0, omega, 40_000.0, 1e6, DT)
    np.testing.assert_allclose(em.electric_power_w, 40_000.0, rtol=1e-6)
    for _ in range(100):
        em.update(EmMode.TORQUE, -600.0, 0.0, omega, 1e6, 20_000.0, DT)
    np.testing.assert_allclose(em.electric_power_w, -20_000.0, rtol=1e-6)


def test_em_losses_make_motoring_cost_more_and_generating_return_less() -> None:
    p = ElectricMachineParams()
    assert electric_power_w(p, 300.0, 150.0) > 300.0 * 150.0
    assert 0.0 > electric_power_w(p, -300.0, 150.0) > -300.0 * 150.0


def test_em_speed_mode_synchronizes_the_neutral_input_shaft() -> None:
    plant = Plant(PlantParams(), PlantConfig(gear=0, engine_on=False))
    commands = PlantCommands(em_mode=EmMode.SPEED, em_speed_request_rpm=1200.0)
    reached = None
    for k in range(300):
        plant.advance(commands, DT)
        m = plant.measurements()
        if reached is None and abs(m.em_speed_rpm - 1200.0) < 10.0:
            reached = k * DT
    assert reached is not None and reached < 0.2  # 0.417 kg m^2 at 600 Nm: 210 ms/1000 rpm
    np.testing.assert_allclose(plant.measurements().em_speed_rpm, 1200.0, atol=2.0)


def test_battery_current_soc_and_voltage() -> None:
    p = BatteryParams()
    battery = Battery(p, 0.5)
    ocv = battery.open_circuit_voltage_v()
    np.testing.assert_allclose(ocv, 650.0)
    battery.update(65_000.0, 1.0)
    current = battery.current_a
    np.testing.assert_allclose(battery.voltage_v * current, 65_000.0, rtol=1e-9)
    np.testing.assert_allclose(battery.voltage_v, ocv - p.internal_resistance_ohm * current)
    np.testing.assert_allclose(battery.soc, 0.5 - current / (3600.0 * p.capacity_ah), rtol=1e-9)


def test_battery_power_limits_derate_near_empty_and_full() -> None:
    p = BatteryParams()
    assert Battery(p, 0.5).discharge_limit_w == p.max_discharge_power_w
    assert Battery(p, p.soc_min).discharge_limit_w == 0.0
    assert Battery(p, p.soc_max).charge_limit_w == 0.0
    assert 0.0 < Battery(p, 0.94).charge_limit_w < p.max_charge_power_w
