"""Controller benchmark: MPC solve time and per-tick TCU CPU time per strategy.

Run: ``.venv/bin/python scripts/bench_controllers.py``. MPC (synthetic): the QP of
:mod:`tcu.imsr.mpc` on a predictor identified from a synthetic 3-input, 2-output
system (p = 4, f = 6: 18 variables), random right-hand sides, warm-started. Per-tick
CPU: the TCU node (:class:`tcu.node.TcuNode`) with the plant node and the bench on the
in-process bus (:func:`dbc.runtime.run_inproc`, the frames of a real run), scenarios
``sim1`` (EV to hybrid 4->5 at 40 km/h, the engine started through the clutch) and
``sim2-heavy`` (hybrid 4->5 climbing, the engine running); each TCU tick timed with
``perf_counter_ns``: the whole ``step`` (decode of the latest signals, the core, the
frames packed) and the core's ``update`` alone; mean over all ticks and over the ticks
of the two torque phases (where the imsr torque MPC runs: one QP of 30 variables every
5 ms, the command held in between), and the torque MPC's QP solve times on the shipped
predictor with OSQP's iteration counts.
"""

from __future__ import annotations

import statistics
import sys
import time
from dataclasses import dataclass, field

import numpy as np

from bench.node import BenchNode
from bench.scenarios import build
from dbc import database
from dbc.enums import Phase
from dbc.runtime import run_inproc
from plant_node.config import PlantConfig
from plant_node.node import PlantNode
from tcu.imsr.mpc import DataDrivenMpc, MpcLimits
from tcu.imsr.spc import identify
from tcu.node import TcuNode
from tcu.strategies.registry import STRATEGY_NAMES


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


@dataclass
class TickTimes:
    """Per-tick times of one run, us."""

    step: list[float] = field(default_factory=list)
    core: list[float] = field(default_factory=list)
    torque_phase_step: list[float] = field(default_factory=list)
    qp: list[float] = field(default_factory=list)
    qp_iterations: list[int] = field(default_factory=list)


def tick_times(strategy: str, scenario: str) -> TickTimes:
    """Time every TCU tick of one in-process run of ``scenario``."""
    contract = database.load()
    sc = build(scenario, {})
    plant = PlantNode(contract, config=PlantConfig.from_overrides(sc.plant_settings()))
    bench = BenchNode(contract, sc, None)
    tcu = TcuNode(contract, strategy)
    out = TickTimes()
    core_update, node_step = tcu.core.update, tcu.step
    torque_phases = (Phase.TORQUE_UNLOAD, Phase.TORQUE_RECOVERY)

    def timed_update(inputs, now_ms):  # type: ignore[no-untyped-def]
        t = time.perf_counter_ns()
        result = core_update(inputs, now_ms)
        out.core.append((time.perf_counter_ns() - t) * 1e-3)
        return result

    def timed_step(tick):  # type: ignore[no-untyped-def]
        t = time.perf_counter_ns()
        frames = node_step(tick)
        dt = (time.perf_counter_ns() - t) * 1e-3
        out.step.append(dt)
        if tcu.outputs.phase in torque_phases:
            out.torque_phase_step.append(dt)
        return frames

    strategy_obj = getattr(tcu.core, "strategy", None)
    if strategy_obj is not None:
        ctl = strategy_obj.controller(Phase.TORQUE_RECOVERY)
        for m in getattr(getattr(ctl, "mpc", None), "mpcs", {}).values():
            solve = m.solve

            def timed_solve(*a, _solve=solve, _mpc=m, **k):  # type: ignore[no-untyped-def]
                t = time.perf_counter_ns()
                r = _solve(*a, **k)
                out.qp.append((time.perf_counter_ns() - t) * 1e-3)
                out.qp_iterations.append(_mpc.last_iterations)
                return r

            m.solve = timed_solve
    tcu.core.update = timed_update  # type: ignore[method-assign]
    tcu.step = timed_step  # type: ignore[method-assign]
    run_inproc(contract, plant, [(tcu, 1), (bench, bench.period_ms)])
    return out


def _p(values: list[float], q: float) -> float:
    ordered = sorted(values)
    return ordered[int(q * (len(ordered) - 1))]


def main() -> int:
    t = mpc_times()
    print(f"MPC solve (synthetic): median {statistics.median(t):.1f} us, p99 {_p(t, 0.99):.1f} us")
    for scenario in ("sim1", "sim2-heavy"):
        for s in STRATEGY_NAMES:
            r = tick_times(s, scenario)
            line = (f"TCU {s:4s} {scenario} ({len(r.step)} ticks): step mean "
                    f"{statistics.fmean(r.step):.1f} us, p99 {_p(r.step, 0.99):.0f}, max "
                    f"{max(r.step):.0f}; core mean {statistics.fmean(r.core):.1f} us; torque "
                    f"phases ({len(r.torque_phase_step)} ticks) step mean "
                    f"{statistics.fmean(r.torque_phase_step):.1f} us, max "
                    f"{max(r.torque_phase_step):.0f}")
            if r.qp:
                line += (f"; QP ({len(r.qp)}) median {statistics.median(r.qp):.0f} us, p99 "
                         f"{_p(r.qp, 0.99):.0f}, max {max(r.qp):.0f}; OSQP iterations median "
                         f"{statistics.median(r.qp_iterations):.0f}, max {max(r.qp_iterations)}")
            print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
