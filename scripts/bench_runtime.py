#!/usr/bin/env python3
"""Benchmark of the node runtime (not a test): the full DBC schedule between a
plant, a TCU and a bench stand-in, each figure beside the bare python-can
exchange of the same frames measured in the same run.

* inproc: the three nodes in one process (``run_inproc``), ticks per second.
* udp lockstep: three processes on udp_multicast; the runtime (codec, E2E,
  health, lockstep protocol) vs a bare loop sending pre-built frames with the
  same SIM_SYNC/SIM_ACK handshake and decoding nothing.
* realtime: the three nodes on the wall clock over udp; lateness of each tick
  start vs a bare sleep-then-spin loop sending the same pre-built frames.

Run inside an isolated network namespace so no multicast leaves the machine:

    scripts/isolated-net .venv/bin/python scripts/bench_runtime.py [--ticks 5000] [--rounds 5]

The machine these figures come from is shared and its speed drifts from minute to
minute (the same run varies by +-15 %): each comparison is made in interleaved
rounds and reported as the median over them, with the range.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path
from types import ModuleType

import can

from dbc import database
from dbc.database import SIM_MESSAGES
from dbc.runtime import AckKind, Schedule, SimState, default_participants, run_inproc
from dbc.transport import open_bus, private_udp_endpoint, resolve

ROLE_ORDER = ("tcu", "bench", "plant")  # participants first: the plant waits for them
#: the stand-in nodes (plant, TCU, bench) of the runtime tests
DEMO_NODES = Path(__file__).resolve().parents[1] / "tests" / "support" / "demo_nodes.py"


def _load_demo_nodes() -> ModuleType:
    """tests/support/demo_nodes.py, loaded from its file (it is no installed module)."""
    spec = importlib.util.spec_from_file_location("demo_nodes", DEMO_NODES)
    if spec is None or spec.loader is None:
        raise SystemExit(f"cannot load {DEMO_NODES}")
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


demo_nodes = _load_demo_nodes()
ROLES, ScheduleNode = demo_nodes.ROLES, demo_nodes.ScheduleNode


def _prebuilt(role: str) -> tuple[Schedule, dict[str, can.Message], int]:
    """The role's frames, packed once (bare exchange: no codec per frame)."""
    contract = database.load()
    node = ScheduleNode(contract, role)
    frames = {name: node.pack(name, node._values(name, 0)) for name in node.schedule.names}
    return node.schedule, frames, contract.node_address[ROLES[role][0]]


def _sim_ids() -> tuple[int, int]:
    contract = database.load()
    sync = contract.message("SIM_SYNC").message
    ack = contract.message("SIM_ACK").message
    # the bare loop writes these two layouts by hand (session 0, no culprit); check
    # them against the DBC
    assert sync.get_signal_by_name("SimTick").start == 0 and sync.length == 8
    assert sync.get_signal_by_name("SimSession").start == 40
    assert sync.get_signal_by_name("SimCulprit").start == 56
    assert ack.get_signal_by_name("SimTick").start == 0 and ack.length == 8
    assert ack.get_signal_by_name("SimSession").start == 48
    return sync.frame_id, ack.frame_id


