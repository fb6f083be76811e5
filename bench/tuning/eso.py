"""Repeatable tuning of the IMSR observer gains (``python -m bench.tuning.eso``,
``bench tune eso``).

Same optimizer, seed handling and budget as the pid baseline
(:func:`bench.tuning.budget.evolve` under :data:`bench.tuning.budget.BUDGET`) and the
same experiment as its position loop
(:func:`bench.tuning.pid.position_cost`: from 4th gear to neutral in 120 ms, then back
into 4th in 100 ms, nominal plant, no noise, the angle quantized as EMT_SENS1 carries
it), run with the SMC-ADRC loop of :mod:`tcu.imsr.smc_adrc`.

Cost: the ITAE of eq. 21 of the observer error, ``sum t (|z1 - theta| + |z2 -
omega| / Ns) dt`` over both moves (t from each move's start; theta, omega the plant's
true angle and speed; the speed error scaled by the surface's time constant 1/Ns so
both terms are in rad), plus the pid tuning's penalty of 1 per 0.1 rad of final tracking
error beyond 0.1 rad. The gains are searched as log10 values (they span five decades)
and rounded to three significant digits, which :class:`tcu.imsr_params.EsoGains`
ships.

Command: ``python -m bench.tuning.eso`` (25 generations of 10 x 4 = 40 candidates, 1040
cost evaluations); ``--check`` fails unless the result equals the shipped gains.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from bench.tuning.budget import (
    BUDGET,
    TuningBudget,
    add_budget_arguments,
    budget_from_arguments,
    evolve,
    round_significant,
)
from bench.tuning.pid import TICK_S
from dbc.enums import EmMode
from plant_node.config import PlantConfig
from plant_node.params import PlantParams
from plant_node.plant import Plant, PlantCommands
from tcu.imsr.smc_adrc import PositionSmcAdrc
from tcu.imsr_params import EsoGains, ImsrParams
from tcu.params import TcuParams

#: Search ranges of log10(beta01..beta04).
LOG_BOUNDS = ((2.0, 4.0), (4.0, 7.0), (6.0, 10.0), (7.0, 12.0))


def _move(plant: Plant, loop: PositionSmcAdrc, target_rad: float, ticks: int,
          hold_ratio: float) -> tuple[float, float]:
    """One move; returns (observer ITAE, tracking ITAE + final-error penalty)."""
    m = plant.measurements()
    loop.reset(round(m.shift_motor_angle_rad, 3), target_rad)
    inv_ns = 1.0 / loop.smc.ns_rad_s
    itae_eso = itae_track = 0.0
    for k in range(ticks):
        voltage = loop.voltage_v(round(m.shift_motor_angle_rad, 3), TICK_S)
        t = k * TICK_S
        eso = loop.eso
        itae_eso += t * (abs(eso.z1 - m.shift_motor_angle_rad)
                         + abs(eso.z2 - m.shift_motor_speed_rad_s) * inv_ns) * TICK_S
        itae_track += t * abs(loop.reference.value - m.shift_motor_angle_rad) * TICK_S
        plant.advance(
            PlantCommands(
                em_mode=EmMode.SPEED,
                em_speed_request_rpm=hold_ratio * m.gearbox_output_speed_rpm,
                shift_motor_voltage_v=round(voltage, 2),
                shift_actuator_enable=True,
                shift_rail=2,
            ),
            TICK_S,
        )
        m = plant.measurements()
    penalty = max(abs(m.shift_motor_angle_rad - target_rad) - 0.1, 0.0) * 10.0
    return itae_eso + penalty, itae_track + penalty


def experiment(gains: EsoGains, params: TcuParams | None = None,
               imsr: ImsrParams | None = None) -> tuple[float, float]:
    """Run the pickup/engage experiment; returns (eq. 21 cost, tracking cost).

    :param gains: observer gains.
    :param params: TCU parameters (defaults if ``None``).
    :param imsr: IMSR parameters (defaults if ``None``).
    """
    p = params or TcuParams()
    loop = PositionSmcAdrc(p, imsr, gains)
    plant = Plant(PlantParams(), PlantConfig(gear=4, vehicle_speed_kmh=45.0, engine_on=False))
    engaged = p.plant.sleeve.angle_rad(p.plant.sleeve.engaged_position_mm)
    ratio = p.plant.gearbox.ratio(4)
    a = _move(plant, loop, 0.0, 120, ratio)
    b = _move(plant, loop, engaged, 100, ratio)
    return a[0] + b[0], a[1] + b[1]


def eso_cost(gains: EsoGains) -> float:
    """The tuned cost (eq. 21 ITAE of the observer error plus the final-error penalty).

    :param gains: candidate gains.
    """
    cost = experiment(gains)[0]
    return cost if np.isfinite(cost) else 1e9


def tune(budget: TuningBudget = BUDGET, base: EsoGains | None = None) -> tuple[EsoGains, float]:
    """Run the optimizer on the observer gains.

    :param budget: optimizer settings (the shared budget by default).
    :param base: fixed settings (fal, substeps) of the candidates.
    :returns: the gains rounded to three significant digits, and their cost.
    """
    b = base or EsoGains()

    def gains_of(x: np.ndarray) -> EsoGains:
        v = [float(10.0**xi) for xi in x]
        return replace(b, beta01=v[0], beta02=v[1], beta03=v[2], beta04=v[3])

    best = gains_of(evolve(lambda x: eso_cost(gains_of(x)), LOG_BOUNDS, budget))
    rounded = replace(
        best,
        beta01=round_significant(best.beta01),
        beta02=round_significant(best.beta02),
        beta03=round_significant(best.beta03),
        beta04=round_significant(best.beta04),
    )
    return rounded, eso_cost(rounded)


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: tune the observer gains, print them, optionally check them.

    :param argv: arguments (default: ``sys.argv``).
    """
    parser = argparse.ArgumentParser(
        prog="bench tune eso", description="Repeatable tuning of the IMSR ESO gains."
    )
    add_budget_arguments(parser)
    parser.add_argument("--check", action="store_true",
                        help="fail unless the result equals the gains in tcu.imsr_params")
    args = parser.parse_args(argv)
    budget = budget_from_arguments(args)
    shipped = EsoGains()
    gains, cost = tune(budget)
    shipped_cost = eso_cost(shipped)
    sys.stdout.write(
        f"eso: beta01={gains.beta01} beta02={gains.beta02} beta03={gains.beta03} "
        f"beta04={gains.beta04} cost={cost:.6g} tracking={experiment(gains)[1]:.6g} "
        f"(shipped cost={shipped_cost:.6g})\n"
    )
    if args.check and (gains.beta01, gains.beta02, gains.beta03, gains.beta04) != (
        shipped.beta01, shipped.beta02, shipped.beta03, shipped.beta04
    ):
        sys.stderr.write("eso: tuned gains differ from tcu.imsr_params\n")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
