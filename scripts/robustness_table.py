#!/usr/bin/env python3
"""Issue 15's robustness table: none, pid and imsr on a 4->5 and a 2->3 upshift and a
5->4 downshift, over masses from 9 to 40 t and grades from -8 to +8 deg.

    scripts/isolated-net .venv/bin/python scripts/robustness_table.py [--out DIR] [--workers N]

It is one call of ``bench sweep`` (the grid below, every strategy, in process, on the
local pool) and then a table of its ``shifts.csv``: per scenario, mass and grade the
|max jerk| (m/s^3, over t0..t4 + 300 ms), the total time (ms), the friction work (J,
over the same window) and whether the shift completed, for each strategy. The table
is printed as Markdown (and written to DIR/robustness.md); every row's ``bench run``
command is in DIR/shifts.csv.

The scenarios: ``sim2-heavy`` (4->5, hybrid, engine running, 1500 Nm, requested after 2
s of driving so the TCU's mass estimate has converged), ``upshift-2-3`` (20 km/h, 800
Nm) and ``downshift-5-4`` (31 km/h, -1200 Nm regenerating); mass and grade replace the
files' values. The demand is each file's: on +8 deg a 40 t truck slows down in every
one of them (it would need about 2.8 kNm at the gearbox input in 5th to hold its
speed), which is a condition a strategy must survive, not one it must look good in.
"""

from __future__ import annotations

import argparse
import csv
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

SCENARIOS = ("sim2-heavy", "upshift-2-3", "downshift-5-4")
MASSES_KG = (9_000, 18_000, 28_000, 40_000)
GRADES_DEG = (-8, 0, 8)
STRATEGIES = ("none", "pid", "imsr")
JERK_LIMIT = 10.0  # m/s^3, the paper's claim for IMSR


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", type=Path, default=Path("runs/robustness-table"))
    parser.add_argument("--workers", default=None, help="bench sweep --workers")
    parser.add_argument("--resume", action="store_true")
    args = parser.parse_args()
    bench = Path(sys.executable).with_name("bench")
    argv = [str(bench), "sweep", "--out", str(args.out), "--no-plots"]
    for name in SCENARIOS:
        argv += ["--scenario", name]
    for strategy in STRATEGIES:
        argv += ["--strategy", strategy]
    argv += ["--grid", "mass_kg=" + ",".join(str(float(m)) for m in MASSES_KG)]
    argv += ["--grid", "grade_deg=" + ",".join(str(float(g)) for g in GRADES_DEG)]
    if args.workers:
        argv += ["--workers", args.workers]
    if args.resume:
        argv.append("--resume")
    print("$", " ".join(argv), flush=True)
    done = subprocess.run(argv, check=False)
    if done.returncode not in (0, 3):  # 3: some run invalid, its rows are kept
        return done.returncode
    table = render(args.out / "shifts.csv")
    (args.out / "robustness.md").write_text(table)
    print(table)
    return 0


def render(shifts_csv: Path) -> str:
    """The Markdown table of a robustness sweep's shifts.csv."""
    cells: dict[tuple[str, float, float], dict[str, dict[str, str]]] = defaultdict(dict)
    with shifts_csv.open(newline="") as f:
        for line in csv.DictReader(f):
            key = (line["scenario"], float(line["mass_kg"]), float(line["grade_deg"]))
            cells[key][line["strategy"]] = line
    head = ["scenario", "mass t", "grade deg"] + [
        f"{s} {what}" for what in ("|jerk|", "ms", "J") for s in STRATEGIES]
    out = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    worst = dict.fromkeys(STRATEGIES, 0.0)
    over = dict.fromkeys(STRATEGIES, 0)
    failed = dict.fromkeys(STRATEGIES, 0)
    for (name, mass, grade), by_strategy in sorted(
        cells.items(), key=lambda kv: (SCENARIOS.index(kv[0][0]), kv[0][1], kv[0][2])
    ):
        jerks, times, works = [], [], []
        for s in STRATEGIES:
            line = by_strategy.get(s)
            if line is None or not line["max_jerk"]:
                jerks.append("-")
                times.append("-")
                works.append("-")
                failed[s] += 1
                continue
            jerk = abs(float(line["max_jerk"]))
            worst[s] = max(worst[s], jerk)
            over[s] += jerk >= JERK_LIMIT
            done = line["completed"] == "true" and line["valid"] == "true"
            failed[s] += not done
            mark = "" if done else " (not completed)"
            jerks.append(f"{jerk:.1f}{mark}")
            times.append(line["total_ms"] or "-")
            works.append(f"{float(line['friction_work_j']):.0f}" if line["friction_work_j"]
                         else "-")
        out.append("| " + " | ".join([name, f"{mass / 1000:g}", f"{grade:g}",
                                      *jerks, *times, *works]) + " |")
    out += ["", "| strategy | worst |jerk| | shifts at or over 10 m/s^3 "
            "| not completed or invalid |", "|---|---|---|---|"]
    n = len(cells)
    for s in STRATEGIES:
        out.append(f"| {s} | {worst[s]:.1f} | {over[s]} of {n} | {failed[s]} |")
    return "\n".join(out) + "\n"


if __name__ == "__main__":
    sys.exit(main())
