"""Plant benchmark: CPU time per 1 ms tick and real-time factor of the plant alone.

Runs the plant in process (no bus) through a representative 4->5 upshift, driven by a
simple open-loop command profile, for each integration substep given, and prints a
table: CPU per tick of ``Plant.advance`` alone and with ``Plant.measurements``, the
real-time factor (simulated time / CPU time), and the shift's maximum jerk and friction
work, so that cost and accuracy can be read side by side.

Usage (from the repository root)::

    .venv/bin/python scripts/bench_plant.py [--repeats 7] [--substeps-us 200 100 ...]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import platform
import statistics
import time

import numpy as np
from scipy.signal import butter, filtfilt

from dbc.enums import EmMode, EngineOverrideMode
from plant_node.config import PlantConfig
from plant_node.params import IntegrationParams, PlantParams
from plant_node.plant import Plant, PlantCommands, PlantMeasurements

TICK_S = 1e-3
SHIFT_START_S = 1.0
END_S = 2.5
RATIO_5 = PlantParams().gearbox.ratio(5)


def ramp(t: float, t0: float, t1: float, a: float, b: float) -> float:
    """Linear ramp from a at t0 to b at t1, held outside."""
    if t <= t0:
        return a
    if t >= t1:
        return b
    return a + (b - a) * (t - t0) / (t1 - t0)


def commands_at(t: float, m: PlantMeasurements) -> PlantCommands:
    """Open-loop 4->5 upshift with 800 Nm engine and 200 Nm EM torque before and after.

    Unload at 1.0 s, pickup at 1.12 s (-24 V for 37 ms), speed synchronization by the
    EM's speed mode and rail change at 1.165 s, engage at 1.225 s (-24 V for 36 ms),
    torque recovery by a clutch ramp from 1.265 s.
    """
    t0 = SHIFT_START_S
    t1, t2 = t0 + 0.12, t0 + 0.165
    t3, t3e = t2 + 0.06, t2 + 0.1
    engine_mode, engine_torque, engine_speed = (
        EngineOverrideMode.TORQUE_CONTROL, ramp(t, 0.0, 0.3, 0.0, 800.0), 0.0,
    )
    em_mode, em_torque, em_speed = EmMode.TORQUE, ramp(t, 0.0, 0.3, 0.0, 200.0), 0.0
    force, voltage, rail = 90_000.0, 0.0, 2
    if t >= t0:
        engine_torque = ramp(t, t0, t0 + 0.08, 800.0, 0.0)
        em_torque = ramp(t, t0, t0 + 0.08, 200.0, 0.0)
        force = ramp(t, t0 + 0.08, t1, 90_000.0, 0.0)
    if t1 <= t < t1 + 0.037:
        voltage = -24.0
    elif t1 + 0.037 <= t < t1 + 0.039:
        voltage = 24.0
    if t >= t2:
        rail = 3
        target = RATIO_5 * m.gearbox_output_speed_rpm
        em_mode, em_speed = EmMode.SPEED, target
        engine_mode, engine_speed = EngineOverrideMode.SPEED_CONTROL, target
    if t3 <= t < t3 + 0.036:
        voltage = -24.0
    if t >= t3e:
        em_mode, em_torque = EmMode.TORQUE, ramp(t, t3e, t3e + 0.2, 0.0, 200.0)
        force = ramp(t, t3e, t3e + 0.25, 0.0, 90_000.0)
        if t >= t3e + 0.15:
            engine_mode = EngineOverrideMode.TORQUE_CONTROL
            engine_torque = ramp(t, t3e + 0.15, t3e + 0.35, 0.0, 800.0)
    return PlantCommands(
        engine_override_mode=engine_mode, engine_torque_request_nm=engine_torque,
        engine_speed_request_rpm=engine_speed, em_mode=em_mode, em_torque_request_nm=em_torque,
        em_speed_request_rpm=em_speed, clutch_force_request_n=force,
        shift_motor_voltage_v=voltage, shift_actuator_enable=True, shift_rail=rail,
    )


def shift_metrics(rows: list[PlantMeasurements]) -> tuple[float, float]:
    """Maximum jerk (m/s^3, docs/design.md section 8) and friction work (J) of the shift."""
    t = np.array([r.time_s for r in rows])
    accel = np.array([r.vehicle_acceleration_m_s2 for r in rows])
    b, a = butter(2, 10.0, fs=1.0 / TICK_S)
    jerk = np.gradient(filtfilt(b, a, accel), TICK_S)[t >= SHIFT_START_S]
    start = next(r for r in rows if r.time_s >= SHIFT_START_S)
    return (
        float(jerk[np.argmax(np.abs(jerk))]),
        rows[-1].clutch_friction_work_j - start.clutch_friction_work_j,
    )


def bench(substep_s: float, repeats: int) -> dict[str, float]:
    """Time one substep setting; the commands are recorded once, then replayed."""
    params = dataclasses.replace(PlantParams(), integration=IntegrationParams(substep_s=substep_s))
    ticks = round(END_S / TICK_S)
    plant = Plant(params, PlantConfig())
    m = plant.measurements()
    rows, commands = [m], []
    for k in range(ticks):
        c = commands_at(k * TICK_S, m)
        commands.append(c)
        plant.advance(c, TICK_S)
        m = plant.measurements()
        rows.append(m)
    jerk, work = shift_metrics(rows)

    advance_us, total_us = [], []
    for _ in range(repeats):
        plant = Plant(params, PlantConfig())
        start = time.process_time()
        for c in commands:
            plant.advance(c, TICK_S)
        advance_us.append((time.process_time() - start) / ticks * 1e6)
        plant = Plant(params, PlantConfig())
        start = time.process_time()
        for c in commands:
            plant.advance(c, TICK_S)
            plant.measurements()
        total_us.append((time.process_time() - start) / ticks * 1e6)
    total = statistics.median(total_us)
    return {
        "advance_us": statistics.median(advance_us),
        "total_us": total,
        "total_min_us": min(total_us),
        "rtf": TICK_S * 1e6 / total,
        "jerk": jerk,
        "work": work,
    }


def cpu_model() -> str:
    """CPU model name as lscpu reports it (from /proc/cpuinfo)."""
    try:
        with open("/proc/cpuinfo", encoding="ascii", errors="replace") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7, help="timed runs per setting")
    parser.add_argument(
        "--substeps-us", type=float, nargs="+",
        default=[PlantParams().integration.substep_s * 1e6, 100.0, 500.0, 1000.0],
        help="integration substeps to compare, microseconds",
    )
    args = parser.parse_args()
    print(f"machine: {cpu_model()}, {os.cpu_count()} CPUs, Python {platform.python_version()}")
    print(f"scenario: open-loop 4->5 upshift, {END_S} s simulated, {round(END_S / TICK_S)} ticks")
    print()
    print(f"CPU time per tick: median (min) of {args.repeats} runs; RTF from the median")
    print()
    print("| substep us | substeps/tick | advance us/tick | advance + measurements us/tick "
          "| RTF | max jerk m/s^3 | friction work J |")
    print("|---|---|---|---|---|---|---|")
    for substep_us in args.substeps_us:
        r = bench(substep_us * 1e-6, args.repeats)
        print(
            f"| {substep_us:g} | {round(1000 / substep_us)} | {r['advance_us']:.1f} "
            f"| {r['total_us']:.1f} ({r['total_min_us']:.1f}) | {r['rtf']:.1f}x "
            f"| {r['jerk']:.3f} | {r['work']:.2f} |"
        )


if __name__ == "__main__":
    main()