def bare_role(role: str, ticks: int, group: str, port: int, clock: str) -> dict[str, float]:
    """The bare python-can exchange of one role's frames."""
    schedule, frames, address = _prebuilt(role)
    sync_id, ack_id = _sim_ids()
    ack_id = (ack_id & ~0xFF) | address
    bus = open_bus(resolve("udp_multicast", group, {"port": port}))
    periods = default_participants(database.load())
    wall0 = time.perf_counter()
    cpu0 = time.process_time()
    lateness: list[float] = []
    try:
        if clock == "realtime":
            start = time.perf_counter()
            for tick in range(ticks):
                due = start + tick * 0.001
                remaining = due - time.perf_counter()
                if remaining > 0.0002:
                    time.sleep(remaining - 0.0002)
                while time.perf_counter() < due:
                    pass
                lateness.append(time.perf_counter() - due)
                while bus.recv(timeout=0.0) is not None:
                    pass
                for name in schedule.due(tick):
                    bus.send(frames[name])
        elif role == "plant":
            waiting = set(periods)
            while waiting:  # join
                msg = bus.recv(timeout=5.0)
                if msg is not None and msg.arbitration_id >> 8 == ack_id >> 8:
                    waiting.discard(database.load().node_by_address[msg.arbitration_id & 0xFF])
            wall0 = time.perf_counter()
            for tick in range(ticks):
                for name in schedule.due(tick):
                    bus.send(frames[name])
                state = SimState.END if tick == ticks - 1 else SimState.RUN
                data = tick.to_bytes(4, "little") + bytes([int(state), 0, 0, 0xFF])
                bus.send(can.Message(arbitration_id=sync_id, data=data, is_extended_id=True))
                waiting = {n for n, p in periods.items() if tick % p == 0}
                while waiting:
                    msg = bus.recv(timeout=2.0)
                    if msg is None:
                        raise SystemExit(f"bare plant: no ACK at tick {tick}")
                    if (
                        msg.arbitration_id >> 8 == ack_id >> 8
                        and int.from_bytes(msg.data[:4], "little") == tick
                        and msg.data[5] == AckKind.TICK_DONE
                    ):
                        waiting.discard(database.load().node_by_address[msg.arbitration_id & 0xFF])
        else:
            period = periods[ROLES[role][0]]
            join = can.Message(
                arbitration_id=ack_id,
                is_extended_id=True,
                data=bytes([0, 0, 0, 0, address, int(AckKind.JOIN), 0, 0]),
            )
            joined = False
            next_join = 0.0
            while True:
                if not joined and time.monotonic() >= next_join:
                    bus.send(join)
                    next_join = time.monotonic() + 0.1
                msg = bus.recv(timeout=0.1 if not joined else 5.0)
                if msg is None:
                    if joined:
                        raise SystemExit(f"bare {role}: master silent")
                    continue
                if msg.arbitration_id != sync_id:
                    continue
                if not joined:
                    joined = True
                    wall0 = time.perf_counter()
                tick = int.from_bytes(msg.data[:4], "little")
                if tick % period == 0:
                    for name in schedule.due(tick):
                        bus.send(frames[name])
                    bus.send(
                        can.Message(
                            arbitration_id=ack_id,
                            is_extended_id=True,
                            data=tick.to_bytes(4, "little") + bytes([address, 0, 0, 0]),
                        )
                    )
                if msg.data[4] == SimState.END:
                    break
    finally:
        bus.shutdown()
    wall = time.perf_counter() - wall0
    out = {"wall_s": wall, "rtf": ticks * 0.001 / wall, "cpu_s": time.process_time() - cpu0}
    if lateness:
        out.update(_late(lateness))
    return out


def _late(samples: list[float]) -> dict[str, float]:
    ordered = sorted(samples)
    return {
        "late_median_ms": statistics.median(ordered) * 1e3,
        "late_p99_ms": ordered[int(0.99 * (len(ordered) - 1))] * 1e3,
        "late_max_ms": ordered[-1] * 1e3,
    }


def runtime_role(role: str, ticks: int, group: str, port: int, clock: str) -> dict[str, float]:
    """The real runtime (codec, E2E, health) running one role."""
    stats = demo_nodes.run_role(
        role, ticks, "udp_multicast", group, port, clock, None, fixed_content=True
    )[0]
    out = {
        "wall_s": stats.wall_s,
        "rtf": stats.rtf,
        "cpu_s": stats.cpu_s,
        "deadline_misses": float(stats.deadline_misses),
    }
    if stats.lateness_s:
        out.update(_late(list(stats.lateness_s)))
    return out


def _three_processes(kind: str, ticks: int, clock: str) -> dict[str, dict[str, float]]:
    group, port = private_udp_endpoint()
    procs = {
        role: subprocess.Popen(
            [sys.executable, __file__, "--child", kind, role, str(ticks), group, str(port), clock],
            stdout=subprocess.PIPE,
            text=True,
        )
        for role in ROLE_ORDER
    }
    results = {}
    for role, proc in procs.items():
        out, _ = proc.communicate(timeout=600)
        if proc.returncode != 0:
            raise SystemExit(f"{kind} {role} failed")
        results[role] = json.loads(out.strip().splitlines()[-1])
    return results


def inproc(ticks: int) -> float:
    contract = database.load()
    nodes = [
        ScheduleNode(contract, role, ticks, fixed_content=True)
        for role in ("plant", "tcu", "bench")
    ]
    periods = default_participants(contract)
    stats = run_inproc(contract, nodes[0], [(n, periods[n.identities[0]]) for n in nodes[1:]])
    return stats["PLANT"].rtf


Results = dict[str, dict[str, float]]


def _interleaved(rounds: int, ticks: int, clock: str) -> list[tuple[Results, Results]]:
    """``rounds`` pairs (bare, runtime), run back to back in alternating order (bare
    first in even rounds), so that a drift of the shared machine's speed during the
    measurement weighs on both alike."""
    pairs = []
    for r in range(rounds):
        order = ("bare", "runtime") if r % 2 == 0 else ("runtime", "bare")
        got = {kind: _three_processes(kind, ticks, clock) for kind in order}
        pairs.append((got["bare"], got["runtime"]))
        print(f"  round {r + 1}/{rounds} ({clock}) done", file=sys.stderr, flush=True)
    return pairs


