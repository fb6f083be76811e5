"""Electric machine and inverter: eq. 2 with torque lag, limits and speed mode.

The rotor sits on the gearbox input shaft (Fig. 2: the EM is between clutch and AMT),
so eq. 2, ``J_EM d(omega_EM)/dt = T_EM - T_outEM``, is integrated by
:mod:`plant_node.plant` with the input shaft. Here, once per tick, the inverter:

* takes the torque request (torque mode), or computes it with its PI speed controller
  (speed mode, for synchronization requests), or zero (off);
* limits it by peak torque, peak power, the speed range and the battery's charge and
  discharge power limits;
* lets the air-gap torque follow with a first-order current-loop lag;
* reports the DC power: mechanical power plus losses ``c T^2 + k |T omega|``.
"""

from __future__ import annotations

import math

from dbc.enums import EmMode
from plant_node.params import ElectricMachineParams

RPM_PER_RAD_S = 30.0 / math.pi


def torque_limit_nm(params: ElectricMachineParams, omega_rad_s: float) -> float:
    """Largest torque magnitude at a speed: peak torque, peak power, speed range.

    :param params: machine parameters.
    :param omega_rad_s: rotor speed.
    """
    speed = abs(omega_rad_s)
    limit = params.peak_torque_nm
    if speed * limit > params.peak_power_w:
        limit = params.peak_power_w / speed
    speed_rpm = speed * RPM_PER_RAD_S
    if speed_rpm > params.max_speed_rpm:
        span = params.cutoff_speed_rpm - params.max_speed_rpm
        limit *= max(0.0, 1.0 - (speed_rpm - params.max_speed_rpm) / span)
    return limit


def electric_power_w(params: ElectricMachineParams, torque_nm: float, omega_rad_s: float) -> float:
    """DC power drawn (positive) or returned (negative) at a torque and speed.

    :param params: machine parameters.
    :param torque_nm: air-gap torque.
    :param omega_rad_s: rotor speed.
    """
    mechanical = torque_nm * omega_rad_s
    losses = params.copper_loss_w_per_nm2 * torque_nm * torque_nm + params.proportional_loss * abs(
        mechanical
    )
    return mechanical + losses


def motoring_torque_limit_nm(
    params: ElectricMachineParams, omega_rad_s: float, power_limit_w: float
) -> float:
    """Torque magnitude whose DC power while motoring equals a limit.

    Solves ``c T^2 + (1 + k) |omega| T = P`` for its positive root.

    :param params: machine parameters.
    :param omega_rad_s: rotor speed.
    :param power_limit_w: DC power available, >= 0.
    """
    b = (1.0 + params.proportional_loss) * abs(omega_rad_s)
    c = params.copper_loss_w_per_nm2
    return 2.0 * power_limit_w / (b + math.sqrt(b * b + 4.0 * c * power_limit_w))


def generating_torque_limit_nm(
    params: ElectricMachineParams, omega_rad_s: float, power_limit_w: float
) -> float:
    """Torque magnitude whose DC power while generating equals a (charge) limit.

    Solves ``(1 - k) |omega| T - c T^2 = P`` for its smaller root; when the losses never
    let the returned power reach the limit there is no limit (infinity).

    :param params: machine parameters.
    :param omega_rad_s: rotor speed.
    :param power_limit_w: DC power the battery accepts, >= 0.
    """
    b = (1.0 - params.proportional_loss) * abs(omega_rad_s)
    discriminant = b * b - 4.0 * params.copper_loss_w_per_nm2 * power_limit_w
    if discriminant <= 0.0:
        return math.inf
    return 2.0 * power_limit_w / (b + math.sqrt(discriminant))


class ElectricMachine:
    """Inverter control and torque response; state advanced once per tick.

    :param params: machine parameters.
    """

    __slots__ = (
        "_integral_nm",
        "_last_mode",
        "electric_power_w",
        "max_torque_nm",
        "min_torque_nm",
        "params",
        "torque_mean_nm",
        "torque_nm",
    )

    def __init__(self, params: ElectricMachineParams) -> None:
        self.params = params
        self.torque_nm = 0.0
        self.torque_mean_nm = 0.0
        self.electric_power_w = 0.0
        self.max_torque_nm = params.peak_torque_nm
        self.min_torque_nm = -params.peak_torque_nm
        self._integral_nm = 0.0
        self._last_mode = EmMode.OFF

    def update(
        self,
        mode: EmMode,
        torque_request_nm: float,
        speed_request_rpm: float,
        omega_rad_s: float,
        discharge_limit_w: float,
        charge_limit_w: float,
        dt_s: float,
    ) -> None:
        """Advance the inverter by one tick.

        Sets :attr:`torque_mean_nm` (applied over the tick), :attr:`torque_nm` (at its
        end), the available torque range and :attr:`electric_power_w`.

        :param mode: off, torque or speed mode.
        :param torque_request_nm: torque request (torque mode).
        :param speed_request_rpm: speed request (speed mode).
        :param omega_rad_s: rotor speed at the start of the tick.
        :param discharge_limit_w: battery discharge power limit, >= 0.
        :param charge_limit_w: battery charge power limit, >= 0.
        :param dt_s: tick length.
        """
        p = self.params
        limit = torque_limit_nm(p, omega_rad_s)
        upper, lower = limit, -limit
        # Battery power limits, losses included.
        drive_limit = motoring_torque_limit_nm(p, omega_rad_s, discharge_limit_w)
        regen_limit = generating_torque_limit_nm(p, omega_rad_s, charge_limit_w)
        if omega_rad_s >= 0.0:
            upper, lower = min(upper, drive_limit), max(lower, -regen_limit)
        else:
            upper, lower = min(upper, regen_limit), max(lower, -drive_limit)
        self.max_torque_nm, self.min_torque_nm = upper, lower

        if mode == EmMode.SPEED:
            if self._last_mode != EmMode.SPEED:
                self._integral_nm = self.torque_nm  # bumpless entry
            error = speed_request_rpm / RPM_PER_RAD_S - omega_rad_s
            proportional = p.speed_kp_nm_per_rad_s * error
            integral = self._integral_nm + p.speed_ki_nm_per_rad * error * dt_s
            # Anti-windup: no integration further into a saturated output.
            unsaturated = integral + proportional
            if not ((unsaturated > upper and error > 0.0) or (unsaturated < lower and error < 0.0)):
                self._integral_nm = min(max(integral, lower), upper)
            request = self._integral_nm + proportional
        elif mode == EmMode.TORQUE:
            request = torque_request_nm
        else:
            request = 0.0
        self._last_mode = mode
        goal = min(max(request, lower), upper)

        decay = math.exp(-dt_s / p.torque_lag_s)
        start = self.torque_nm
        self.torque_nm = goal + (start - goal) * decay
        self.torque_mean_nm = goal + (start - goal) * p.torque_lag_s / dt_s * (1.0 - decay)
        self.electric_power_w = electric_power_w(p, self.torque_mean_nm, omega_rad_s)
