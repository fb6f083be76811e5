"""The TCU's nominal plant knowledge is the plant's nominal data (the [N] values)."""

from __future__ import annotations

import pytest

from plant_node.clutch import OPEN_CAPACITY_NM
from plant_node.driveline import aerodynamic_drag_force_n
from plant_node.engine import full_load_torque_nm
from plant_node.params import GRAVITY_M_S2, PlantParams
from tcu.params import RAD_S_PER_RPM, TcuParams

PLANT = PlantParams()
TCU = TcuParams().plant


def test_gearbox_and_vehicle() -> None:
    assert TCU.gearbox.ratios == pytest.approx(PLANT.gearbox.ratios)
    assert TCU.gearbox.final_drive_ratio == PLANT.driveline.final_drive_ratio
    assert TCU.gearbox.wheel_radius_m == PLANT.vehicle.wheel_radius_m
    assert TCU.gearbox.input_inertia_kg_m2 == pytest.approx(
        PLANT.electric_machine.inertia_kg_m2 + PLANT.gearbox.input_inertia_kg_m2
    )
    assert TCU.gearbox.input_drag_base_nm == PLANT.gearbox.drag_torque_base_nm
    assert TCU.gearbox.input_drag_nm_per_rad_s == PLANT.gearbox.drag_nm_per_rad_s
    v, pv = TCU.vehicle, PLANT.vehicle
    assert v.gravity_m_s2 == GRAVITY_M_S2
    assert (v.rolling_resistance, v.drag_coefficient, v.frontal_area_m2,
            v.air_density_kg_m3, v.wheel_inertia_kg_m2) == (
        pv.rolling_resistance, pv.drag_coefficient, pv.frontal_area_m2,
        pv.air_density_kg_m3, pv.wheel_inertia_kg_m2)
    assert v.output_inertia_kg_m2 == PLANT.gearbox.output_inertia_kg_m2
    assert v.aero_drag_n(20.0) == pytest.approx(aerodynamic_drag_force_n(pv, 20.0))
    for gear in range(1, 9):
        assert TCU.gearbox.rail_of(gear) == PLANT.gearbox.rail_of(gear)
        assert TCU.gearbox.side_of(gear) == PLANT.gearbox.side_of(gear)


def test_sleeve_and_shift_motor() -> None:
    dog, act = PLANT.dog_clutch, PLANT.shift_actuator
    s = TCU.sleeve
    assert (s.engaged_position_mm, s.engage_position_mm, s.disengage_position_mm,
            s.neutral_gate_mm) == (dog.engaged_position_mm, dog.engage_position_mm,
                                   dog.disengage_position_mm, dog.neutral_gate_mm)
    assert s.select_time_ms == round(dog.select_time_s * 1e3)
    assert s.engage_speed_limit_rpm == dog.engage_speed_limit_rpm
    assert s.lead_mm == act.lead_m * 1e3
    assert s.angle_rad(8.0) == pytest.approx(10.053, abs=1e-3)  # the paper's 10 rad pickup
    m = TCU.shift_motor
    assert m.resistance_ohm == act.resistance_ohm
    assert m.emf_constant_v_s_per_rad == act.emf_constant_v_s_per_rad
    assert m.torque_constant_nm_per_a == act.torque_constant_nm_per_a
    assert m.effective_inertia_kg_m2 == pytest.approx(act.effective_inertia_kg_m2)
    assert m.viscous_nm_s_per_rad == act.viscous_nm_s_per_rad
    assert m.supply_voltage_v == act.supply_voltage_v


def test_engine_em_clutch() -> None:
    e = TCU.engine
    assert e.inertia_kg_m2 == PLANT.engine.inertia_kg_m2
    assert e.full_load_speed_rpm == PLANT.engine.full_load_speed_rpm
    assert e.full_load_torque_nm == PLANT.engine.full_load_torque_nm
    assert e.idle_speed_rpm == PLANT.engine.idle_speed_rpm
    assert e.rated_speed_rpm == PLANT.engine.full_load_speed_rpm[-1]
    assert e.high_idle_speed_rpm == PLANT.engine.high_idle_speed_rpm
    assert PLANT.engine.stall_speed_rpm < e.running_speed_rpm <= PLANT.engine.firing_speed_rpm
    for rpm in (600.0, 1000.0, 1200.0, 1700.0, 1900.0):
        plant_full_load = full_load_torque_nm(PLANT.engine, rpm * RAD_S_PER_RPM)
        assert e.full_load_nm(rpm) == pytest.approx(plant_full_load, rel=1e-6)
    em = TCU.electric_machine
    assert em.peak_torque_nm == PLANT.electric_machine.peak_torque_nm
    assert em.peak_power_w == PLANT.electric_machine.peak_power_w
    assert em.max_speed_rpm == PLANT.electric_machine.max_speed_rpm
    c = TCU.clutch
    assert c.torque_per_newton_kinetic == pytest.approx(
        PLANT.clutch.torque_per_newton_kinetic, rel=1e-4
    )
    assert c.static_to_kinetic == pytest.approx(
        PLANT.clutch.static_friction_coefficient / PLANT.clutch.kinetic_friction_coefficient
    )
    assert c.max_normal_force_n == PLANT.clutch.max_normal_force_n


def test_calibration_sanity() -> None:
    p = TcuParams()
    # the open-clutch threshold of the unload is above the clutch ECU's own "open"
    assert p.sequencer.clutch_open_capacity_nm > OPEN_CAPACITY_NM
    # the sync tolerance leaves margin to the dog teeth's engage limit
    assert p.sequencer.sync_tolerance_rpm < TCU.sleeve.engage_speed_limit_rpm
    # neutral tolerance inside the select gate, engaged depth beyond the tooth tips
    assert p.sequencer.neutral_tolerance_mm < TCU.sleeve.neutral_gate_mm
    assert p.sequencer.engaged_depth_mm > TCU.sleeve.engage_position_mm
    # admission: the engine's limits are inside its speed range
    assert TCU.engine.idle_speed_rpm < p.admission.engine_min_speed_rpm
    assert p.admission.engine_max_speed_rpm <= TCU.engine.rated_speed_rpm
    assert p.admission.em_max_speed_rpm < TCU.electric_machine.max_speed_rpm
