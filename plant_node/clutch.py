"""Wet multi-plate clutch: eq. 3 and 4, stick-slip, and the hydraulic normal force.

Torque capacity (eq. 3 kinetic, eq. 4 static)::

    T_cl     = 2/3 (R1^3 - R2^3) / (R1^2 - R2^2) z mu_k F_cl sign(omega_e - omega_EM)
    T_cl,max = 2/3 (R1^3 - R2^3) / (R1^2 - R2^2) z mu_0 F_cl

Sign convention of this project: the clutch torque is positive when it drives the
EM side (engine side faster); the paper writes the same torque as acting on the
engine, hence its sign(omega_EM - omega_e).

Stick-slip follows Karnopp's method (D. Karnopp, "Computer simulation of stick-slip
friction in mechanical dynamic systems", ASME J. Dyn. Syst. Meas. Control 107, 1985):
while locked, both sides share one speed and the clutch carries whatever torque that
needs (:func:`locked_clutch_torque_nm`); when that torque exceeds the static capacity,
the clutch breaks away and slips with the kinetic torque; a slipping clutch locks again
when its slip speed crosses zero and the torque needed to stay locked is within the
static capacity. A viscous drag acts while slipping (open wet clutches drag a little).
"""

from __future__ import annotations

import math
from collections import deque

from dbc.enums import ClutchMode
from plant_node.params import ClutchParams

#: Below this kinetic capacity (160 N of normal force, about the return-spring preload
#: at the kiss point) the clutch ECU reports the clutch open, Nm.
OPEN_CAPACITY_NM = 5.0


def kinetic_capacity_nm(params: ClutchParams, normal_force_n: float) -> float:
    """Sliding torque of eq. 3 (magnitude) for a normal force.

    :param params: clutch parameters.
    :param normal_force_n: normal force on the plates, >= 0.
    """
    return params.torque_per_newton_kinetic * normal_force_n


def static_capacity_nm(params: ClutchParams, normal_force_n: float) -> float:
    """Largest torque of a locked clutch, eq. 4.

    :param params: clutch parameters.
    :param normal_force_n: normal force on the plates, >= 0.
    """
    return params.torque_per_newton_static * normal_force_n


def slipping_clutch_torque_nm(
    slip_speed_rad_s: float, kinetic_capacity: float, drag_nm_per_rad_s: float
) -> float:
    """Torque of a slipping clutch on the EM side (eq. 3 plus viscous drag).

    :param slip_speed_rad_s: engine speed minus EM-side speed.
    :param kinetic_capacity: kinetic capacity, Nm.
    :param drag_nm_per_rad_s: viscous drag coefficient.
    """
    if slip_speed_rad_s == 0.0:
        return 0.0
    return math.copysign(kinetic_capacity, slip_speed_rad_s) + drag_nm_per_rad_s * slip_speed_rad_s


def locked_clutch_torque_nm(
    engine_torque_nm: float,
    input_side_torque_nm: float,
    engine_inertia_kg_m2: float,
    input_inertia_kg_m2: float,
) -> tuple[float, float]:
    """Common acceleration and transmitted torque of a locked clutch.

    With both sides locked, ``(J_e + J_in) alpha = T_e + T_in``; the clutch carries
    ``T_cl = T_e - J_e alpha`` from the engine to the EM side.

    :param engine_torque_nm: torque on the engine side (brake torque of the engine).
    :param input_side_torque_nm: sum of the other torques on the EM side.
    :param engine_inertia_kg_m2: engine-side inertia.
    :param input_inertia_kg_m2: EM-side inertia.
    :returns: (common acceleration rad/s^2, clutch torque Nm).
    """
    alpha = (engine_torque_nm + input_side_torque_nm) / (
        engine_inertia_kg_m2 + input_inertia_kg_m2
    )
    return alpha, engine_torque_nm - engine_inertia_kg_m2 * alpha


class ClutchActuator:
    """Hydraulic actuation of the normal force: dead time, then a first-order lag.

    :param params: clutch parameters.
    :param normal_force_n: initial normal force.
    """

    __slots__ = ("_line", "normal_force_mean_n", "normal_force_n", "params")

    def __init__(self, params: ClutchParams, normal_force_n: float = 0.0) -> None:
        self.params = params
        self.normal_force_n = normal_force_n
        self.normal_force_mean_n = normal_force_n
        self._line: deque[float] = deque()

    def update(
        self, mode: ClutchMode, force_request_n: float, capacity_request_nm: float, dt_s: float
    ) -> None:
        """Advance the normal force by one tick.

        In capacity mode the clutch ECU converts the requested torque with its nominal
        kinetic coefficient (eq. 3); open, it requests no force. Sets
        :attr:`normal_force_mean_n` (applied over the tick) and :attr:`normal_force_n` (at
        its end).

        :param mode: open, force or capacity request.
        :param force_request_n: requested normal force.
        :param capacity_request_nm: requested kinetic torque capacity.
        :param dt_s: tick length.
        """
        p = self.params
        if mode == ClutchMode.CAPACITY_CONTROL:
            request = capacity_request_nm / p.torque_per_newton_kinetic
        elif mode == ClutchMode.FORCE_CONTROL:
            request = force_request_n
        else:  # open: the normally open clutch is released
            request = 0.0
        request = min(max(request, 0.0), p.max_normal_force_n)
        dead_ticks = round(p.dead_time_s / dt_s)
        line = self._line
        if not line:
            line.extend([self.normal_force_n] * dead_ticks)
        line.append(request)
        while len(line) > dead_ticks + 1:
            line.popleft()
        goal = line[0]
        decay = math.exp(-dt_s / p.force_lag_s)
        start = self.normal_force_n
        self.normal_force_n = goal + (start - goal) * decay
        self.normal_force_mean_n = goal + (start - goal) * p.force_lag_s / dt_s * (1.0 - decay)
