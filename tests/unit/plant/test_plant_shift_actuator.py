"""Shift actuator: eq. 7 steady state, Appendix C model, Table 2 consistency, detent."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm

from plant_node.params import ShiftActuatorParams
from plant_node.shift_actuator import ShiftMotor, appendix_c_model, detent_force_n

H = 1e-5  # fine step for the consistency figures


@pytest.mark.parametrize("scale", [1.0, 0.9])
def test_no_load_steady_speed_is_the_analytic_steady_state_of_eq_7(scale: float) -> None:
    p = ShiftActuatorParams().scaled(scale)
    motor = ShiftMotor(p)
    motor.set_drive(24.0, True)
    for _ in range(2000):  # 0.4 s, about 200 mechanical time constants
        motor.step(2e-4, 0.0, 0.0)
    k_m, k_e = p.torque_constant_nm_per_a, p.emf_constant_v_s_per_rad
    expected = k_m * 24.0 / (p.resistance_ohm * p.viscous_nm_s_per_rad + k_m * k_e)
    np.testing.assert_allclose(motor.speed_rad_s, expected, rtol=1e-9)
    np.testing.assert_allclose(p.no_load_speed_rad_s, expected, rtol=1e-12)
    np.testing.assert_allclose(
        motor.current_a, p.viscous_nm_s_per_rad * expected / k_m, rtol=1e-9
    )


def test_motor_integration_matches_the_exact_solution_of_eq_7() -> None:
    """Voltage step against a constant load: compare with the matrix exponential."""
    p = ShiftActuatorParams()
    r, ind, b = p.resistance_ohm, p.inductance_h, p.viscous_nm_s_per_rad
    k_m, k_e = p.torque_constant_nm_per_a, p.emf_constant_v_s_per_rad
    j = p.effective_inertia_kg_m2
    load = p.torque_per_newton_m * 200.0  # 200 N acting as a constant (not Coulomb) load
    # States (i, omega, theta), inputs (U, T_L).
    a = np.array([[-r / ind, -k_e / ind, 0.0], [k_m / j, -b / j, 0.0], [0.0, 1.0, 0.0]])
    bu = np.array([[1.0 / ind, 0.0], [0.0, -1.0 / j], [0.0, 0.0]])
    t = 0.03
    augmented = np.zeros((5, 5))
    augmented[:3, :3], augmented[:3, 3:] = a * t, bu * t
    exact = expm(augmented)[:3, 3:] @ np.array([24.0, load])
    motor = ShiftMotor(p)
    motor.set_drive(24.0, True)
    for _ in range(round(t / 2e-4)):
        motor.step(2e-4, load, 0.0)
    np.testing.assert_allclose(
        [motor.current_a, motor.speed_rad_s, motor.angle_rad], exact, rtol=0.005
    )


def test_appendix_c_coefficients_have_the_poles_of_eq_7() -> None:
    p = ShiftActuatorParams()
    model = appendix_c_model(p)
    r, ind, b = p.resistance_ohm, p.inductance_h, p.viscous_nm_s_per_rad
    k_m, k_e = p.torque_constant_nm_per_a, p.emf_constant_v_s_per_rad
    j = p.effective_inertia_kg_m2
    poles = np.linalg.eigvals(np.array([[-r / ind, -k_e / ind], [k_m / j, -b / j]]))
    # theta''' = a theta'' + b theta' + ...: s^2 - a s - b = 0
    np.testing.assert_allclose(
        np.sort(np.roots([1.0, -model.a_m, -model.b_m])), np.sort(poles), rtol=1e-9
    )
    np.testing.assert_allclose(model.c_m, k_m / (ind * j))
    np.testing.assert_allclose(model.d_m, -r / (ind * j))
    # Steady state of A21 with theta''' = theta'' = 0 is the no-load speed.
    np.testing.assert_allclose(-model.c_m * 24.0 / model.b_m, p.no_load_speed_rad_s)


def _time_to_10_rad(p: ShiftActuatorParams, resistance_n: float, h: float = H) -> float:
    motor = ShiftMotor(p)
    motor.set_drive(24.0, True)
    t = 0.0
    while motor.angle_rad < 10.0 and t < 1.0:
        motor.step(h, 0.0, p.torque_per_newton_m * resistance_n)
        t += h
    return t


def _stop_to_stop_10_rad(p: ShiftActuatorParams, resistance_n: float, h: float = H) -> float:
    """Fastest move of 10 rad ending at rest: +24 V, then -24 V (bisection on the switch)."""

    def move(switch_rad: float) -> tuple[float, float]:
        motor = ShiftMotor(p)
        motor.set_drive(24.0, True)
        t, braking = 0.0, False
        while t < 1.0:
            if not braking and motor.angle_rad >= switch_rad:
                motor.set_drive(-24.0, True)
                braking = True
            motor.step(h, 0.0, p.torque_per_newton_m * resistance_n)
            t += h
            if braking and motor.speed_rad_s <= 0.0:
                break
        return motor.angle_rad, t

    low, high = 0.0, 10.0
    for _ in range(20):
        middle = 0.5 * (low + high)
        if move(middle)[0] < 10.0:
            low = middle
        else:
            high = middle
    return move(high)[1]


def test_table_2_as_printed_cannot_make_the_paper_pickup_times() -> None:
    printed = ShiftActuatorParams.table2_as_printed()  # time constants 67 ms and 0.8 s
    assert 0.26 < _time_to_10_rad(printed, 300.0, h=1e-4) < 0.30  # docs/design.md: about 290 ms
    assert _stop_to_stop_10_rad(printed, 300.0, h=1e-4) > 0.3  # paper's pickup: 58-115 ms


def test_corrected_actuator_makes_the_paper_pickup_times_possible() -> None:
    chosen = ShiftActuatorParams()
    fastest = _stop_to_stop_10_rad(chosen, 300.0)
    assert 0.035 < fastest < 0.05  # leaves room for 60-115 ms with real control
    assert chosen.torque_constant_nm_per_a == chosen.emf_constant_v_s_per_rad


def test_scaled_parameters_for_the_minus_10_percent_case() -> None:
    nominal = ShiftActuatorParams()
    scaled = nominal.scaled(0.9)
    np.testing.assert_allclose(scaled.resistance_ohm, 0.9 * nominal.resistance_ohm)
    np.testing.assert_allclose(scaled.rotor_inertia_kg_m2, 0.9 * nominal.rotor_inertia_kg_m2)
    assert scaled.lead_m == nominal.lead_m
    with pytest.raises(ValueError, match="scale"):
        nominal.scaled(0.0)


def test_detent_pulls_into_its_notches() -> None:
    x_engaged, peak, width = 8e-3, 150.0, 2e-3
    for centre in (0.0, x_engaged, -x_engaged):
        assert detent_force_n(centre, x_engaged, peak, width) == 0.0
        assert detent_force_n(centre + 0.5e-3, x_engaged, peak, width) < 0.0
        assert detent_force_n(centre - 0.5e-3, x_engaged, peak, width) > 0.0
        np.testing.assert_allclose(
            detent_force_n(centre + 1e-3, x_engaged, peak, width), -peak, rtol=1e-12
        )
    assert detent_force_n(4e-3, x_engaged, peak, width) == 0.0  # between notches


def test_actuator_energy_balance_over_a_move() -> None:
    p = ShiftActuatorParams()
    motor = ShiftMotor(p)
    motor.set_drive(24.0, True)
    for k in range(400):
        if k == 200:
            motor.set_drive(-24.0, True)
        load = p.torque_per_newton_m * 50.0 * math.sin(k / 20)
        motor.step(1e-4, load, p.torque_per_newton_m * 60.0)
    losses = motor.winding_loss_j + motor.viscous_loss_j + motor.load_work_j
    np.testing.assert_allclose(
        motor.stored_energy_j() + losses, motor.electric_work_j, rtol=0.01
    )
