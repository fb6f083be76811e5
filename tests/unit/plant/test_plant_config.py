"""PlantConfig and its KEY=VALUE overrides; the initial state it gives."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dbc.enums import ClutchState
from plant_node.config import PlantConfig, PlantConfigError
from plant_node.gearbox import GearState
from plant_node.params import PlantParams
from plant_node.plant import Plant


def test_overrides_parse_and_validate() -> None:
    config = PlantConfig.from_overrides(
        {"mass_kg": "9200", "grade_deg": "5", "engine_on": "off", "seed": "3", "gear": "0"}
    )
    assert config.mass_kg == 9200.0 and config.grade_deg == 5.0
    assert config.engine_on is False and config.seed == 3 and config.gear == 0
    based = PlantConfig.from_overrides({"actuator_scale": "0.9"}, base=config)
    assert based.actuator_scale == 0.9 and based.mass_kg == 9200.0


@pytest.mark.parametrize(
    ("overrides", "fragment"),
    [
        ({"mass": "9200"}, "unknown plant setting 'mass'"),
        ({"mass_kg": "heavy"}, "bad value 'heavy' for plant setting 'mass_kg'"),
        ({"mass_kg": "-1"}, "mass_kg=-1.0"),
        ({"gear": "9"}, "gear=9"),
        ({"engine_on": "maybe"}, "engine_on"),
        ({"grade_deg": "nan"}, "grade_deg"),
    ],
)
def test_bad_overrides_raise_a_one_line_value_error_listing_the_keys(
    overrides: dict[str, str], fragment: str
) -> None:
    with pytest.raises(PlantConfigError) as caught:
        PlantConfig.from_overrides(overrides)
    message = str(caught.value)
    assert isinstance(caught.value, ValueError)
    assert fragment in message
    assert "\n" not in message
    for key in ("gear", "vehicle_speed_kmh", "mass_kg", "grade_deg", "actuator_scale",
                "shift_noise_std_n", "seed", "engine_on"):
        assert key in message


def test_direct_construction_is_validated_too() -> None:
    with pytest.raises(PlantConfigError, match="actuator_scale"):
        PlantConfig(actuator_scale=3.0)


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
