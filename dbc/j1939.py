"""J1939 conventions the nodes share beyond the DBC's scalings.

Engine torques travel as percent of the engine reference torque (SPN 544, the
DBC's ``EngReferenceTorque`` node attribute) in two signals: a 1 % part with
offset -125 % (SPN 518 in TSC1, SPN 513 in EEC1) and a 0.125 % part of 0 to
0.875 % that is always added (SPN 4191, SPN 4154).
"""

from __future__ import annotations


def percent_torque_nm(whole_pct: float, fraction_pct: float, reference_nm: float) -> float:
    """Torque, Nm, from its 1 % part and its 0.125 % part."""
    return (whole_pct + fraction_pct) * reference_nm / 100.0


def split_percent_torque(torque_nm: float, reference_nm: float) -> tuple[float, float]:
    """Torque as (1 % part, 0.125 % part): rounded to 0.125 %, the fraction 0..0.875 %
    (for a negative torque the whole part is floored: -0.4 % -> (-1, 0.625))."""
    eighths = round(torque_nm / reference_nm * 100.0 * 8.0)
    whole, frac = divmod(eighths, 8)
    return float(whole), frac / 8.0
