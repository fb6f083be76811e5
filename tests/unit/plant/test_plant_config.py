"""PlantConfig and its KEY=VALUE overrides; the initial state it gives."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dbc.enums import ClutchState
from plant_node.config import PlantConfig, PlantConfigError
from plant_node.driveline import equivalent_mass_kg
from plant_node.gearbox import GearState
from plant_node.params import GRAVITY_M_S2, PlantParams
from plant_node.plant import Plant, PlantCommands


def test_overrides_parse_and_validate() -> None:
    config = PlantConfig.from_overrides(
        {"mass_kg": "9200", "grade_deg": "5", "engine_on": "off", "seed": "3", "gear": "0"}
    )
    assert config.mass_kg == 9200.0 and config.grade_deg == 5.0
    assert config.engine_on is False and config.seed == 3 and config.gear == 0
    based = PlantConfig.from_overrides({"actuator_scale": "0.9"}, base=config)
    assert based.actuator_scale == 0.9 and based.mass_kg == 9200.0


@pytest.mark.parametrize(
    ("overrides", "message"),
    [
        ({"mass": "9200"}, "plant setting mass=9200: unknown setting; valid: gear, "
         "vehicle_speed_kmh, mass_kg, grade_deg, extra_load_torque_nm, actuator_scale, "
         "shift_noise_std_n, seed, engine_on, battery_soc, rolling_resistance, "
         "drag_coefficient"),
        ({"mass_kg": "heavy"}, "plant setting mass_kg=heavy: not a number, allowed "
         "1000..60000 kg"),
        ({"mass_kg": "-1"}, "plant setting mass_kg=-1: out of range, allowed 1000..60000 kg"),
        ({"gear": "9"}, "plant setting gear=9: out of range, allowed integers 0..8"),
        ({"gear": "4.0"}, "plant setting gear=4.0: not an integer, allowed integers 0..8"),
        ({"engine_on": "maybe"}, "plant setting engine_on=maybe: not true or false, allowed "
         "true/false (1/0, yes/no, on/off)"),
        ({"grade_deg": "nan"}, "plant setting grade_deg=nan: not a finite number, allowed "
         "-30..30 deg"),
    ],
)
def test_bad_overrides_raise_a_one_line_value_error(overrides: dict[str, str], message: str
                                                    ) -> None:
    with pytest.raises(PlantConfigError) as caught:
        PlantConfig.from_overrides(overrides)
    assert isinstance(caught.value, ValueError)
    assert str(caught.value) == message


def test_direct_construction_is_validated_too() -> None:
    with pytest.raises(PlantConfigError, match=r"^plant setting actuator_scale=3\.0: out of range"):
        PlantConfig(actuator_scale=3.0)
    with pytest.raises(PlantConfigError, match="mass_kg='9200': not a number"):
        PlantConfig(mass_kg="9200")  # type: ignore[arg-type]


def test_initial_state_in_gear_with_the_engine_locked_to_the_input() -> None:
    params = PlantParams()
    plant = Plant(params, PlantConfig(gear=4, vehicle_speed_kmh=40.0))
    m = plant.measurements()
    kv = params.driveline.final_drive_ratio / params.vehicle.wheel_radius_m
    output_rpm = 40.0 / 3.6 * kv * 30.0 / math.pi
    np.testing.assert_allclose(m.gearbox_output_speed_rpm, output_rpm)
    np.testing.assert_allclose(m.gearbox_input_speed_rpm, output_rpm * params.gearbox.ratio(4))
    assert m.engine_speed_rpm == m.gearbox_input_speed_rpm
    assert m.clutch_state == ClutchState.LOCKED
    assert m.engaged_gear == 4 and m.gear_state == GearState.ENGAGED and m.selected_rail == 2
    np.testing.assert_allclose(m.sleeve_position_mm, params.dog_clutch.engaged_position_mm)


def test_initial_state_engine_off_in_neutral() -> None:
    m = Plant(PlantParams(), PlantConfig(gear=0, engine_on=False)).measurements()
    assert m.engine_speed_rpm == 0.0 and not m.engine_running
    assert m.engaged_gear == 0 and m.sleeve_position_mm == 0.0


@pytest.mark.parametrize(
    ("sets", "message"),
    [
        (["mass_kg=0"], "plant-node: --set mass_kg=0: out of range, allowed 1000..60000 kg"),
        (["seed=1", "seed=2"], "plant-node: --set seed=2: seed is given twice (also seed=1)"),
        (["mass_kg=abc"], "plant-node: --set mass_kg=abc: not a number, allowed 1000..60000 kg"),
        (["gear"], "plant-node: --set gear: needs KEY=VALUE"),
    ],
)
def test_the_plant_node_cli_checks_its_settings_the_same_way(
    sets: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    from plant_node import cli

    argv = [arg for item in sets for arg in ("--set", item)]
    assert cli.main(argv) == 2  # before any bus is opened
    assert capsys.readouterr().err == message + "\n"


def _coast_decel_m_s2(**road: float) -> float:
    """The mean acceleration over 100 ms of a truck coasting in neutral at 50 km/h."""
    plant = Plant(PlantParams(), PlantConfig(gear=0, engine_on=False, vehicle_speed_kmh=50.0,
                                             **road))
    v0 = plant.measurements().vehicle_speed_m_s
    for _ in range(100):
        plant.advance(PlantCommands(), 1e-3)
    return (plant.measurements().vehicle_speed_m_s - v0) / 0.1


def test_the_road_load_coefficients_are_settings_with_table_2s_defaults() -> None:
    vehicle = PlantParams().vehicle
    config = PlantConfig()
    assert (config.rolling_resistance, config.drag_coefficient) == (
        vehicle.rolling_resistance, vehicle.drag_coefficient)
    plant = Plant(PlantParams(), PlantConfig(rolling_resistance=0.01, drag_coefficient=0.8))
    assert (plant.params.vehicle.rolling_resistance, plant.params.vehicle.drag_coefficient) == (
        0.01, 0.8)
    # eq. 6 in closed form: a coasting truck slows by g df m / m_eq more with df more
    # rolling resistance, and by 0.5 dC_D A rho v^2 / m_eq more with more drag
    m_eq = equivalent_mass_kg(vehicle, 25_000.0)
    base = _coast_decel_m_s2()
    rolling = _coast_decel_m_s2(rolling_resistance=0.010) - base
    assert rolling == pytest.approx(-GRAVITY_M_S2 * 0.006 * 25_000.0 / m_eq, rel=2e-3)
    v = 50.0 / 3.6
    drag = _coast_decel_m_s2(drag_coefficient=1.0) - base
    assert drag == pytest.approx(
        -0.5 * 0.5 * vehicle.frontal_area_m2 * vehicle.air_density_kg_m3 * v * v / m_eq, rel=2e-3)
