"""TCU step CPU time per tick over whole scenario runs, robust to a noisy machine.

Run: ``.venv/bin/python scripts/bench_tcu_tick.py [--strategy imsr] [--repeats 2]
[scenario ...]`` (default bench-accel and bench-decel). Each scenario runs in process
(:func:`dbc.runtime.run_inproc`: plant, TCU, bench, no log) ``--repeats`` times; the
TCU node measures every step itself (:attr:`tcu.node.TcuNode.step_cpu`, thread CPU
time, the figure its stats file reports). Printed: the raw figures of each run (mean,
p99, max over all ticks of all scenarios) and those of the per-tick minimum over the
repeats. The runs are deterministic (the same frames, the same QPs, OSQP's rho adapted
on a fixed iteration count), so a tick does the same work in every repeat: its
minimum drops what the machine added to one repeat (another process's cache traffic,
interrupts counted on the running thread, a collection of the garbage collector)
and keeps what the step costs.
"""

from __future__ import annotations

import argparse
import statistics
import sys
from array import array

import numpy as np

from bench.node import BenchNode
from bench.scenarios import build
from dbc import database
from dbc.runtime import run_inproc
from plant_node.config import PlantConfig
from plant_node.node import PlantNode
from tcu.node import TcuNode


def step_times(scenario: str, strategy: str) -> array:
    """Step CPU time (s) of every TCU tick of one in-process run of ``scenario``."""
    contract = database.load()
    sc = build(scenario, {})
    plant = PlantNode(contract, config=PlantConfig.from_overrides(sc.plant_settings()))
    bench = BenchNode(contract, sc, None)
    tcu = TcuNode(contract, strategy)
    run_inproc(contract, plant, [(tcu, 1), (bench, bench.period_ms)])
    return tcu.step_cpu.cpu_s


def summary(values: list[float]) -> str:
    ordered = sorted(values)
    p99 = ordered[min(len(ordered) - 1, -(-99 * len(ordered) // 100) - 1)]
    return (f"{len(ordered)} ticks: mean {statistics.fmean(ordered) * 1e3:.3f} ms, "
            f"p99 {p99 * 1e3:.3f} ms, max {ordered[-1] * 1e3:.3f} ms")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("scenarios", nargs="*", default=["bench-accel", "bench-decel"])
    ap.add_argument("--strategy", default="imsr")
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--save", metavar="FILE",
                    help="write the per-tick times of every repeat (s, one row each) as .npy, "
                         "to pair with another build's run later")
    args = ap.parse_args(argv)
    if args.repeats < 1:
        ap.error("--repeats must be at least 1")
    runs: list[list[float]] = []
    for r in range(args.repeats):
        ticks: list[float] = []
        for scenario in args.scenarios:
            ticks.extend(step_times(scenario, args.strategy))
        print(f"{args.strategy} run {r + 1} ({' + '.join(args.scenarios)}): {summary(ticks)}")
        runs.append(ticks)
    if args.save:
        np.save(args.save, np.array(runs))
    if len({len(t) for t in runs}) != 1:
        print("the repeats ran different numbers of ticks: not deterministic, no minimum")
        return 1
    print(f"{args.strategy} per-tick minimum over {args.repeats} runs: "
          f"{summary([min(v) for v in zip(*runs, strict=True)])}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