def _spread(values: list[float], fmt: str = "{:.2f}") -> str:
    """Median and range of the rounds' values."""
    if len(values) == 1:
        return fmt.format(values[0])
    return (
        f"{fmt.format(statistics.median(values))} "
        f"({fmt.format(min(values))}-{fmt.format(max(values))})"
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=5000, help="ticks per measurement")
    parser.add_argument(
        "--rounds",
        type=int,
        default=5,
        help="interleaved bare/runtime rounds; the figures are their median (range)",
    )
    parser.add_argument("--child", nargs=6, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        kind, role, ticks, group, port, clock = args.child
        func = bare_role if kind == "bare" else runtime_role
        print(json.dumps(func(role, int(ticks), group, int(port), clock)))
        return 0
    if args.ticks < 100 or args.rounds < 1:
        parser.error("--ticks must be at least 100 and --rounds at least 1")
    contract = database.load()
    frames_per_s = sum(
        1000 // s.cycle_ms for s in contract.messages.values() if s.name not in SIM_MESSAGES
    )
    print(
        f"machine: {platform.machine()}, {os.cpu_count()} cores, {_cpu_model()}, "
        f"Python {platform.python_version()}, python-can {can.__version__}"
    )
    print(f"schedule: {frames_per_s} vehicle frames per simulated second, + SIM_SYNC/SIM_ACK")
    print(f"ticks per measurement: {args.ticks}, rounds: {args.rounds} (median (min-max))")
    print(f"load average (1/5/15 min) at start: {_load()}")
    print()
    rtf_inproc = [inproc(args.ticks) for _ in range(args.rounds)]
    print(f"inproc (3 nodes, 1 process)        rtf {_spread(rtf_inproc)}x real time")
    lockstep = _interleaved(args.rounds, args.ticks, "lockstep")
    bare_rtf = [b["plant"]["rtf"] for b, _ in lockstep]
    real_rtf = [r["plant"]["rtf"] for _, r in lockstep]
    ratios = [100 * r / b for b, r in zip(bare_rtf, real_rtf, strict=True)]
    print(f"udp lockstep, bare python-can      rtf {_spread(bare_rtf)}x")
    print(f"udp lockstep, runtime              rtf {_spread(real_rtf)}x")
    print(
        f"  runtime / bare, per round: {', '.join(f'{x:.0f}' for x in ratios)} %; "
        f"median {statistics.median(ratios):.0f} % (target >= 80 %; "
        f"{sum(x >= 80 for x in ratios)} of {len(ratios)} rounds reach it)"
    )
    for label, index in (("bare", 0), ("runtime", 1)):
        cpu = {
            r: [pair[index][r]["cpu_s"] / args.ticks * 1e6 for pair in lockstep] for r in ROLE_ORDER
        }
        print(
            f"  CPU per tick ({label}): "
            + ", ".join(f"{r} {_spread(v, '{:.0f}')} us" for r, v in cpu.items())
        )
    rt_ticks = min(args.ticks, 5000)
    realtime = _interleaved(args.rounds, rt_ticks, "realtime")
    print(
        f"realtime over udp ({rt_ticks} ticks), lateness of tick starts, ms "
        "(median / p99 / max, each the median over the rounds):"
    )
    for role in ("plant", "tcu", "bench"):
        for label, index in (("bare", 0), ("runtime", 1)):
            figures = [
                statistics.median(pair[index][role][key] for pair in realtime)
                for key in ("late_median_ms", "late_p99_ms", "late_max_ms")
            ]
            line = f"  {role:5s} {label:7s} " + " / ".join(f"{x:.3f}" for x in figures)
            if index:
                misses = statistics.median(pair[1][role]["deadline_misses"] for pair in realtime)
                p99s = [pair[1][role]["late_p99_ms"] for pair in realtime]
                bare_p99s = [pair[0][role]["late_p99_ms"] for pair in realtime]
                line += (
                    f"   deadline misses (>0.5 ms) {misses:.0f}; p99 per round runtime/bare "
                    + ", ".join(f"{r:.2f}/{b:.2f}" for r, b in zip(p99s, bare_p99s, strict=True))
                )
            print(line)
    within = [
        pair[1][role]["late_p99_ms"] <= 1.1 * pair[0][role]["late_p99_ms"]
        for pair in realtime
        for role in ROLE_ORDER
    ]
    print(
        f"  p99 within bare + 10 %: {sum(within)} of {len(within)} (node, round) pairs "
        "(target: all)"
    )
    print(f"load average (1/5/15 min) at end: {_load()}")
    return 0


def _load() -> str:
    """The machine is shared: the figures mean little without its load."""
    try:
        return " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "unknown"


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


if __name__ == "__main__":
    sys.exit(main())
