"""The shift motor's third-order model (eq. A21-A23) and the extended state observer
of eq. 20 with Han's ``fal``.

Model (nominal values the TCU knows, never the plant's perturbed truth)::

    x1 = theta, x2 = theta', x3 = theta''
    x3' = a_m x3 + b_m x2 + c_m U_m + d_m T_L1       (A21)

with the effective inertia ``J = J_m + m_s h^2 / (4 pi^2 (1 - mu_nut))`` everywhere
(as ``plant_node.shift_actuator.appendix_c_model``, which a test compares).

Observer (eq. 20), ``e = z1 - x1`` on the measured angle only::

    z1' = z2 - beta01 e
    z2' = z3 - beta02 fal(e, alpha1, delta)
    z3' = z4 + f(z2, z3) - beta03 fal(e, alpha2, delta) + c_m u,  f = a_m z3 + b_m z2
    z4' = -beta04 fal(e, alpha3, delta)

``z4`` is the total disturbance in units of x3' (load ``d_m T_L1`` plus model error).
Integration: the electrical pole of ``f`` (a_m = -15 200 1/s, tau 67 us) is far
faster than the 1 ms tick, so the linear block (z2, z3) is advanced by backward Euler
(stable for any step, exact steady state) and the ``fal`` corrections explicitly, in
``substeps`` steps per tick with the measurement and the input held.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from tcu.imsr_params import EsoGains, ImsrParams
from tcu.params import TcuParams


def fal(e: float, alpha: float, delta: float) -> float:
    """Han's nonlinear gain: ``e / delta^(1-alpha)`` for ``|e| <= delta``, else
    ``|e|^alpha sign(e)``.

    :param e: error.
    :param alpha: exponent, 0 < alpha <= 1.
    :param delta: half width of the linear zone, > 0.
    """
    if abs(e) <= delta:
        return e / delta ** (1.0 - alpha)
    return math.copysign(abs(e) ** alpha, e)


@dataclass(frozen=True, slots=True)
class MotorModel:
    """Coefficients of eq. A21-A23 (same names as the paper)."""

    #: a_m = -(R_m J + L_m b_m) / (L_m J), 1/s.
    a_m: float
    #: b_m = -(R_m b_m + K_m K_emf) / (L_m J), 1/s^2.
    b_m: float
    #: c_m = K_m / (L_m J), rad/(V s^3).
    c_m: float
    #: d_m = -R_m / (L_m J), rad/(N m s^3).
    d_m: float
    #: T_L1 per newton of shift resistance, h / (2 pi (1 - mu_nut)), m (for reports).
    lead_m: float = 0.005


def motor_model(params: TcuParams, imsr: ImsrParams | None = None) -> MotorModel:
    """The A21-A23 coefficients from the nominal shift motor data.

    :param params: TCU parameters (nominal plant data).
    :param imsr: IMSR parameters (the inductance; defaults if ``None``).
    """
    m = params.plant.shift_motor
    ind = (imsr or ImsrParams()).motor.inductance_h
    r, b = m.resistance_ohm, m.viscous_nm_s_per_rad
    k_m, k_e, j = m.torque_constant_nm_per_a, m.emf_constant_v_s_per_rad, m.effective_inertia_kg_m2
    return MotorModel(
        a_m=-(r * j + ind * b) / (ind * j),
        b_m=-(r * b + k_m * k_e) / (ind * j),
        c_m=k_m / (ind * j),
        d_m=-r / (ind * j),
        lead_m=params.plant.sleeve.lead_mm * 1e-3,
    )


class ExtendedStateObserver:
    """Fourth-order ESO of eq. 20 on the shift motor angle.

    :param model: the A21 coefficients.
    :param gains: observer gains and fal settings.
    """

    __slots__ = ("_m11", "_m12", "_m21", "_m22", "_step", "gains", "model", "z1", "z2",
                 "z3", "z4")

    def __init__(self, model: MotorModel, gains: EsoGains) -> None:
        self.model = model
        self.gains = gains
        self.z1 = self.z2 = self.z3 = self.z4 = 0.0
        self._step = 0.0
        self._m11 = self._m12 = self._m21 = self._m22 = 0.0

    def reset(self, angle_rad: float, speed_rad_s: float = 0.0) -> None:
        """Start from a measured angle (and speed), acceleration and disturbance 0.

        :param angle_rad: motor angle.
        :param speed_rad_s: motor speed.
        """
        self.z1, self.z2, self.z3, self.z4 = angle_rad, speed_rad_s, 0.0, 0.0

    def _prepare(self, h: float) -> None:
        # inverse of I - h [[0, 1], [b_m, a_m]] (backward Euler of the linear block)
        a, b = self.model.a_m, self.model.b_m
        det = (1.0 - h * a) - h * h * b
        self._m11, self._m12 = (1.0 - h * a) / det, h / det
        self._m21, self._m22 = h * b / det, 1.0 / det
        self._step = h

    def update(self, angle_rad: float, voltage_v: float, dt_s: float) -> None:
        """Advance by one tick with the measured angle and the voltage applied over it.

        :param angle_rad: measured motor angle at the start of the tick.
        :param voltage_v: motor voltage held over the tick.
        :param dt_s: tick, s.
        """
        g = self.gains
        n = g.substeps
        h = dt_s / n
        if h != self._step:
            self._prepare(h)
        c_u = self.model.c_m * voltage_v
        b1, b2, b3, b4 = g.beta01, g.beta02, g.beta03, g.beta04
        a1, a2, a3, d = g.alpha1, g.alpha2, g.alpha3, g.delta_rad
        z1, z2, z3, z4 = self.z1, self.z2, self.z3, self.z4
        for _ in range(n):
            e = z1 - angle_rad
            r2 = z2 - h * b2 * fal(e, a1, d)
            r3 = z3 + h * (z4 - b3 * fal(e, a2, d) + c_u)
            z1 += h * (z2 - b1 * e)
            z4 -= h * b4 * fal(e, a3, d)
            z2 = self._m11 * r2 + self._m12 * r3
            z3 = self._m21 * r2 + self._m22 * r3
        self.z1, self.z2, self.z3, self.z4 = z1, z2, z3, z4
