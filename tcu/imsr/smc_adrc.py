"""Sliding-mode active disturbance rejection control of the shift motor (section 3.3,
eq. 22-28, Appendix D), on the ESO of :mod:`tcu.imsr.eso`.

Tracking error on the observed states (eq. 22) against a reference trajectory
``X_md = [x_d, x_d', 0]`` (the target angle through a rate limit, as the pid loop's):
``E = [z1 - x_d, z2 - x_d', z3]``; sliding surface (eq. 23)
``s = Ns^2 e1 + 2 Ns e2 + e3``.

Control ``u = u_eq + u_sw`` (eq. 28). The continuous equivalent control of eq. 26
cancels ``a_m z3`` with a_m = -15 200 1/s, an electrical pole 15 times faster than the
1 ms tick at which the voltage is held, so it cannot be realised as written; its
discrete-time form is used instead: ``u_eq`` makes the surface predicted one tick
ahead zero, ``S (A_d z + B_d u_eq + E_d z4 - X_md(k+1)) = 0``, with ``A_d, B_d, E_d``
the exact zero-order-hold discretization of A23 (``z4`` the ESO's total disturbance,
held). Switching (eq. 27) ``u_sw = -eta tanh(s / phi)`` with the boundary layer
``phi = eta S B_d`` (a tanh of ``s`` alone is a relay at this sampling rate: one
tick of eta volts moves ``s`` by ``eta S B_d``, about 1e4). The voltage is clipped to
the supply.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg import expm

from tcu.blocks import RateLimiter, clamp
from tcu.imsr.eso import ExtendedStateObserver, MotorModel, motor_model
from tcu.imsr.sync_lq import LqSpeedControl
from tcu.imsr_params import EsoGains, ImsrParams, SmcCalibration
from tcu.params import TcuParams
from tcu.signals import ActuatorCommands, PhaseInputs
from tcu.strategies.base import PhaseController


def zoh_matrices(model: MotorModel, dt_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretization of A23 with the disturbance input.

    :param model: A21 coefficients.
    :param dt_s: hold time, s.
    :returns: ``A_d`` (3x3), ``B_d`` (3,), ``E_d`` (3,) for
        ``x(k+1) = A_d x + B_d u + E_d z4``.
    """
    a = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [0.0, model.b_m, model.a_m]])
    aug = np.zeros((5, 5))
    aug[:3, :3] = a
    aug[2, 3] = model.c_m
    aug[2, 4] = 1.0
    phi = expm(aug * dt_s)
    return phi[:3, :3], phi[:3, 3].copy(), phi[:3, 4].copy()


