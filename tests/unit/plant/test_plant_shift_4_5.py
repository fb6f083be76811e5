"""A full 4->5 upshift driven open loop: step halving, energy balance, phase times, seeds.

The command profile below is a plain time schedule (what the ``none`` strategy would
calibrate), with the EM and engine speed requests following the measured output speed
during synchronization. Jerk is computed the docs/design.md way: zero-phase 2nd-order
Butterworth at 10 Hz on the 1 kHz vehicle acceleration, then the time derivative.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from functools import cache

import numpy as np
from scipy.signal import butter, filtfilt

from dbc.enums import ClutchState, EmMode, EngineOverrideMode
from plant_node.config import PlantConfig
from plant_node.gearbox import GearState
from plant_node.params import IntegrationParams, PlantParams
from plant_node.plant import EnergyLedger, Plant, PlantCommands, PlantMeasurements

TICK_S = 1e-3
RATIO_5 = PlantParams().gearbox.ratio(5)
# Phase marks of the schedule, s.
T0 = 1.0  # shift request: torque unload
T1 = T0 + 0.12  # pickup
T2 = T1 + 0.045  # neutral: synchronization, select rail 3
T3 = T2 + 0.06  # engage
T3E = T3 + 0.04  # torque recovery
T4 = T3E + 0.35  # engine torque back
PICKUP_S, PICKUP_BRAKE_S, ENGAGE_S = 0.037, 0.002, 0.036
END_S = 2.2

Profile = Callable[[float, PlantMeasurements], PlantCommands]


def ramp(t: float, t0: float, t1: float, a: float, b: float) -> float:
    """Linear ramp from a at t0 to b at t1, held outside."""
    if t <= t0:
        return a
    if t >= t1:
        return b
    return a + (b - a) * (t - t0) / (t1 - t0)


def shift_profile(t: float, m: PlantMeasurements, dog_offset_rpm: float = 0.0) -> PlantCommands:
    """Open-loop 4->5 shift: 800 Nm engine + 200 Nm EM before and after."""
    engine_mode, engine_torque, engine_speed = (
        EngineOverrideMode.TORQUE_CONTROL, ramp(t, 0.0, 0.3, 0.0, 800.0), 0.0,
    )
    em_mode, em_torque, em_speed = EmMode.TORQUE, ramp(t, 0.0, 0.3, 0.0, 200.0), 0.0
    force, voltage, rail = 90_000.0, 0.0, 2
    if t >= T0:
        engine_torque = ramp(t, T0, T0 + 0.08, 800.0, 0.0)
        em_torque = ramp(t, T0, T0 + 0.08, 200.0, 0.0)
        force = ramp(t, T0 + 0.08, T1, 90_000.0, 0.0)
    if T1 <= t < T1 + PICKUP_S:
        voltage = -24.0
    elif T1 + PICKUP_S <= t < T1 + PICKUP_S + PICKUP_BRAKE_S:
        voltage = 24.0
    if t >= T2:
        rail = 3
        target = RATIO_5 * (m.gearbox_output_speed_rpm + dog_offset_rpm)
        em_mode, em_speed = EmMode.SPEED, target
        engine_mode, engine_speed = EngineOverrideMode.SPEED_CONTROL, target
    if T3 <= t < T3 + ENGAGE_S:
        voltage = -24.0
    if t >= T3E:
        em_mode, em_torque = EmMode.TORQUE, ramp(t, T3E, T3E + 0.2, 0.0, 200.0)
        force = ramp(t, T3E, T3E + 0.25, 0.0, 90_000.0)
        if t >= T3E + 0.15:
            engine_mode, engine_torque = EngineOverrideMode.TORQUE_CONTROL, ramp(
                t, T3E + 0.15, T4, 0.0, 800.0
            )
    return PlantCommands(
        engine_override_mode=engine_mode, engine_torque_request_nm=engine_torque,
        engine_speed_request_rpm=engine_speed, em_mode=em_mode, em_torque_request_nm=em_torque,
        em_speed_request_rpm=em_speed, clutch_force_request_n=force,
        shift_motor_voltage_v=voltage, shift_actuator_enable=True, shift_rail=rail,
    )


def sloppy_profile(t: float, m: PlantMeasurements) -> PlantCommands:
    """The same shift engaged with 35 rpm at the dog teeth, then torque steps."""
    commands = shift_profile(t, m, dog_offset_rpm=35.0)
    if t >= T3E:
        commands = dataclasses.replace(
            commands, clutch_force_request_n=90_000.0, em_torque_request_nm=400.0
        )
    return commands


def run(
    substep_s: float,
    profile: Profile = shift_profile,
    config: PlantConfig | None = None,
    end_s: float = END_S,
) -> tuple[list[PlantMeasurements], EnergyLedger, EnergyLedger]:
    """Run a profile; return the measurements of every tick and the ledgers at both ends."""
    params = dataclasses.replace(PlantParams(), integration=IntegrationParams(substep_s=substep_s))
    plant = Plant(params, config or PlantConfig())
    m = plant.measurements()
    start = plant.energy()
    rows = [m]
    for k in range(round(end_s / TICK_S)):
        plant.advance(profile(k * TICK_S, m), TICK_S)
        m = plant.measurements()
        rows.append(m)
    return rows, start, plant.energy()


@cache
def nominal(substep_s: float) -> tuple[list[PlantMeasurements], EnergyLedger, EnergyLedger]:
    """The clean shift, run once per substep for the whole module."""
    return run(substep_s)


def max_jerk(rows: list[PlantMeasurements], t0: float = T0, t1: float = END_S) -> float:
    """Signed jerk of largest magnitude in [t0, t1], m/s^3 (docs/design.md section 8)."""
    t = np.array([r.time_s for r in rows])
    accel = np.array([r.vehicle_acceleration_m_s2 for r in rows])
    b, a = butter(2, 10.0, fs=1.0 / TICK_S)
    jerk = np.gradient(filtfilt(b, a, accel), TICK_S)
    window = jerk[(t >= t0) & (t <= t1)]
    return float(window[np.argmax(np.abs(window))])


def friction_work(rows: list[PlantMeasurements], t0: float = T0) -> float:
    """Clutch friction work in the shift window, J."""
    start = next(r for r in rows if r.time_s >= t0)
    return rows[-1].clutch_friction_work_j - start.clutch_friction_work_j


def first_time(
    rows: list[PlantMeasurements], after: float, test: Callable[[PlantMeasurements], bool]
) -> float:
    """Time of the first tick at or after ``after`` that passes ``test``."""
    return next(r.time_s for r in rows if r.time_s >= after and test(r))


def test_halving_the_substep_changes_jerk_and_friction_work_by_less_than_one_percent() -> None:
    substep = PlantParams().integration.substep_s
    coarse, _, _ = nominal(substep)
    fine, _, _ = nominal(substep / 2)
    np.testing.assert_allclose(max_jerk(coarse), max_jerk(fine), rtol=0.01)
    np.testing.assert_allclose(friction_work(coarse), friction_work(fine), rtol=0.01)
    # The shift is a real one: some friction work and jerk of the paper's order.
    assert 50.0 < friction_work(fine) < 2_000.0
    assert 3.0 < abs(max_jerk(fine)) < 25.0


def test_step_halving_holds_for_a_sloppy_engagement_with_impact() -> None:
    substep = PlantParams().integration.substep_s
    coarse, _, _ = run(substep, sloppy_profile)
    fine, _, _ = run(substep / 2, sloppy_profile)
    np.testing.assert_allclose(max_jerk(coarse), max_jerk(fine), rtol=0.01)
    np.testing.assert_allclose(friction_work(coarse), friction_work(fine), rtol=0.01)


def test_sloppy_engagement_and_torque_steps_show_up_as_jerk() -> None:
    clean, _, _ = nominal(PlantParams().integration.substep_s)
    sloppy, _, _ = run(PlantParams().integration.substep_s, sloppy_profile)
    assert sloppy[-1].engaged_gear == 5
    assert abs(max_jerk(sloppy)) > 1.3 * abs(max_jerk(clean))


def test_energy_balance_over_the_shift_closes_within_one_percent() -> None:
    _, start, end = nominal(PlantParams().integration.substep_s)
    energy_in = end.energy_in_j - start.energy_in_j
    stored = end.stored_j - start.stored_j
    dissipated = end.dissipated_j - start.dissipated_j
    assert energy_in > 1e5  # 2.2 s of 1000 Nm: the balance is not trivially small
    np.testing.assert_allclose(stored + dissipated, energy_in, rtol=0.01)
    # Every ledger entry that should be non-negative is.
    for loss in (
        end.clutch_loss_j, end.engine_drag_loss_j, end.input_drag_loss_j,
        end.damper_loss_j, end.road_load_loss_j, end.actuator_loss_j,
    ):
        assert loss >= 0.0


def test_open_loop_shift_reaches_the_paper_phase_times() -> None:
    rows, _, _ = nominal(PlantParams().integration.substep_s)
    neutral = first_time(
        rows, T1, lambda r: r.engaged_gear == 0 and abs(r.sleeve_position_mm) < 1.0
    )
    target_ok = first_time(
        rows, neutral,
        lambda r: abs(r.gearbox_input_speed_rpm / RATIO_5 - r.gearbox_output_speed_rpm) < 20.0,
    )
    engaged = first_time(rows, T3, lambda r: r.engaged_gear == 5)
    locked = first_time(rows, T3E, lambda r: r.clutch_state == ClutchState.LOCKED)
    assert 0.020 < neutral - T1 < 0.100  # pickup, paper: 58-115 ms
    assert target_ok - neutral < 0.140  # speed synchronization, paper: 46-178 ms
    assert engaged - T3 < 0.060  # engage
    assert locked - T0 < 0.8  # total shift, paper: 340-750 ms
    final = rows[-1]
    assert final.engaged_gear == 5 and final.gear_state == GearState.ENGAGED
    assert final.clutch_state == ClutchState.LOCKED
    np.testing.assert_allclose(
        final.gearbox_input_speed_rpm, RATIO_5 * final.gearbox_output_speed_rpm, rtol=0.01
    )


def test_same_seed_same_trajectory_other_seed_other_trajectory() -> None:
    substep = PlantParams().integration.substep_s

    def trace(seed: int) -> list[tuple[float, float, float]]:
        rows, _, _ = run(
            substep, config=PlantConfig(seed=seed, shift_noise_std_n=80.0), end_s=T3E + 0.1
        )
        return [
            (r.sleeve_position_mm, r.shift_motor_current_a, r.vehicle_acceleration_m_s2)
            for r in rows[round(T1 / TICK_S):]
        ]

    first, again, other = trace(7), trace(7), trace(8)
    assert first == again
    assert first != other
