"""Diesel engine and engine ECU: eq. 1 plus torque dynamics, limits and governors.

The crankshaft dynamics of eq. 1, ``J_e d(omega_e)/dt = T_e - T_oute``, are integrated
by :mod:`plant_node.plant` with the other shafts; this module decides T_e once per tick:

* the ECU chooses a brake-torque demand from the J1939 TSC1 override mode (none: the
  driver's demand; torque: the request; speed: its PI speed governor; limit: the
  driver's demand limited to the request) and floors it with the idle governor;
* the demand becomes a fuel torque target (brake torque minus the drag, which is
  negative), clipped to the full-load curve and, above rated speed, to the governor
  droop that reaches zero fuel at high idle (overspeed limit);
* the target passes a transport delay, then a turbo (boost) limit and a first-order
  lag that is faster down than up;
* brake torque T_e = fuel torque + drag torque(omega_e). Fuel stops when the engine
  is disabled or stalls; it fires again when cranked above the firing speed.

Fuel torque times speed is the engine's energy input in the plant's ledger, drag
torque times speed its dissipation.
"""

from __future__ import annotations

import math
from bisect import bisect_right
from collections import deque

from dbc.enums import EngineOverrideMode
from plant_node.params import EngineParams

RPM_PER_RAD_S = 30.0 / math.pi


def interpolate(xs: tuple[float, ...], ys: tuple[float, ...], x: float) -> float:
    """Piecewise-linear interpolation, held constant outside the table.

    :param xs: increasing abscissae.
    :param ys: ordinates, same length.
    :param x: where to evaluate.
    """
    if x <= xs[0]:
        return ys[0]
    if x >= xs[-1]:
        return ys[-1]
    k = bisect_right(xs, x)
    x0, x1 = xs[k - 1], xs[k]
    return ys[k - 1] + (ys[k] - ys[k - 1]) * (x - x0) / (x1 - x0)


def fuel_torque_limit_nm(params: EngineParams, omega_rad_s: float) -> float:
    """Largest fuel (indicated) torque at a speed: full load plus the drag it overcomes.

    Up to rated speed it is the full-load brake torque minus the (negative) drag; between
    rated speed and high idle the governor droops it linearly to zero; above high idle
    there is no fuel.

    :param params: engine parameters.
    :param omega_rad_s: crankshaft speed.
    """
    speed_rpm = omega_rad_s * RPM_PER_RAD_S
    rated_rpm = params.full_load_speed_rpm[-1]
    if speed_rpm <= rated_rpm:
        return max(
            interpolate(params.full_load_speed_rpm, params.full_load_torque_nm, speed_rpm)
            - drag_torque_nm(params, omega_rad_s),
            0.0,
        )
    if speed_rpm >= params.high_idle_speed_rpm:
        return 0.0
    at_rated = params.full_load_torque_nm[-1] - drag_torque_nm(params, rated_rpm / RPM_PER_RAD_S)
    return at_rated * (params.high_idle_speed_rpm - speed_rpm) / (
        params.high_idle_speed_rpm - rated_rpm
    )


def full_load_torque_nm(params: EngineParams, omega_rad_s: float) -> float:
    """Full-load brake torque at a speed (negative, the drag, above high idle).

    :param params: engine parameters.
    :param omega_rad_s: crankshaft speed.
    """
    return fuel_torque_limit_nm(params, omega_rad_s) + drag_torque_nm(params, omega_rad_s)


def drag_torque_nm(params: EngineParams, omega_rad_s: float) -> float:
    """Motoring (friction and pumping) torque, negative for positive speed.

    :param params: engine parameters.
    :param omega_rad_s: crankshaft speed.
    """
    magnitude = params.drag_torque_base_nm + params.drag_torque_per_rpm_nm * abs(
        omega_rad_s
    ) * RPM_PER_RAD_S
    return -magnitude * math.tanh(omega_rad_s / params.drag_regularization_rad_s)


