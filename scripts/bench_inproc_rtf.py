"""Whole-process benchmark of one in-process row: wall time, real-time factor, peak RSS.

Runs ``bench run --scenario bench-accel --strategy imsr --transport inproc --no-plots``
(or the scenario and strategy given) as a child process ``--runs`` times, each into a
fresh output folder, and prints every run and the medians: wall time (start-up,
imports, the run, the metrics and the BLF included), real-time factor (the run's
simulated time from its metrics.json over that wall time) and the child's peak
resident memory (the operating system's own account, ``wait4``). ``--bench`` names the
``bench`` executable, so two checkouts can be measured in one call: the machine's
load changes from minute to minute, so compare figures taken in the same call
(``--bench`` of one checkout, then the other, alternating).

Usage (from the repository root)::

    .venv/bin/python scripts/bench_inproc_rtf.py [--runs 3] [--bench .venv/bin/bench ...]
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import tempfile
import time
from pathlib import Path


def one_run(bench: str, scenario: str, strategy: str, extra: list[str]) -> tuple[float, float, int]:
    """Wall time (s), simulated time (s) and peak RSS (KiB) of one whole ``bench run``."""
    with tempfile.TemporaryDirectory(prefix="bench-rtf-") as out:
        argv = [bench, "run", "--scenario", scenario, "--strategy", strategy,
                "--transport", "inproc", "--no-plots", "--out", out, *extra]
        start = time.perf_counter()
        child = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
        _, status, usage = os.wait4(child.pid, 0)
        wall = time.perf_counter() - start
        child.returncode = os.waitstatus_to_exitcode(status)
        stderr = child.stderr.read().decode(errors="replace") if child.stderr else ""
        if child.returncode != 0:
            raise SystemExit(f"{' '.join(argv)} exited {child.returncode}: {stderr.strip()}")
        runs = json.loads((Path(out) / "metrics.json").read_text())["runs"]
        sim_s = sum(float(r["sim_time_s"]) for r in runs)
        return wall, sim_s, int(usage.ru_maxrss)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=3, help="runs of each bench (default 3)")
    parser.add_argument("--bench", action="append", default=None,
                        help="bench executable (repeatable: alternated run by run; "
                        "default .venv/bin/bench)")
    parser.add_argument("--scenario", default="bench-accel")
    parser.add_argument("--strategy", default="imsr")
    args, extra = parser.parse_known_args()
    benches = args.bench or [".venv/bin/bench"]
    figures: dict[str, list[tuple[float, float, int]]] = {b: [] for b in benches}
    for i in range(args.runs):
        for bench in benches:  # alternated: a drift of the machine's load hits each alike
            wall, sim_s, rss = one_run(bench, args.scenario, args.strategy, extra)
            figures[bench].append((wall, sim_s, rss))
            print(f"run {i + 1} {bench}: {wall:.2f} s wall, {sim_s:.1f} s simulated, "
                  f"{sim_s / wall:.2f}x real time, peak {rss / 1024:.0f} MiB", flush=True)
    print(f"\n{args.scenario} {args.strategy} inproc, whole process, median of {args.runs}:")
    for bench, rows in figures.items():
        wall = statistics.median(r[0] for r in rows)
        sim_s = statistics.median(r[1] for r in rows)
        rss = statistics.median(r[2] for r in rows)
        print(f"  {bench}: {wall:.2f} s wall, {sim_s / wall:.2f}x real time, "
              f"peak RSS {rss / 1024:.0f} MiB")


if __name__ == "__main__":
    main()
