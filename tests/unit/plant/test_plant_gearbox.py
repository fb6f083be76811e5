"""AMT ratios, input drag, dog clutch (contact, engage limit, butting), rail selection."""

from __future__ import annotations

import numpy as np
import pytest

from dbc.enums import EmMode
from plant_node.config import PlantConfig
from plant_node.gearbox import (
    GearState,
    can_engage,
    dog_contact_energy_j,
    dog_contact_torque_nm,
    input_drag_torque_nm,
)
from plant_node.params import DogClutchParams, GearboxParams, PlantParams
from plant_node.plant import Plant, PlantCommands, PlantMeasurements

DT = 1e-3


def test_ratios_are_geometric_from_7_5_to_0_75() -> None:
    ratios = np.array(GearboxParams().ratios)
    assert len(ratios) == 8
    np.testing.assert_allclose([ratios[0], ratios[-1]], [7.5, 0.75])
    np.testing.assert_allclose(ratios[1:] / ratios[:-1], 0.1 ** (1 / 7))
    with pytest.raises(ValueError, match="gear 9"):
        GearboxParams().ratio(9)


def test_rail_layout() -> None:
    assert [GearboxParams.rail_of(g) for g in range(1, 9)] == [1, 1, 2, 2, 3, 3, 4, 4]
    assert GearboxParams.gear_at(2, +1.0) == 4
    assert GearboxParams.gear_at(3, -1.0) == 5
    assert GearboxParams.side_of(4) == 1 and GearboxParams.side_of(5) == -1


def test_input_drag_opposes_rotation() -> None:
    p = GearboxParams()
    assert input_drag_torque_nm(p, 150.0) > 0.0 > input_drag_torque_nm(p, -150.0)
    np.testing.assert_allclose(input_drag_torque_nm(p, 150.0), 4.0 + 0.03 * 150.0, rtol=1e-6)


def test_dog_contact_has_backlash_and_only_pushes() -> None:
    b, k, c = 0.02, 3e5, 35.0
    assert dog_contact_torque_nm(0.019, 5.0, b, k, c) == (0.0, 0.0)
    torque, spring = dog_contact_torque_nm(0.021, 0.0, b, k, c)
    np.testing.assert_allclose([torque, spring], [k * 0.001, k * 0.001])
    torque, _ = dog_contact_torque_nm(-0.021, 0.0, b, k, c)
    np.testing.assert_allclose(torque, -k * 0.001)
    # Separating fast: the damper would pull; the contact cannot.
    assert dog_contact_torque_nm(0.0201, -100.0, b, k, c)[0] == 0.0
    np.testing.assert_allclose(dog_contact_energy_j(0.021, b, k), 0.5 * k * 0.001**2)


def test_engage_limit() -> None:
    limit = DogClutchParams().engage_speed_limit_rpm * np.pi / 30.0
    assert can_engage(0.99 * limit, limit) and can_engage(-0.99 * limit, limit)
    assert not can_engage(1.01 * limit, limit)


def _engage_fifth(dog_speed_difference_rpm: float) -> list[PlantMeasurements]:
    """Neutral at 40 km/h, clutch open; select rail 3; the EM holds the loose gear of 5th
    at a speed difference from the main shaft; the motor pushes towards 5th. Once in gear
    the EM lets go (holding a speed offset would load the teeth and jam the sleeve)."""
    params = PlantParams()
    ratio = params.gearbox.ratio(5)
    plant = Plant(params, PlantConfig(gear=0, engine_on=False))
    m = plant.measurements()
    rows = []
    for k in range(250):
        commands = PlantCommands(
            em_mode=EmMode.OFF if m.engaged_gear else EmMode.SPEED,
            em_speed_request_rpm=ratio * (m.gearbox_output_speed_rpm + dog_speed_difference_rpm),
            shift_rail=3,
            shift_actuator_enable=True,
            shift_motor_voltage_v=-12.0 if k >= 150 else 0.0,
        )
        plant.advance(commands, DT)
        m = plant.measurements()
        rows.append(m)
    return rows


def test_dog_clutch_refuses_to_engage_above_its_speed_difference_limit() -> None:
    limit = DogClutchParams().engage_speed_limit_rpm
    rows = _engage_fifth(2.0 * limit)
    assert rows[140].selected_rail == 3
    assert all(r.engaged_gear == 0 for r in rows)
    assert any(r.gear_state == GearState.BUTTING for r in rows)
    # The tooth tips hold the sleeve at the engage position (within the contact's give).
    engage_mm = DogClutchParams().engage_position_mm
    assert min(r.sleeve_position_mm for r in rows) > -(engage_mm + 0.3)
    assert max(abs(r.shift_motor_current_a) for r in rows[-50:]) > 20.0  # pushing, stalled


def test_dog_clutch_engages_below_its_speed_difference_limit() -> None:
    limit = DogClutchParams().engage_speed_limit_rpm
    rows = _engage_fifth(0.5 * limit)
    final = rows[-1]
    assert final.engaged_gear == 5 and final.gear_state == GearState.ENGAGED
    assert final.sleeve_position_mm < -DogClutchParams().engaged_position_mm + 0.6
    assert not any(r.gear_state == GearState.BUTTING for r in rows)


def test_rail_cannot_be_changed_in_gear_and_changes_in_neutral_after_the_select_time() -> None:
    plant = Plant(PlantParams(), PlantConfig(gear=4, engine_on=False))
    for _ in range(50):
        plant.advance(PlantCommands(shift_rail=3), DT)
    assert plant.measurements().selected_rail == 2  # still in 4th: the gate blocks
    plant = Plant(PlantParams(), PlantConfig(gear=0, engine_on=False))
    select_ticks = round(PlantParams().dog_clutch.select_time_s / DT)
    rails = []
    for _ in range(select_ticks + 5):
        plant.advance(PlantCommands(shift_rail=3), DT)
        rails.append(plant.measurements().selected_rail)
    assert rails[0] == 0  # finger in transit
    assert rails[select_ticks - 2] == 0 and rails[select_ticks] == 3
