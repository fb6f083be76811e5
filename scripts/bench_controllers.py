"""Controller benchmark: MPC solve time and per-tick TCU CPU time per strategy.

Run: ``.venv/bin/python scripts/bench_controllers.py``. MPC: the QP of
:mod:`tcu.imsr.mpc` on a predictor identified from a synthetic 3-input, 2-output
system (p = 4, f = 6: 18 variables; the plant's predictor file is not built yet),
random right-hand sides, warm-started. Per-tick CPU: TcuCore in the in-process harness
of ``tests/node_pair/test_tcu_plant_inproc.py`` (a 4->5 shift), the core's
``update`` timed alone with ``time.process_time_ns``-free ``perf_counter_ns``.
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import tcu.strategies
from tcu.imsr.mpc import DataDrivenMpc, MpcLimits
from tcu.imsr.spc import identify
from tcu.strategies import imsr


def mpc_times(n: int = 2000) -> list[float]:
    rng = np.random.default_rng(0)
    u = np.repeat(rng.choice([-1.0, 1.0], size=(400, 3)), 5, axis=0)
    a, b, c = np.diag([0.95, 0.8, 0.6, 0.3]), rng.normal(size=(4, 3)) * 0.3, rng.normal(size=(2, 4))
    x, y = np.zeros(4), np.zeros((len(u), 2))
    for k in range(len(u)):
        y[k] = c @ x
        x = a @ x + b @ u[k]
    pred = identify(u, y, past=4, future=6)
    lim = MpcLimits(np.full(3, -1.0), np.full(3, 1.0), np.full(3, -0.3), np.full(3, 0.3),
                    np.array([-np.inf, -0.8]), np.array([np.inf, 0.8]))
    mpc = DataDrivenMpc(pred, np.array([1.0, 0.1]), np.full(3, 0.05), lim)
    times = []
    for _ in range(n):
        args = (np.array([rng.uniform(-0.5, 0.5), 0.0]), rng.normal(scale=0.05, size=20),
                rng.uniform(-0.5, 0.5, size=3), np.tile([rng.uniform(-2, 2), 0.0], 6))
        t = time.perf_counter_ns()
        mpc.solve(*args)
        times.append((time.perf_counter_ns() - t) * 1e-3)
    print(f"mpc failures {mpc.failures}/{mpc.solves}")
    return times


def tick_times(strategy: str) -> list[float]:
    from plant_node.config import PlantConfig
    from tests.node_pair.test_tcu_plant_inproc import BenchRequest, settle

    bench = settle(strategy, PlantConfig(gear=4, vehicle_speed_kmh=45.0), BenchRequest(5))
    core_update = bench.core.update
    times: list[float] = []

    def timed(inputs, now_ms):  # type: ignore[no-untyped-def]
        t = time.perf_counter_ns()
        out = core_update(inputs, now_ms)
        times.append((time.perf_counter_ns() - t) * 1e-3)
        return out

    bench.core.update = timed  # type: ignore[method-assign]
    bench.run(1200)
    return times


def main() -> int:
    tcu.strategies.FACTORIES.setdefault("imsr", imsr.build)
    t = sorted(mpc_times())
    print(f"MPC solve: median {statistics.median(t):.1f} us, p99 {t[int(0.99 * len(t))]:.1f} us")
    for s in ("none", "pid", "imsr"):
        tt = tick_times(s)
        print(f"TCU tick ({s}, 1200 ticks of a 4->5 shift): mean {statistics.fmean(tt):.1f} us,"
              f" p99 {sorted(tt)[int(0.99 * len(tt))]:.1f} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
