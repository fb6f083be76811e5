"""The model's lower bounds on the phase times (bench/phase_bounds.py): closed forms
for the integrated limits, and no strategy's measured phase below its bound."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from bench import api
from bench.phase_bounds import PhaseBoundModel, ShiftCondition
from bench.scenario_file import load_builtins
from plant_node.electric_machine import RPM_PER_RAD_S
from plant_node.engine import drag_torque_nm

MODEL = PhaseBoundModel()
P = MODEL.plant


def _condition(name: str) -> ShiftCondition:
    return ShiftCondition.from_scenario(load_builtins()[name].values)


def test_the_sync_bound_is_the_closed_form_of_a_constant_torque_against_linear_drag() -> None:
    """4->5 at 40 km/h: the EM stays under its power limit (600 Nm x 169 rad/s = 101 kW
    < 120 kW), so dw/dt = -(T + a + b w) / J and t = (J / b) ln((T + a + b w1) /
    (T + a + b w2)) down to the target plus the sync tolerance."""
    c = _condition("sim2-heavy")
    w1 = MODEL.input_speed_rad_s(4, 40.0)
    w2 = MODEL.input_speed_rad_s(5, 40.0) + MODEL.sequencer.sync_tolerance_rpm / RPM_PER_RAD_S
    assert P.electric_machine.peak_torque_nm * w1 < P.electric_machine.peak_power_w
    inertia = P.electric_machine.inertia_kg_m2 + P.gearbox.input_inertia_kg_m2
    torque, a, b = P.electric_machine.peak_torque_nm, P.gearbox.drag_torque_base_nm, \
        P.gearbox.drag_nm_per_rad_s
    closed = 1e3 * inertia / b * math.log((torque + a + b * w1) / (torque + a + b * w2))
    assert MODEL.sync_ms(c) == pytest.approx(closed, abs=0.05)


def test_the_engine_start_below_the_firing_speed_is_the_crank_alone() -> None:
    """Below the firing speed only the EM's peak torque through the clutch turns the
    engine against its drag -(a + b w): t = dead time + (J / b) ln((T - a) / (T - a - b w))."""
    e = P.engine
    target = 0.9 * e.firing_speed_rpm / RPM_PER_RAD_S
    a, b = e.drag_torque_base_nm, e.drag_torque_per_rpm_nm * RPM_PER_RAD_S
    torque = P.electric_machine.peak_torque_nm
    closed = 1e3 * (P.clutch.dead_time_s + e.inertia_kg_m2 / b * math.log(
        (torque - a) / (torque - a - b * target)))
    # the plant's drag is regularised by tanh(w / 1 rad/s) near rest (less drag over
    # the first rad/s): 0.2 ms faster than the closed form without it
    assert MODEL.engine_start_ms(target) == pytest.approx(closed, abs=0.3)
    assert MODEL.engine_start_ms(target) <= closed
    # once fired the engine's own torque adds: faster than the crank alone would be
    above = MODEL.input_speed_rad_s(5, 40.0)
    crank_only = 1e3 * (P.clutch.dead_time_s + e.inertia_kg_m2 / b * math.log(
        (torque - a) / (torque - a - b * above)))
    assert MODEL.engine_start_ms(above) < crank_only


def test_the_engine_rundown_equals_an_integration_of_the_plants_drag() -> None:
    c = _condition("sim2-heavy")
    w = MODEL.input_speed_rad_s(4, 40.0)
    end = MODEL.input_speed_rad_s(5, 40.0) + MODEL.sequencer.sync_tolerance_rpm / RPM_PER_RAD_S
    t, dt = P.engine.torque_delay_s, 1e-5
    while w > end:  # the plant's own drag function, step by step
        w += drag_torque_nm(P.engine, w) / P.engine.inertia_kg_m2 * dt
        t += dt
    assert MODEL.engine_rundown_ms(c) == pytest.approx(t * 1e3, abs=0.1)
    downshift = ShiftCondition(5, 4, 40.0, 25_000.0, 800.0, engine_running=True)
    assert MODEL.engine_rundown_ms(downshift) == 0.0


def test_the_jerk_bound_uses_the_torque_the_machines_give_and_every_inertia() -> None:
    """sim1 drives in EV before the shift: the EM gives 600 of the 800 Nm asked, so the
    unload's acceleration step is 600 Nm's; the effective mass is above the vehicle's."""
    c = _condition("sim1")
    assert MODEL.input_torque_nm(4, c) == P.electric_machine.peak_torque_nm
    assert MODEL.input_torque_nm(5, c) == 800.0  # the engine drives after the shift
    m_eff = MODEL.effective_mass_kg(4, c.mass_kg)
    assert c.mass_kg < m_eff < 1.1 * c.mass_kg
    force = 600.0 * P.gearbox.ratio(4) * P.driveline.final_drive_ratio / P.vehicle.wheel_radius_m
    assert MODEL.bounds(c).t0_t1.ms == pytest.approx(1e3 * force / m_eff / 10.0)


@pytest.mark.parametrize("scenario", ["sim1", "sim2-heavy"])
def test_no_strategy_shifts_faster_than_the_model_allows(scenario: str, tmp_path: Path) -> None:
    """Every measured phase of none, pid and imsr is at least its bound (the marks are
    whole ticks: 1 ms). A bound above what a strategy does would fail here."""
    bounds = MODEL.bounds(_condition(scenario)).as_rows()
    for strategy in ("none", "pid", "imsr"):
        figures = api.run(scenario, strategy=strategy, out_dir=tmp_path / strategy,
                          keep_log=False)
        (shift,) = figures.shifts
        measured = {
            "t0_t1_ms": shift.t0_t1_ms, "t1_t2_ms": shift.t1_t2_ms,
            "t2_t3_ms": shift.t2_t3_ms, "t3_t4_ms": shift.t3_t4_ms,
            "total_ms": shift.total_ms,
        }
        for row, bound in bounds.items():
            if row == "total_ms" and strategy != "imsr":  # the match bounds imsr only
                bound_ms = sum(b.ms for r, b in bounds.items() if r != "total_ms")
            else:
                bound_ms = bound.ms
            assert measured[row] is not None and measured[row] >= bound_ms - 1.0, (
                strategy, row, measured[row], bound_ms)
