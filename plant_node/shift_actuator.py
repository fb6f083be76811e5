"""Electric shift actuator: DC motor, nut screw, fork and sleeve (eq. 7-10, A18-A23).

Motor (eq. 7)::

    U_m = R_m i_m + L_m di_m/dt + K_emf omega
    K_m i_m = T_Lgr + J_m d(omega)/dt + b_m omega

Nut screw and sleeve (eq. 8-10, A19): ``x_s = h theta / 2 pi`` and the load torque

    T_Lgr = m_s h^2 / (4 pi^2 (1 - mu_nut)) d(omega)/dt + h / (2 pi (1 - mu_nut)) F_f

so the sleeve mass adds to the motor inertia (:attr:`ShiftActuatorParams.effective_inertia_kg_m2`)
and the shift resistance F_f acts through ``h / (2 pi (1 - mu_nut))``.

Shift resistance F_f: fork friction, detent, engagement resistance (spline drag and
tooth flank friction under load, from :mod:`plant_node.gearbox`), axial contacts (tooth
tips, end stops, gate walls) and an optional Gaussian white-noise force (simulation
condition 3), sampled once per tick so that the disturbance does not depend on the
integration step.

Integration of one substep h (see ``docs/model.md``): the current equation is solved
exactly with the speed held (``L / R`` = 67 us is shorter than the substep, so an
explicit step would be unstable); the speed is then advanced semi-implicitly with the
mean current of the step, the viscous term implicit and Coulomb-type resistances
(friction, spline drag, flank friction) as an implicit stick-slip: if they can hold the
motor within the step, it stops; the angle follows with the new speed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from plant_node.params import ShiftActuatorParams


def detent_force_n(
    position_m: float,
    engaged_position_m: float,
    peak_force_n: float,
    half_width_m: float,
) -> float:
    """Detent force on the sleeve: notches at neutral and at both engaged positions.

    Within ``half_width`` of a notch centre the force is
    ``-F_peak sin(pi d / half_width)`` (d: distance from the centre): it pulls the sleeve
    into the notch, peaks half-way out, and vanishes at the notch edge.

    :param position_m: sleeve position from neutral.
    :param engaged_position_m: notch centre of the engaged positions (both sides).
    :param peak_force_n: peak detent force.
    :param half_width_m: half width of a notch.
    :returns: force along the sleeve axis (positive: towards positive positions).
    """
    for centre in (0.0, engaged_position_m, -engaged_position_m):
        offset = position_m - centre
        if -half_width_m < offset < half_width_m:
            return -peak_force_n * math.sin(math.pi * offset / half_width_m)
    return 0.0


@dataclass(frozen=True, slots=True)
class AppendixCModel:
    """Coefficients of the shift motor's third-order model, eq. A21-A23.

    ``d^3 theta/dt^3 = a_m theta'' + b_m theta' + c_m U_m + d_m T_L1`` with
    ``T_L1 = h F_f / (2 pi (1 - mu_nut))`` (a constant or slowly varying load).

    Derived from eq. 7 and A19 with the effective inertia J = J_m + m_s h^2 /
    (4 pi^2 (1 - mu_nut)) everywhere; the paper's A23 writes J_m in the denominators
    and J in one numerator, which differ by 10 % here (and its d_m then differs too).
    """

    #: a_m = -(R_m J + L_m b_m) / (L_m J), 1/s.
    a_m: float
    #: b_m = -(R_m b_m + K_m K_emf) / (L_m J), 1/s^2.
    b_m: float
    #: c_m = K_m / (L_m J), rad/(V s^3).
    c_m: float
    #: d_m = -R_m / (L_m J), rad/(N m s^3).
    d_m: float


def appendix_c_model(params: ShiftActuatorParams) -> AppendixCModel:
    """The A21-A23 coefficients for a set of actuator parameters.

    :param params: actuator parameters.
    """
    r, ind = params.resistance_ohm, params.inductance_h
    b = params.viscous_nm_s_per_rad
    k_m, k_e = params.torque_constant_nm_per_a, params.emf_constant_v_s_per_rad
    j = params.effective_inertia_kg_m2
    return AppendixCModel(
        a_m=-(r * j + ind * b) / (ind * j),
        b_m=-(r * b + k_m * k_e) / (ind * j),
        c_m=k_m / (ind * j),
        d_m=-r / (ind * j),
    )


class ShiftMotor:
    """State and substep of the shift motor with its nut screw and sleeve mass.

    Also keeps the actuator's energy ledger: electrical input, winding (R) loss,
    viscous (b_m) loss and the work done on the shift resistance.

    :param params: actuator parameters (already scaled).
    :param angle_rad: initial motor angle (0 at the rail's neutral).
    """

    __slots__ = (
        "_current_mean_gain",
        "_current_step_s",
        "_decay",
        "_winding_cross_s",
        "_winding_square_s",
        "angle_rad",
        "current_a",
        "electric_work_j",
        "enabled",
        "inertia_kg_m2",
        "load_work_j",
        "params",
        "speed_rad_s",
        "viscous_loss_j",
        "voltage_v",
        "winding_loss_j",
    )

    def __init__(self, params: ShiftActuatorParams, angle_rad: float = 0.0) -> None:
        self.params = params
        self.inertia_kg_m2 = params.effective_inertia_kg_m2
        self.angle_rad = angle_rad
        self.speed_rad_s = 0.0
        self.current_a = 0.0
        self.voltage_v = 0.0
        self.enabled = False
        self.electric_work_j = 0.0
        self.winding_loss_j = 0.0
        self.viscous_loss_j = 0.0
        self.load_work_j = 0.0
        self._current_step_s = 0.0
        self._decay = 0.0
        self._current_mean_gain = 0.0
        self._winding_cross_s = 0.0
        self._winding_square_s = 0.0

    def set_drive(self, voltage_v: float, enabled: bool) -> None:
        """Apply the H-bridge command for the coming tick.

        :param voltage_v: motor voltage, clipped to the supply.
        :param enabled: False opens the bridge (no current, the motor coasts).
        """
        supply = self.params.supply_voltage_v
        self.voltage_v = min(max(voltage_v, -supply), supply)
        self.enabled = enabled

    def _prepare(self, h: float) -> None:
        tau = self.params.inductance_h / self.params.resistance_ohm
        decay = math.exp(-h / tau)
        self._decay = decay
        self._current_mean_gain = tau / h * (1.0 - decay)
        self._winding_cross_s = 2.0 * tau * (1.0 - decay)
        self._winding_square_s = 0.5 * tau * (1.0 - decay * decay)
        self._current_step_s = h

    def step(self, h: float, load_torque_nm: float, friction_torque_nm: float) -> None:
        """Advance the motor by one substep.

        :param h: substep, s.
        :param load_torque_nm: position-type load torque on the motor (detent,
            contacts, noise), positive against positive rotation.
        :param friction_torque_nm: magnitude of the Coulomb-type load torque (friction,
            spline drag, flank friction), >= 0.
        """
        p = self.params
        if h != self._current_step_s:
            self._prepare(h)
        omega = self.speed_rad_s
        current = self.current_a
        if self.enabled:
            steady = (self.voltage_v - p.emf_constant_v_s_per_rad * omega) / p.resistance_ohm
            excess = current - steady
            new_current = steady + excess * self._decay
            mean_current = steady + excess * self._current_mean_gain
            self.electric_work_j += self.voltage_v * mean_current * h
            self.winding_loss_j += p.resistance_ohm * (
                steady * steady * h
                + steady * excess * self._winding_cross_s
                + excess * excess * self._winding_square_s
            )
        else:
            # Open bridge: the freewheel diodes clear the inductor's energy at once.
            new_current = mean_current = 0.0
            self.winding_loss_j += 0.5 * p.inductance_h * current * current
        inertia = self.inertia_kg_m2
        free = omega + h * (p.torque_constant_nm_per_a * mean_current - load_torque_nm) / inertia
        hold = h * friction_torque_nm / inertia
        if -hold <= free <= hold:
            new_omega = 0.0
            friction_applied = free * inertia / h
        else:
            friction_applied = math.copysign(friction_torque_nm, free)
            new_omega = (free - math.copysign(hold, free)) / (
                1.0 + h * p.viscous_nm_s_per_rad / inertia
            )
        mean_omega = 0.5 * (omega + new_omega)
        self.viscous_loss_j += p.viscous_nm_s_per_rad * new_omega * mean_omega * h
        self.load_work_j += (load_torque_nm + friction_applied) * mean_omega * h
        self.speed_rad_s = new_omega
        self.current_a = new_current
        self.angle_rad += h * new_omega

    def stored_energy_j(self) -> float:
        """Kinetic energy of motor and sleeve plus magnetic energy of the winding."""
        return 0.5 * self.inertia_kg_m2 * self.speed_rad_s**2 + 0.5 * (
            self.params.inductance_h * self.current_a**2
        )
