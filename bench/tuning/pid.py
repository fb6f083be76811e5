"""Repeatable tuning of the ``pid`` strategy's two loops (``python -m bench.tuning.pid``,
``bench tune pid``).

The procedure is the one the IMSR observer gains get (:mod:`bench.tuning.eso`: the same
optimizer, seed handling and budget, :mod:`bench.tuning.budget`), so that the
comparison of the strategies is fair:

* optimizer: :func:`bench.tuning.budget.evolve` under
  :data:`~bench.tuning.budget.BUDGET`; the result is rounded to three significant
  digits, which is what :class:`tcu.params.PidCalibration` ships;
* experiments: the plant emulator in process (nominal :class:`PlantParams`, no
  noise), driven by the very phase controllers of :mod:`tcu.strategies.pid` with the
  bus's timing: commands held over their DBC cycle (SAC_CMD 1 ms, MG1_CMD 5 ms),
  feedback refreshed on its cycle (EMT_SENS1 1 ms, EMT_SENS2 and MG1_STAT 5 ms) and
  quantized to the DBC resolution of the signals the loops use;
* position loop (pickup and engage): from 4th gear (motor at +10.05 rad) to neutral
  (120 ms), then back into 4th (100 ms), the input shaft held at the gear's speed by
  the inverter's own speed mode (the test set-up, not the controller under test).
  Cost: the ITAE ``sum t |theta_ref - theta| dt`` of each move (t from the move's
  start, theta_ref the rate-limited reference the loop tracks), plus 1 per 0.1 rad of
  final error beyond 0.1 rad;
* speed loop (synchronization): a 4->5 upshift at 45 km/h and a 5->4 downshift at
  38 km/h, each from the moment the sleeve is out of gear (moved there by a fixed
  voltage profile), 200 ms. Cost: the ITAE of the speed at the dog teeth,
  ``sum t |n_in / i_target - n_out| dt`` in rpm s^2, summed over both shifts.

Command and budget: ``python -m bench.tuning.pid`` (both loops; ``--loop position`` or
``--loop speed`` for one) runs 25 generations of 10 x 3 = 30 candidates, 780 cost
evaluations per loop, about 30 s of CPU for both on the build machine; ``--check``
reruns it and fails unless the result equals the gains in :mod:`tcu.params`.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from bench.tuning.budget import (
    BUDGET,
    TuningBudget,
    add_budget_arguments,
    budget_from_arguments,
    evolve,
    round_significant,
)
from dbc import database
from dbc.enums import EmMode
from plant_node.config import PlantConfig
from plant_node.params import PlantParams
from plant_node.plant import Plant, PlantCommands, PlantMeasurements
from tcu.params import PidGains, TcuParams
from tcu.signals import ActuatorCommands, PhaseInputs, ShiftContext, TcuInputs, TorqueSplit
from tcu.strategies.pid import PositionPid, SpeedPid, SpeedSyncPid

TICK_S = 1e-3

#: Search ranges: (kp, ki, kd) of the position loop in V/rad, V/(rad s), V s/rad.
POSITION_BOUNDS = ((0.5, 30.0), (0.0, 300.0), (0.0, 0.1))
#: Search ranges: (kp, ki, kd) of the speed loop in Nm s/rad, Nm/rad, Nm s^2/rad.
SPEED_BOUNDS = ((1.0, 80.0), (0.0, 2000.0), (0.0, 0.5))

_CONTRACT = database.load()


def _cycle_ms(name: str) -> int:
    return _CONTRACT.message(name).cycle_ms


def _tcu_inputs(m: PlantMeasurements, slow: PlantMeasurements) -> TcuInputs:
    """TcuInputs as the loops see them: EMT_SENS1 from ``m`` (1 ms), the 5 ms messages
    from ``slow`` (the last sample on their cycle)."""
    return TcuInputs(
        em_speed_rpm=round(slow.em_speed_rpm * 8) / 8,
        em_torque_nm=slow.em_torque_nm,
        shift_motor_angle_rad=round(m.shift_motor_angle_rad, 3),
        shift_motor_speed_rad_s=round(m.shift_motor_speed_rad_s, 2),
        input_shaft_speed_rpm=round(slow.gearbox_input_speed_rpm * 8) / 8,
        output_shaft_speed_rpm=round(slow.gearbox_output_speed_rpm * 8) / 8,
        sleeve_position_mm=round(slow.sleeve_position_mm, 3),
        gear_code=slow.engaged_gear,
        battery_charge_limit_w=slow.battery_charge_limit_w,
        battery_discharge_limit_w=slow.battery_discharge_limit_w,
        battery_soc_pct=slow.battery_soc * 100.0,
        engine_valid=True,
        em_valid=True,
        clutch_valid=True,
        actuator_valid=True,
        gearbox_valid=True,
    )


def _phase_inputs(tcu: TcuInputs, target_gear: int, now_ms: int) -> PhaseInputs:
    return PhaseInputs(
        tcu=tcu,
        context=ShiftContext(1, 0, target_gear, 0, False),
        targets=TorqueSplit(),
        previous=ActuatorCommands(),
        phase_start_ms=0,
        now_ms=now_ms,
        dt_s=TICK_S,
    )


def _position_move(
    plant: Plant,
    loop: PositionPid,
    target_rad: float,
    ticks: int,
    hold_ratio: float,
) -> float:
    """One move of the position experiment; returns its cost."""
    m = plant.measurements()
    loop.reset(round(m.shift_motor_angle_rad, 3), target_rad)
    itae = 0.0
    for k in range(ticks):
        angle = round(m.shift_motor_angle_rad, 3)
        voltage = loop.voltage_v(angle, TICK_S)
        itae += k * TICK_S * abs(loop.reference.value - m.shift_motor_angle_rad) * TICK_S
        plant.advance(
            PlantCommands(
                em_mode=EmMode.SPEED,
                em_speed_request_rpm=hold_ratio * m.gearbox_output_speed_rpm,
                shift_motor_voltage_v=voltage,
                shift_actuator_enable=True,
                shift_rail=2,
            ),
            TICK_S,
        )
        m = plant.measurements()
    final_error = abs(m.shift_motor_angle_rad - target_rad)
    return itae + max(final_error - 0.1, 0.0) * 10.0


def position_cost(gains: PidGains, params: TcuParams | None = None) -> float:
    """Cost of position-loop gains on the pickup/engage experiment (module docstring).

    :param gains: candidate gains.
    :param params: TCU parameters (defaults if ``None``).
    """
    p = params or TcuParams()
    loop = PositionPid(p, gains)
    plant = Plant(PlantParams(), PlantConfig(gear=4, vehicle_speed_kmh=45.0, engine_on=False))
    engaged = p.plant.sleeve.angle_rad(p.plant.sleeve.engaged_position_mm)
    ratio = p.plant.gearbox.ratio(4)
    cost = _position_move(plant, loop, 0.0, 120, ratio)
    return cost + _position_move(plant, loop, engaged, 100, ratio)


def _to_neutral(plant: Plant, rail: int) -> PlantMeasurements:
    """Move the sleeve out of gear with a fixed 24 V profile (experiment set-up)."""
    m = plant.measurements()
    side = 1.0 if m.shift_motor_angle_rad > 0.0 else -1.0
    for _ in range(200):
        if m.engaged_gear == 0 and abs(m.sleeve_position_mm) < 1.0:
            break
        plant.advance(
            PlantCommands(shift_motor_voltage_v=-side * 24.0, shift_actuator_enable=True,
                          shift_rail=rail),
            TICK_S,
        )
        m = plant.measurements()
    return m


def _sync_run(gains: PidGains, params: TcuParams, source: int, target: int, kmh: float) -> float:
    loop = SpeedSyncPid(SpeedPid(params, gains))
    plant = Plant(PlantParams(), PlantConfig(gear=source, vehicle_speed_kmh=kmh, engine_on=False))
    m = _to_neutral(plant, params.plant.gearbox.rail_of(source))
    ratio = params.plant.gearbox.ratio(target)
    slow = m
    torque = 0.0
    em_cycle, sens_cycle = _cycle_ms("MG1_CMD"), _cycle_ms("EMT_SENS2")
    itae = 0.0
    for k in range(200):
        if k % sens_cycle == 0:
            slow = m
        inputs = _phase_inputs(_tcu_inputs(m, slow), target, k)
        if k == 0:
            loop.reset(inputs)
        command = loop.update(inputs).em_torque_request_nm
        if k % em_cycle == 0:
            torque = round(command, 1)
        itae += k * TICK_S * abs(m.gearbox_input_speed_rpm / ratio - m.gearbox_output_speed_rpm)
        plant.advance(PlantCommands(em_mode=EmMode.TORQUE, em_torque_request_nm=torque),
                      TICK_S)
        m = plant.measurements()
    return itae * TICK_S


def speed_cost(gains: PidGains, params: TcuParams | None = None) -> float:
    """Cost of speed-loop gains on the synchronization experiments (module docstring).

    :param gains: candidate gains.
    :param params: TCU parameters (defaults if ``None``).
    """
    p = params or TcuParams()
    return _sync_run(gains, p, 4, 5, 45.0) + _sync_run(gains, p, 5, 4, 38.0)


@dataclass(frozen=True, slots=True)
class LoopSpec:
    """What to tune: the cost, the ranges, the fixed derivative filter, the shipped
    gains."""

    name: str
    cost: Callable[[PidGains], float]
    bounds: tuple[tuple[float, float], ...]
    shipped: PidGains


def loops(params: TcuParams | None = None) -> dict[str, LoopSpec]:
    """The two loops of ``pid``.

    :param params: TCU parameters (defaults if ``None``).
    """
    p = params or TcuParams()
    return {
        "position": LoopSpec("position", lambda g: position_cost(g, p), POSITION_BOUNDS,
                             p.pid.position),
        "speed": LoopSpec("speed", lambda g: speed_cost(g, p), SPEED_BOUNDS, p.pid.speed),
    }


def tune(spec: LoopSpec, budget: TuningBudget = BUDGET) -> tuple[PidGains, float]:
    """Run the optimizer on one loop.

    :param spec: the loop.
    :param budget: optimizer settings.
    :returns: the gains rounded to three significant digits, and their cost.
    """
    base = spec.shipped

    def gains_of(x: np.ndarray) -> PidGains:
        return replace(base, kp=float(x[0]), ki=float(x[1]), kd=float(x[2]))

    best = evolve(lambda x: spec.cost(gains_of(x)), spec.bounds, budget)
    rounded = PidGains(
        kp=round_significant(float(best[0])),
        ki=round_significant(float(best[1])),
        kd=round_significant(float(best[2])),
        derivative_filter_s=base.derivative_filter_s,
    )
    return rounded, spec.cost(rounded)


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: tune, print the gains, optionally check them against tcu.params.

    :param argv: arguments (default: ``sys.argv``).
    """
    parser = argparse.ArgumentParser(
        prog="bench tune pid", description="Repeatable tuning of the pid strategy."
    )
    parser.add_argument("--loop", choices=("position", "speed", "both"), default="both")
    add_budget_arguments(parser)
    parser.add_argument("--check", action="store_true",
                        help="fail unless the result equals the gains in tcu.params")
    args = parser.parse_args(argv)
    budget = budget_from_arguments(args)
    specs = loops()
    names = ("position", "speed") if args.loop == "both" else (args.loop,)
    status = 0
    for name in names:
        spec = specs[name]
        gains, cost = tune(spec, budget)
        shipped_cost = spec.cost(spec.shipped)
        sys.stdout.write(
            f"{name}: kp={gains.kp} ki={gains.ki} kd={gains.kd} cost={cost:.6g} "
            f"(shipped kp={spec.shipped.kp} ki={spec.shipped.ki} kd={spec.shipped.kd} "
            f"cost={shipped_cost:.6g})\n"
        )
        if args.check and (gains.kp, gains.ki, gains.kd) != (
            spec.shipped.kp, spec.shipped.ki, spec.shipped.kd
        ):
            sys.stderr.write(f"{name}: tuned gains differ from tcu.params\n")
            status = 1
    return status


if __name__ == "__main__":
    sys.exit(main())
