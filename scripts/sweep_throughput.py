#!/usr/bin/env python3
"""Throughput of ``bench sweep``: shifts per minute with 1 worker, the local pool on
all cores, and a Dask LocalCluster of the same size, over the same rows, in one run.

    .venv/bin/python scripts/sweep_throughput.py [--rows 24] [--workers N]

The rows are sim1 4->5 upshifts (one shift each) over sampled masses and grades, for
every strategy. Each executor's wall time runs from its creation (the pool's
forkserver importing the bench, the cluster's start) to its last row, so the figure
is what a user waits for; the time to the first row is given apart. The three
executors must give the same rows (checked). The machine may be shared: its load
average is printed with each round; compare figures within one run only. The CPU
time of each row (its worker process's, every thread) shows what a shared machine
hides: a row that costs the same CPU in every executor, and the share of the
workers' wall time the rows got (on a machine where the kernel shares the cores
per session, ``sched_autogroup``, more workers get no more of them).
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

from bench.sweep.executors import DaskExecutor, Executor, PoolExecutor, SerialExecutor
from bench.sweep.plan import Plan
from bench.sweep.runner import RowOutcome


def _cpu() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def _measure(
    factory: Callable[[], Executor], plan: Plan
) -> tuple[float, float, list[RowOutcome]]:
    t0 = time.perf_counter()
    executor = factory()
    first: float | None = None
    outcomes: list[RowOutcome] = []
    with executor:
        for outcome in executor.results(plan.rows):
            if first is None:
                first = time.perf_counter() - t0
            outcomes.append(outcome)
    return time.perf_counter() - t0, first or 0.0, outcomes


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", type=int, default=24, help="rows (a multiple of 3)")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--no-dask", action="store_true")
    parser.add_argument("--repeat", type=int, default=1,
                        help="rounds of every executor, interleaved (the table: medians)")
    args = parser.parse_args()
    plan = Plan(scenarios=("sim1",), strategies=("none", "pid", "imsr"),
                vary=(("mass_kg", (9000.0, 40000.0)), ("grade_deg", (-4.0, 4.0))),
                samples=max(args.rows // 3, 1), seed=1)
    n = args.workers
    print(f"machine: {platform.node()}, {_cpu()}, {os.cpu_count()} CPUs, Python "
          f"{platform.python_version()}; load average before {os.getloadavg()}")
    print(f"command: {' '.join([sys.executable, *sys.argv])}")
    print(f"rows: {len(plan.rows)} (sim1 x none/pid/imsr, masses 9-40 t, grades -4..4 deg)")
    cases: list[tuple[str, int, Callable[[], Executor]]] = [
        ("1 worker (this process)", 1, SerialExecutor),
        (f"local pool, {n} workers", n, lambda: PoolExecutor(n)),
    ]
    if not args.no_dask:
        cases.append((f"Dask LocalCluster, {n} workers", n, lambda: DaskExecutor(None, n)))
    runs: dict[str, list[tuple[float, float, int]]] = {label: [] for label, _, _ in cases}
    cpu: dict[str, list[float]] = {label: [] for label, _, _ in cases}
    reference: list[tuple[int, bool, tuple[dict[str, object], ...]]] | None = None
    same = True
    for round_ in range(1, args.repeat + 1):
        for label, _, factory in cases:  # interleaved: a change of load hits every case
            wall, first, outcomes = _measure(factory, plan)
            shifts = sum(len(o.shifts) for o in outcomes)
            rows = sorted((o.row.index, o.valid, o.shifts) for o in outcomes)
            reference = rows if reference is None else reference
            same = same and rows == reference
            runs[label].append((wall, first, shifts))
            cpu[label] += [o.cpu_s for o in outcomes]
            print(f"  round {round_}, {label}: {shifts} shifts in {wall:.1f} s (first row "
                  f"after {first:.1f} s), {60 * shifts / wall:.1f} shifts/min, rows "
                  f"{'identical' if rows == reference else 'DIFFER'}; load "
                  f"{os.getloadavg()[0]:.1f}", flush=True)
    rates = {label: statistics.median(60 * s / w for w, _, s in r) for label, r in runs.items()}
    base = rates[cases[0][0]]
    print()
    print(f"| executor | workers | shifts | wall (s), median of {args.repeat} | first row (s) | "
          "shifts/min | vs 1 worker | CPU per row (s), median | CPU used of the workers' |")
    print("|---|---|---|---|---|---|---|---|---|")
    for label, workers, _ in cases:
        wall = statistics.median(w for w, _, _ in runs[label])
        first = statistics.median(f for _, f, _ in runs[label])
        # the rows' CPU over the wall time the workers had: 100 % is CPU-bound on idle cores
        used = sum(cpu[label]) / (sum(w for w, _, _ in runs[label]) * workers)
        print(f"| {label} | {workers} | {runs[label][0][2]} | {wall:.1f} | {first:.1f} | "
              f"{rates[label]:.1f} | {rates[label] / base:.2f}x | "
              f"{statistics.median(cpu[label]):.2f} | {100 * used:.0f} % |")
    if len(cases) == 3:
        print(f"\nDask / pool: {rates[cases[2][0]] / rates[cases[1][0]]:.2f}")
    print(f"load average after {os.getloadavg()}")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())
