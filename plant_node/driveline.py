"""Driveline compliance, final drive, vehicle and road load (eq. 6).

Between the gearbox output (main) shaft and the wheels sits a torsional spring-damper
(propeller shaft and half shafts, referred to the gearbox output), so torque steps
excite the shuffle mode that jerk measurements see. Behind it the final drive i_fd, the
wheels (rigid tyres) and the vehicle form one inertia, which the bench's load motor
emulates together with the road load of eq. 6::

    T_load = (m g f cos(alpha) + m g sin(alpha) + 0.5 C_D A_f rho V^2) R_w / i_fd

referred, like the load motor, to the final drive input (the gearbox output side).
The vehicle moves with ``m_eq dV/dt = T_shaft i_fd / R_w - F_road`` where
``m_eq = m + J_wheels / R_w^2``.
"""

from __future__ import annotations

import math

from plant_node.params import GRAVITY_M_S2, VehicleParams


def rolling_resistance_force_n(
    params: VehicleParams, mass_kg: float, grade_rad: float, speed_m_s: float
) -> float:
    """Rolling resistance m g f cos(alpha), opposing the motion (faded out near rest).

    :param params: vehicle parameters.
    :param mass_kg: vehicle mass.
    :param grade_rad: road grade angle (positive uphill).
    :param speed_m_s: vehicle speed.
    """
    return (
        mass_kg * GRAVITY_M_S2 * params.rolling_resistance * math.cos(grade_rad)
        * math.tanh(speed_m_s / params.rolling_regularization_m_s)
    )


def grade_force_n(mass_kg: float, grade_rad: float) -> float:
    """Grade resistance m g sin(alpha).

    :param mass_kg: vehicle mass.
    :param grade_rad: road grade angle (positive uphill).
    """
    return mass_kg * GRAVITY_M_S2 * math.sin(grade_rad)


def aerodynamic_drag_force_n(params: VehicleParams, speed_m_s: float) -> float:
    """Aerodynamic drag 0.5 C_D A_f rho V |V|.

    :param params: vehicle parameters.
    :param speed_m_s: vehicle speed.
    """
    return (
        0.5 * params.drag_coefficient * params.frontal_area_m2 * params.air_density_kg_m3
        * speed_m_s * abs(speed_m_s)
    )


def road_load_force_n(
    params: VehicleParams, mass_kg: float, grade_rad: float, speed_m_s: float
) -> float:
    """Total road load force of eq. 6 (before the R_w / i_fd factor).

    :param params: vehicle parameters.
    :param mass_kg: vehicle mass.
    :param grade_rad: road grade angle.
    :param speed_m_s: vehicle speed.
    """
    return (
        rolling_resistance_force_n(params, mass_kg, grade_rad, speed_m_s)
        + grade_force_n(mass_kg, grade_rad)
        + aerodynamic_drag_force_n(params, speed_m_s)
    )


def load_torque_nm(force_n: float, wheel_radius_m: float, final_drive_ratio: float) -> float:
    """Road load torque at the final drive input (eq. 6), from a force at the wheels.

    :param force_n: force at the tyre contact.
    :param wheel_radius_m: R_w.
    :param final_drive_ratio: i_fd.
    """
    return force_n * wheel_radius_m / final_drive_ratio


def equivalent_mass_kg(params: VehicleParams, mass_kg: float) -> float:
    """Vehicle mass plus the wheels' rotational inertia, m + J_wheels / R_w^2.

    :param params: vehicle parameters.
    :param mass_kg: vehicle mass.
    """
    return mass_kg + params.wheel_inertia_kg_m2 / params.wheel_radius_m**2


def driveshaft_torque_nm(
    twist_rad: float,
    twist_rate_rad_s: float,
    stiffness_nm_per_rad: float,
    damping_nm_s_per_rad: float,
) -> float:
    """Torque of the driveline spring-damper, referred to the gearbox output.

    :param twist_rad: gearbox output angle minus wheel-side angle (times i_fd).
    :param twist_rate_rad_s: its time derivative.
    :param stiffness_nm_per_rad: torsional stiffness.
    :param damping_nm_s_per_rad: torsional damping.
    """
    return stiffness_nm_per_rad * twist_rad + damping_nm_s_per_rad * twist_rate_rad_s
