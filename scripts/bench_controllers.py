"""Controller benchmark: MPC solve time and per-tick TCU CPU time per strategy.

Run: ``.venv/bin/python scripts/bench_controllers.py``. MPC (synthetic): the QP of
:mod:`tcu.imsr.mpc` on a predictor identified from a synthetic 3-input, 2-output
system (p = 4, f = 6: 18 variables), random right-hand sides, warm-started. Per-tick
CPU: TcuCore in the in-process harness of ``tests/node_pair/test_tcu_plant_inproc.py``
(a hybrid 4->5 shift at 45 km/h, and simulation condition 1: EV to hybrid 4->5 at
40 km/h, the engine started through the clutch), the core's ``update`` timed alone
with ``perf_counter_ns``; mean over all ticks and over the ticks of the two torque
phases (where the imsr torque MPC runs: one QP of 30 variables every 5 ms, the
command held in between), and the torque MPC's QP solve times on the shipped
predictor.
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


def tick_times(strategy: str, sim1: bool = False) -> tuple[list[float], list[float], list[float]]:
    """Per-tick update times (all, torque phases) and torque-MPC QP times, us."""
    from plant_node.config import PlantConfig
    from tcu.core import DriveMode
    from tcu.sequencer import Phase
    from tests.node_pair.test_tcu_plant_inproc import BenchRequest, settle

    if sim1:
        bench = settle(strategy, PlantConfig(gear=4, vehicle_speed_kmh=40.0, engine_on=False),
                       BenchRequest(4, drive_mode=DriveMode.EV, demand_nm=800.0))
        bench.request.drive_mode = DriveMode.HYBRID
        bench.request.requested_gear = 5
    else:
        bench = settle(strategy, PlantConfig(gear=4, vehicle_speed_kmh=45.0), BenchRequest(5))
    core_update = bench.core.update
    times: list[float] = []
    torque: list[float] = []
    qp: list[float] = []
    torque_phases = (Phase.TORQUE_UNLOAD, Phase.TORQUE_RECOVERY)

    def timed(inputs, now_ms):  # type: ignore[no-untyped-def]
        t = time.perf_counter_ns()
        out = core_update(inputs, now_ms)
        dt = (time.perf_counter_ns() - t) * 1e-3
        times.append(dt)
        if out.phase in torque_phases:
            torque.append(dt)
        return out

    ctl = bench.core.strategy.controller(Phase.TORQUE_RECOVERY)
    for m in getattr(getattr(ctl, "mpc", None), "mpcs", {}).values():
        solve = m.solve

        def timed_solve(*a, _solve=solve, **k):  # type: ignore[no-untyped-def]
            t = time.perf_counter_ns()
            r = _solve(*a, **k)
            qp.append((time.perf_counter_ns() - t) * 1e-3)
            return r

        m.solve = timed_solve
    bench.core.update = timed  # type: ignore[method-assign]
    bench.run(1200)
    return times, torque, qp


def main() -> int:
    tcu.strategies.FACTORIES.setdefault("imsr", imsr.build)
    t = sorted(mpc_times())
    print(f"MPC solve: median {statistics.median(t):.1f} us, p99 {t[int(0.99 * len(t))]:.1f} us")
    for sim1 in (False, True):
        name = "sim1 EV->hybrid 4->5" if sim1 else "hybrid 4->5"
        for s in ("none", "pid", "imsr"):
            tt, tq, qp = tick_times(s, sim1)
            line = (f"TCU tick ({s}, {name}, 1200 ticks): mean {statistics.fmean(tt):.1f} us,"
                    f" p99 {sorted(tt)[int(0.99 * len(tt))]:.1f} us; torque phases"
                    f" ({len(tq)} ticks) mean {statistics.fmean(tq):.1f} us, max {max(tq):.0f} us")
            if qp:
                line += (f"; torque MPC QP ({len(qp)}) median {statistics.median(qp):.0f} us,"
                         f" max {max(qp):.0f} us")
            print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