class PositionSmcAdrc:
    """SMC-ADRC angle loop of the shift motor: ESO + sliding mode, on a rate-limited
    reference.

    :param params: TCU parameters (nominal motor data, supply).
    :param imsr: IMSR parameters (defaults if ``None``).
    :param gains: observer gains (default: ``imsr.eso``).
    :param smc: sliding-mode calibration (default: ``imsr.smc``).
    :param dt_s: tick, s (the discretization of ``u_eq``).
    """

    def __init__(
        self,
        params: TcuParams,
        imsr: ImsrParams | None = None,
        gains: EsoGains | None = None,
        smc: SmcCalibration | None = None,
        dt_s: float = 1e-3,
    ) -> None:
        ip = imsr or ImsrParams()
        self.model = motor_model(params, ip)
        self.smc = smc or ip.smc
        self.eso = ExtendedStateObserver(self.model, gains or ip.eso)
        self.supply_v = params.plant.shift_motor.supply_voltage_v
        self.reference = RateLimiter(self.smc.reference_rate_rad_s)
        self.target_rad = 0.0
        self.dt_s = dt_s
        ad, bd, ed = zoh_matrices(self.model, dt_s)
        ns = self.smc.ns_rad_s
        surface = np.array([ns * ns, 2.0 * ns, 1.0])
        self._s_ad = tuple(float(v) for v in surface @ ad)
        self._s_bd = float(surface @ bd)
        self._s_ed = float(surface @ ed)
        self.phi = max(self.smc.eta_v * self._s_bd, 1e-9)
        self.voltage = 0.0
        self.surface = 0.0
        self._started = False

    def reset(self, angle_rad: float, target_rad: float, speed_rad_s: float = 0.0) -> None:
        """Start a move from the present angle to a target angle.

        :param angle_rad: present motor angle.
        :param target_rad: target motor angle.
        :param speed_rad_s: present motor speed.
        """
        self.eso.reset(angle_rad, speed_rad_s)
        self.reference.reset(angle_rad)
        self.target_rad = target_rad
        self.voltage = 0.0
        self._started = False

    def voltage_v(self, angle_rad: float, dt_s: float) -> float:
        """Motor voltage of this tick, V.

        :param angle_rad: measured motor angle.
        :param dt_s: step, s.
        """
        if self._started:
            self.eso.update(angle_rad, self.voltage, dt_s)
        self._started = True
        ns = self.smc.ns_rad_s
        ref_now = self.reference.value
        ref_next = self.reference.update(self.target_rad, dt_s)
        rate_now = (ref_next - ref_now) / dt_s
        step = self.smc.reference_rate_rad_s * dt_s
        ref_after = ref_next + clamp(self.target_rad - ref_next, -step, step)
        rate_next = (ref_after - ref_next) / dt_s
        eso = self.eso
        z1, z2, z3, z4 = eso.z1, eso.z2, eso.z3, eso.z4
        s = ns * ns * (z1 - ref_now) + 2.0 * ns * (z2 - rate_now) + z3
        sa = self._s_ad
        predicted = sa[0] * z1 + sa[1] * z2 + sa[2] * z3 + self._s_ed * z4
        wanted = ns * ns * ref_next + 2.0 * ns * rate_next
        u_eq = (wanted - predicted) / self._s_bd
        u_sw = -self.smc.eta_v * math.tanh(s / self.phi)
        self.surface = s
        self.voltage = clamp(u_eq + u_sw, -self.supply_v, self.supply_v)
        return self.voltage


class PickupSmc(PhaseController):
    """Phase 2 of ``imsr``: SMC-ADRC of the motor angle to neutral.

    :param loop: the angle loop (shared with ENGAGE).
    """

    def __init__(self, loop: PositionSmcAdrc) -> None:
        self.loop = loop

    def reset(self, inputs: PhaseInputs) -> None:
        self.loop.reset(inputs.tcu.shift_motor_angle_rad, 0.0, inputs.tcu.shift_motor_speed_rad_s)

    def update(self, inputs: PhaseInputs) -> ActuatorCommands:
        voltage = self.loop.voltage_v(inputs.tcu.shift_motor_angle_rad, inputs.dt_s)
        return ActuatorCommands(shift_motor_voltage_v=voltage, shift_motor_enable=True)


class EngageSmc(PhaseController):
    """Phase 4 of ``imsr``: SMC-ADRC into the target gear; the LQ speed loop holds the
    synchronization until the teeth mesh.

    :param params: TCU parameters.
    :param position: the angle loop.
    :param speed: the speed loop (shared with SPEED_SYNC, not reset here).
    """

    def __init__(
        self, params: TcuParams, position: PositionSmcAdrc, speed: LqSpeedControl
    ) -> None:
        self.params = params
        self.position = position
        self.speed = speed

    def reset(self, inputs: PhaseInputs) -> None:
        target = inputs.context.target_gear
        sleeve = self.params.plant.sleeve
        target_rad = self.params.plant.gearbox.side_of(target) * sleeve.angle_rad(
            sleeve.engaged_position_mm
        )
        self.position.reset(
            inputs.tcu.shift_motor_angle_rad, target_rad, inputs.tcu.shift_motor_speed_rad_s
        )

    def update(self, inputs: PhaseInputs) -> ActuatorCommands:
        em = 0.0
        if inputs.tcu.gear_code != inputs.context.target_gear:
            em = self.speed.torque_nm(inputs)
        voltage = self.position.voltage_v(inputs.tcu.shift_motor_angle_rad, inputs.dt_s)
        return ActuatorCommands(
            em_torque_request_nm=em, shift_motor_voltage_v=voltage, shift_motor_enable=True
        )