class Engine:
    """Engine ECU and torque build-up; state advanced once per tick.

    :param params: engine parameters.
    :param running: whether the engine runs at the start.
    :param fuel_torque_nm: initial fuel torque (0 unless starting in steady state).
    """

    __slots__ = (
        "_boost",
        "_delay_line",
        "_governor_integral_nm",
        "_idle_integral_nm",
        "_last_mode",
        "brake_torque_nm",
        "drag_torque_nm",
        "driver_demand_torque_nm",
        "fuel_torque_mean_nm",
        "fuel_torque_nm",
        "params",
        "running",
    )

    def __init__(self, params: EngineParams, running: bool, fuel_torque_nm: float = 0.0) -> None:
        self.params = params
        self.running = running
        self.fuel_torque_nm = fuel_torque_nm
        self.fuel_torque_mean_nm = fuel_torque_nm
        self.drag_torque_nm = 0.0
        self.brake_torque_nm = fuel_torque_nm
        self.driver_demand_torque_nm = 0.0
        self._boost = 0.0
        self._delay_line: deque[float] = deque()
        self._governor_integral_nm = 0.0
        self._idle_integral_nm = 0.0
        self._last_mode = EngineOverrideMode.NO_OVERRIDE

    def update(
        self,
        mode: EngineOverrideMode,
        torque_request_nm: float,
        speed_request_rpm: float,
        driver_demand_nm: float,
        fuel_enable: bool,
        omega_rad_s: float,
        dt_s: float,
    ) -> None:
        """Advance the ECU and the torque build-up by one tick.

        Sets :attr:`fuel_torque_mean_nm` (the fuel torque to apply over the tick),
        :attr:`drag_torque_nm` and :attr:`brake_torque_nm`.

        :param mode: TSC1 override mode.
        :param torque_request_nm: TSC1 requested torque (brake torque).
        :param speed_request_rpm: TSC1 requested speed.
        :param driver_demand_nm: the driver's demand (accelerator pedal) brake torque.
        :param fuel_enable: ignition/fuel enable; the engine runs once cranked.
        :param omega_rad_s: crankshaft speed at the start of the tick.
        :param dt_s: tick length.
        """
        p = self.params
        speed_rpm = omega_rad_s * RPM_PER_RAD_S
        if not fuel_enable or speed_rpm < p.stall_speed_rpm:
            self.running = False
        elif speed_rpm >= p.firing_speed_rpm:
            self.running = True
        drag = drag_torque_nm(p, omega_rad_s)
        fuel_max = fuel_torque_limit_nm(p, omega_rad_s)
        full_load = fuel_max + drag
        self.driver_demand_torque_nm = min(max(driver_demand_nm, drag), full_load)

        if self.running:
            demand = self._demand_nm(
                mode, torque_request_nm, speed_request_rpm, omega_rad_s, drag, full_load, dt_s
            )
            target = min(max(demand - drag, 0.0), fuel_max)
        else:
            self._governor_integral_nm = 0.0
            self._idle_integral_nm = 0.0
            target = 0.0
        self._last_mode = mode

        # Transport delay: a line of round(delay / dt) ticks.
        delay_ticks = round(p.torque_delay_s / dt_s)
        line = self._delay_line
        if not line:
            line.extend([self.fuel_torque_nm] * delay_ticks)
        line.append(target)
        while len(line) > delay_ticks + 1:
            line.popleft()
        delayed = line[0] if self.running else 0.0

        # Turbocharger: boost follows the demanded load fraction with its lag; without
        # boost only a fraction of the full-load fuel torque is available.
        load_fraction = delayed / fuel_max if fuel_max > 0.0 else 0.0
        self._boost += (load_fraction - self._boost) * (1.0 - math.exp(-dt_s / p.boost_lag_s))
        boost_limit = fuel_max * (
            p.unboosted_torque_fraction + (1.0 - p.unboosted_torque_fraction) * self._boost
        )
        goal = min(delayed, boost_limit)

        # First-order lag, exact for a goal held over the tick; the mean over the tick is
        # what the substeps apply.
        tau = p.torque_lag_up_s if goal > self.fuel_torque_nm else p.torque_lag_down_s
        decay = math.exp(-dt_s / tau)
        start = self.fuel_torque_nm
        self.fuel_torque_nm = goal + (start - goal) * decay
        self.fuel_torque_mean_nm = goal + (start - goal) * tau / dt_s * (1.0 - decay)
        self.drag_torque_nm = drag
        self.brake_torque_nm = self.fuel_torque_mean_nm + drag

    def _demand_nm(
        self,
        mode: EngineOverrideMode,
        torque_request_nm: float,
        speed_request_rpm: float,
        omega_rad_s: float,
        drag_nm: float,
        full_load_nm: float,
        dt_s: float,
    ) -> float:
        """Brake-torque demand of the ECU (TSC1 arbitration, governors)."""
        p = self.params
        if mode == EngineOverrideMode.SPEED_CONTROL:
            if self._last_mode != EngineOverrideMode.SPEED_CONTROL:
                # Bumpless entry: the integrator starts at the present brake torque.
                self._governor_integral_nm = self.fuel_torque_nm + drag_nm
            error = speed_request_rpm / RPM_PER_RAD_S - omega_rad_s
            integral = self._governor_integral_nm + p.governor_ki_nm_per_rad * error * dt_s
            self._governor_integral_nm = min(max(integral, drag_nm), full_load_nm)
            return self._governor_integral_nm + p.governor_kp_nm_per_rad_s * error
        if mode == EngineOverrideMode.TORQUE_CONTROL:
            demand = torque_request_nm
        elif mode == EngineOverrideMode.SPEED_TORQUE_LIMIT_CONTROL:
            demand = min(self.driver_demand_torque_nm, torque_request_nm)
        else:
            demand = self.driver_demand_torque_nm
        # Idle governor: a PI floor on the demand that holds the idle speed.
        error = p.idle_speed_rpm / RPM_PER_RAD_S - omega_rad_s
        floor = self._idle_integral_nm + p.governor_kp_nm_per_rad_s * error
        if floor > demand or error > 0.0:
            integral = self._idle_integral_nm + p.governor_ki_nm_per_rad * error * dt_s
            self._idle_integral_nm = min(max(integral, 0.0), full_load_nm)
        return max(demand, floor)
