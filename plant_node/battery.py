"""High-voltage battery: state of charge, terminal voltage and power limits.

An internal-resistance (R_int) model: ``V = OCV(SOC) - R I`` with a linear OCV, SOC
from the integrated current, and power limits that are the smaller of the pack's rated
power (derated linearly near empty and full) and what keeps the terminal voltage in its
window.
"""

from __future__ import annotations

import math

from plant_node.params import BatteryParams


class Battery:
    """Battery state, advanced once per tick.

    :param params: battery parameters.
    :param soc: initial state of charge, 0..1.
    """

    __slots__ = (
        "charge_limit_w",
        "current_a",
        "discharge_limit_w",
        "params",
        "soc",
        "voltage_v",
    )

    def __init__(self, params: BatteryParams, soc: float) -> None:
        self.params = params
        self.soc = soc
        self.current_a = 0.0
        self.voltage_v = self.open_circuit_voltage_v()
        self.discharge_limit_w = 0.0
        self.charge_limit_w = 0.0
        self._update_limits()

    def open_circuit_voltage_v(self) -> float:
        """Open-circuit voltage at the present SOC."""
        p = self.params
        return p.open_circuit_voltage_empty_v + self.soc * (
            p.open_circuit_voltage_full_v - p.open_circuit_voltage_empty_v
        )

    def update(self, power_w: float, dt_s: float) -> None:
        """Draw a DC power for one tick (negative: charging).

        Solves ``P = V I = (OCV - R I) I`` for the current; a power beyond what the
        pack can deliver is capped at its maximum-power point.

        :param power_w: DC power drawn by the loads.
        :param dt_s: tick length.
        """
        p = self.params
        ocv = self.open_circuit_voltage_v()
        r = p.internal_resistance_ohm
        discriminant = ocv * ocv - 4.0 * r * power_w
        current = (ocv - math.sqrt(max(discriminant, 0.0))) / (2.0 * r)
        self.current_a = current
        self.voltage_v = ocv - r * current
        self.soc = min(max(self.soc - current * dt_s / (3600.0 * p.capacity_ah), 0.0), 1.0)
        self._update_limits()

    def _update_limits(self) -> None:
        p = self.params
        ocv = self.open_circuit_voltage_v()
        r = p.internal_resistance_ohm
        soc = self.soc
        derate = min(max((soc - p.soc_min) / (p.soc_discharge_derate_start - p.soc_min), 0.0), 1.0)
        voltage_limited = p.min_voltage_v * max(ocv - p.min_voltage_v, 0.0) / r
        self.discharge_limit_w = min(p.max_discharge_power_w * derate, voltage_limited)
        derate = min(max((p.soc_max - soc) / (p.soc_max - p.soc_charge_derate_start), 0.0), 1.0)
        voltage_limited = p.max_voltage_v * max(p.max_voltage_v - ocv, 0.0) / r
        self.charge_limit_w = min(p.max_charge_power_w * derate, voltage_limited)
