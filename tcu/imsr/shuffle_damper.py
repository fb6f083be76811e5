"""Active damping of the driveline shuffle by the EM (an anti-jerk term) in IMSR's
torque phases.

The shuffle mode is the input side of the driveline (EM rotor and input shaft, the
engine too while its clutch is locked, referred to the output by ``i_g^2``) and the
output shaft swinging against the vehicle on the driveshaft's stiffness ``k``; the
vehicle's inertia is some hundred times larger, so the mode is
``omega_n = sqrt(k / J)`` with ``J = J_in i_g^2 + J_out``. A torque at the output
``-c (omega_out - omega_wheels i_fd)`` adds ``c / (2 sqrt(k J))`` to its damping ratio,
so the gain for an added ratio ``zeta`` is ``c = 2 zeta sqrt(k J)`` (Nm s/rad at the
output), applied by the EM as ``c / i_g`` of it at the input. In steady driving the
twist rate is zero, so the term only answers the swing.

While the input torque ramps (the jerk bound's unload and recovery), the driveshaft
winds up or down with it: its twist ``T_in i_g / k`` changes at the quasi-static rate
``i_g dT_in/dt / k``, which is no swing. That part is taken out of the twist rate
(``input_torque_rate_nm_s``, the controller's planned ramp): without it the damper
answered every ramp with ``c dT_in/dt / k`` (some 700 Nm in 5th on a 25 t ramp),
held its limit against the ramp for its whole length and let go of it in a step when
the ramp ended, which was the largest jerk of several shifts (bench-accel 2->3 and
3->4 recovery, 10.3 m/s^3 at the ramp's end).

No I/O: :meth:`ShuffleDamper.torque_nm` takes decoded feedback and returns Nm.
"""

from __future__ import annotations

import math

from dbc.enums import ClutchState
from tcu.blocks import clamp
from tcu.imsr_params import ShuffleDampingCalibration
from tcu.params import RAD_S_PER_RPM, TcuParams
from tcu.signals import TcuInputs

_M_S_PER_KMH = 1.0 / 3.6


class ShuffleDamper:
    """EM torque against the driveshaft's twist rate.

    :param params: TCU parameters (ratios, inertias, the driveshaft's stiffness).
    :param cal: the damping calibration.
    """

    def __init__(self, params: TcuParams, cal: ShuffleDampingCalibration) -> None:
        if not (math.isfinite(cal.damping_ratio) and cal.damping_ratio >= 0.0
                and math.isfinite(cal.max_torque_nm) and cal.max_torque_nm >= 0.0):
            raise ValueError(
                f"shuffle damping ratio and torque limit must be finite and >= 0, not "
                f"{cal.damping_ratio:g} and {cal.max_torque_nm:g} Nm")
        self.params, self.cal = params, cal

    def gain_nm_s_per_rad(self, gear: int, engine_coupled: bool) -> float:
        """Damper gain at the gearbox output, Nm s/rad: ``2 zeta sqrt(k J)``.

        :param gear: the gear the driveline is in (1..8).
        :param engine_coupled: the clutch is locked (the engine's inertia swings too).
        """
        p = self.params.plant
        inertia_in = p.gearbox.input_inertia_kg_m2 + (
            p.engine.inertia_kg_m2 if engine_coupled else 0.0)
        ratio = p.gearbox.ratio(gear)
        inertia = inertia_in * ratio**2 + p.vehicle.output_inertia_kg_m2
        return 2.0 * self.cal.damping_ratio * math.sqrt(
            p.vehicle.driveshaft_stiffness_nm_per_rad * inertia)

    def twist_rate_rad_s(self, tcu: TcuInputs) -> float:
        """Twist rate of the driveshaft at the output, rad/s: output-shaft speed minus
        the wheels' speed (the vehicle speed over the wheel radius) times ``i_fd``."""
        g = self.params.plant.gearbox
        wheels_rad_s = tcu.vehicle_speed_kmh * _M_S_PER_KMH / g.wheel_radius_m
        return tcu.output_shaft_speed_rpm * RAD_S_PER_RPM - wheels_rad_s * g.final_drive_ratio

    def torque_nm(self, tcu: TcuInputs, gear: int, input_torque_rate_nm_s: float = 0.0) -> float:
        """The EM's damping torque, Nm (0 when disabled), within +-``max_torque_nm``.

        :param tcu: decoded feedback (EMT_SENS2 output speed, LMC_STAT vehicle speed).
        :param gear: the gear the driveline is in.
        :param input_torque_rate_nm_s: the planned rate of the torque at the gearbox
            input, Nm/s: its quasi-static twist rate ``i_g rate / k`` is no swing.
        """
        g = self.params.plant.gearbox
        if not self.cal.enabled or not 1 <= gear <= g.top_gear:
            return 0.0
        coupled = tcu.clutch_state is ClutchState.LOCKED
        ratio = g.ratio(gear)
        quasi_static = (ratio * input_torque_rate_nm_s
                        / self.params.plant.vehicle.driveshaft_stiffness_nm_per_rad)
        swing = self.twist_rate_rad_s(tcu) - quasi_static
        at_output = -self.gain_nm_s_per_rad(gear, coupled) * swing
        limit = self.cal.max_torque_nm
        return clamp(at_output / ratio, -limit, limit)
