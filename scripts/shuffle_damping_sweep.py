#!/usr/bin/env python3
"""IMSR with the experimental shuffle damper over its damping ratio: per shift total
time and max jerk, the worst |max jerk| and the shifts under 10 m/s^3, beside pid.

    .venv/bin/python scripts/shuffle_damping_sweep.py [--zeta 0 0.2 0.5 1.0] [SCENARIO ...]

Each value is one ``bench run --strategy imsr --transport inproc --no-plots
--shuffle-damping ZETA`` (0: off; the shipped default is 1.2) over the
scenarios (default sim1, sim2-heavy, sim2-light, bench-accel, bench-decel); pid once,
for the times. Runs are deterministic, so the figures are the machine's only in
their wall time, which is not printed.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

SCENARIOS = ["sim1", "sim2-heavy", "sim2-light", "bench-accel", "bench-decel"]


def shifts(strategy: str, zeta: float, scenarios: list[str]) -> list[tuple[str, int, float, bool]]:
    """``(label, total ms, max jerk, run valid)`` of every shift of one ``bench run``."""
    with tempfile.TemporaryDirectory(prefix="shuffle-damping-") as out:
        argv = [sys.executable, "-m", "bench.cli", "run", "--strategy", strategy,
                "--transport", "inproc", "--no-plots", "--out", out]
        for name in scenarios:
            argv += ["--scenario", name]
        if strategy == "imsr":
            argv += ["--shuffle-damping", repr(zeta)]
        done = subprocess.run(argv, capture_output=True, text=True, check=False)
        metrics = Path(out) / "metrics.json"
        if not metrics.exists():
            sys.exit(f"shuffle_damping_sweep: bench run failed: {done.stderr.strip()[-300:]}")
        runs = json.loads(metrics.read_text())["runs"]
    return [(f"{r['scenario']} {s['from']}->{s['to']}", int(s["total_ms"]),
             float(s["max_jerk"]), bool(r["valid"]))
            for r in runs for s in r["shifts"]]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--zeta", type=float, nargs="+", default=[0.0, 0.3, 0.8, 1.2, 1.5])
    parser.add_argument("scenarios", nargs="*", default=SCENARIOS)
    args = parser.parse_args()
    pid = shifts("pid", 0.0, args.scenarios)
    table = {z: shifts("imsr", z, args.scenarios) for z in args.zeta}
    head = " | ".join(f"imsr zeta {z:g}" for z in args.zeta)
    print(f"| shift | pid ms / jerk | {head} |")
    print("|---" * (2 + len(args.zeta)) + "|")
    for k, (label, ms, jerk, _) in enumerate(pid):
        cells = " | ".join(f"{table[z][k][1]} / {table[z][k][2]:.2f}" for z in args.zeta)
        print(f"| {label} | {ms} / {jerk:.2f} | {cells} |")
    for name, rows in [("pid", pid), *[(f"imsr zeta {z:g}", table[z]) for z in args.zeta]]:
        worst = max(abs(j) for _, _, j, _ in rows)
        under = sum(abs(j) < 10.0 for _, _, j, _ in rows)
        valid = all(v for *_, v in rows)
        print(f"{name}: worst |max jerk| {worst:.2f} m/s^3, {under}/{len(rows)} shifts under "
              f"10, total {sum(ms for _, ms, _, _ in rows)} ms, all runs valid: {valid}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
