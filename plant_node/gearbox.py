"""AMT gearbox: ratios (eq. 5), input-shaft drag, and the dog clutches of the rails.

Kinematics. The input shaft (EM rotor and J_AMT) drives the countershaft and, through
it, the loose gear of every gear: gear g turns at ``omega_in / i_g``. A sleeve on the
main (output) shaft locks one loose gear to it. In gear, with rigid teeth, this is
eq. 5: ``T_AMT_out = (T_oute + T_EM - J_AMT d(omega_EM)/dt) i_AMT``. Here the teeth are
a stiff spring-damper with backlash, so the torque on the output shaft is the contact
torque :func:`dog_contact_torque_nm` and the input shaft feels ``-T / i_g``.

Dog clutch (one sleeve per rail, positions from the rail's neutral, both sides alike):

* the sleeve follows the shift finger, ``x_s = h theta / 2 pi`` (eq. 8, 9);
* moving in, the teeth meet at the engage position. If the relative speed of loose gear
  and main shaft is within the engage limit, the teeth enter, centred in the backlash;
  a residual speed closes the backlash and the teeth hit (an impact on the
  spring-damper). Above the limit the teeth butt: the tips hold the sleeve at the
  engage position (stiff axial contact) and, as the gear turns past, push it back once
  per tooth by the chamfer depth (ratcheting), until the speed difference falls within
  the limit;
* moving out, the gear is out (neutral) once the sleeve passes the disengage position;
* while in mesh, sliding the sleeve costs a spline drag plus flank friction
  ``mu |T| / r`` under load; past the engaged position there is an end stop.
"""

from __future__ import annotations

import math
from enum import IntEnum

from plant_node.params import GearboxParams

RPM_PER_RAD_S = 30.0 / math.pi


class GearState(IntEnum):
    """Engagement state of the selected rail as the gearbox sensors report it."""

    NEUTRAL = 0
    ENGAGED = 1
    BUTTING = 2


def input_drag_torque_nm(params: GearboxParams, omega_rad_s: float) -> float:
    """Drag torque on the input shaft (bearings, churning), opposing its rotation.

    :param params: gearbox parameters.
    :param omega_rad_s: input shaft speed.
    :returns: drag torque magnitude with the sign of the speed (it is subtracted).
    """
    return (
        params.drag_torque_base_nm * math.tanh(omega_rad_s / params.drag_regularization_rad_s)
        + params.drag_nm_per_rad_s * omega_rad_s
    )


def dog_contact_torque_nm(
    relative_angle_rad: float,
    relative_speed_rad_s: float,
    backlash_rad: float,
    stiffness_nm_per_rad: float,
    damping_nm_s_per_rad: float,
) -> tuple[float, float]:
    """Torque through engaged dog teeth with backlash, on the output shaft.

    The teeth touch when the relative angle (loose gear minus main shaft, zero when the
    teeth entered centred) leaves ``+-backlash``. The contact is a spring-damper that
    can only push: its torque is clipped to the sign of the penetration.

    :param relative_angle_rad: loose gear angle minus main shaft angle.
    :param relative_speed_rad_s: its time derivative.
    :param backlash_rad: free angle on each side.
    :param stiffness_nm_per_rad: contact stiffness.
    :param damping_nm_s_per_rad: contact damping.
    :returns: (total torque, spring part) in Nm.
    """
    if relative_angle_rad > backlash_rad:
        spring = stiffness_nm_per_rad * (relative_angle_rad - backlash_rad)
        return max(spring + damping_nm_s_per_rad * relative_speed_rad_s, 0.0), spring
    if relative_angle_rad < -backlash_rad:
        spring = stiffness_nm_per_rad * (relative_angle_rad + backlash_rad)
        return min(spring + damping_nm_s_per_rad * relative_speed_rad_s, 0.0), spring
    return 0.0, 0.0


def dog_contact_energy_j(
    relative_angle_rad: float, backlash_rad: float, stiffness_nm_per_rad: float
) -> float:
    """Elastic energy stored in the engaged teeth.

    :param relative_angle_rad: loose gear angle minus main shaft angle.
    :param backlash_rad: free angle on each side.
    :param stiffness_nm_per_rad: contact stiffness.
    """
    penetration = abs(relative_angle_rad) - backlash_rad
    return 0.5 * stiffness_nm_per_rad * penetration * penetration if penetration > 0.0 else 0.0


def can_engage(relative_speed_rad_s: float, limit_rad_s: float) -> bool:
    """Whether dog teeth meeting at this relative speed enter instead of butting.

    :param relative_speed_rad_s: loose gear speed minus main shaft speed.
    :param limit_rad_s: engage speed limit.
    """
    return abs(relative_speed_rad_s) <= limit_rad_s


def ratchet_block_position_m(
    engage_position_m: float, relative_angle_rad: float, teeth: int, ratchet_depth_m: float
) -> float:
    """Where butting tooth tips hold the sleeve (distance from neutral).

    The tip chamfers pass under the sleeve teeth once per tooth pitch; the sleeve is
    pushed back by up to the chamfer depth.

    :param engage_position_m: engage position (tip plane).
    :param relative_angle_rad: relative angle of loose gear and sleeve.
    :param teeth: number of dog teeth.
    :param ratchet_depth_m: chamfer depth.
    """
    return engage_position_m - ratchet_depth_m * 0.5 * (1.0 - math.cos(teeth * relative_angle_rad))


def axial_contact_force_n(
    penetration_m: float, penetration_speed_m_s: float, stiffness_n_per_m: float,
    damping_n_s_per_m: float,
) -> float:
    """Push-only axial contact (tooth tips, end stop, gate wall) against the sleeve.

    :param penetration_m: penetration into the contact (> 0 in contact).
    :param penetration_speed_m_s: its time derivative.
    :param stiffness_n_per_m: contact stiffness.
    :param damping_n_s_per_m: contact damping.
    :returns: the contact force magnitude, >= 0, that pushes the sleeve out.
    """
    if penetration_m <= 0.0:
        return 0.0
    return max(stiffness_n_per_m * penetration_m + damping_n_s_per_m * penetration_speed_m_s, 0.0)
