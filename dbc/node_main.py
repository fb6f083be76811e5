"""Running one node process under the clock chosen on its command line.

Shared by ``tcu`` and ``plant-node`` (and the bench's own node): opens the bus,
picks the driver for the clock and the node's role (the plant is the lockstep
time master, the others participate), turns every bus-layer failure into one
line on stderr and a non-zero exit.
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from collections.abc import Mapping
from pathlib import Path

from dbc.cli_common import bus_options
from dbc.database import Contract
from dbc.errors import BusLayerError, TransportError
from dbc.runtime import (
    SESSION_UNSET,
    LockstepMaster,
    LockstepParticipant,
    Node,
    RealtimeLoop,
    RuntimeStats,
    StepTimes,
    StopFlag,
    default_participants,
    parse_session,
    session_from_env,
)
from dbc.transport import daq_config, open_bus, resolve

EXIT_OK = 0
EXIT_INTERRUPTED = 1
EXIT_FAILED = 2


def stats_json(stats: RuntimeStats, node: Node | None = None) -> dict[str, object]:
    """The driver's figures, the node's account of the bus (``bus``) when it keeps
    one and the CPU time of its steps (``step_cpu_ms``: steps, mean, p99, max) when it
    measures them (a ``step_cpu`` :class:`~dbc.runtime.StepTimes`), as a JSON-ready
    dict (``--stats-file``)."""
    report = node.bus_report() if node is not None else None
    steps = getattr(node, "step_cpu", None)
    return {
        **({"bus": report.as_json()} if report is not None else {}),
        **({"step_cpu_ms": steps.summary()} if isinstance(steps, StepTimes) else {}),
        "node": stats.node,
        "clock": stats.clock,
        "ticks": stats.ticks,
        "steps": stats.steps,
        "frames_sent": stats.frames_sent,
        "frames_received": stats.frames_received,
        "transport_errors": stats.transport_errors,
        "wall_s": round(stats.wall_s, 4),
        "cpu_s": round(stats.cpu_s, 4),
        "join_s": round(stats.join_s, 4),
        "overruns": stats.overruns,
        "ticks_skipped": stats.ticks_skipped,
        "deadline_misses": stats.deadline_misses,
        "lateness_ms": stats.lateness_summary(),
        "gc_collections": stats.gc_collections,
        "gc_max_ms": round(stats.gc_max_s * 1e3, 3),
        "sim_refused": dict(stats.sim_refused),
        "interrupted": stats.interrupted,
        "end_state": stats.end_state,
    }


def node_session(contract: Contract, args: argparse.Namespace) -> int:
    """The lockstep session of a node: ``--session``, else ``$HEVAMT_SESSION``, else
    :data:`~dbc.runtime.SESSION_UNSET` (a node started by hand, outside a bench run).

    :raises ValueError: one line naming the flag or variable and the allowed range.
    """
    text = getattr(args, "session", None)
    if text is not None:
        return parse_session(text, contract)
    env = session_from_env(contract)
    return env if env is not None else SESSION_UNSET


def _report(prog: str, stats: RuntimeStats, node: Node, path: str | None) -> None:
    if path:
        Path(path).write_text(json.dumps(stats_json(stats, node)))
    if stats.clock == "realtime":
        late = stats.lateness_summary()
        sys.stderr.write(
            f"{prog}: realtime {stats.ticks} ticks, lateness median {late.get('median_ms', 0):.3f}"
            f" / p99 {late.get('p99_ms', 0):.3f} / max {late.get('max_ms', 0):.3f} ms, "
            f"overruns {stats.overruns}, {stats.ticks_skipped} ticks skipped, "
            f"deadline misses {stats.deadline_misses}, "
            f"{stats.gc_collections} garbage collections in the slack "
            f"(longest {stats.gc_max_s * 1e3:.3f} ms)\n"
        )


def run_node(
    prog: str,
    contract: Contract,
    node: Node,
    args: argparse.Namespace,
    master: bool,
    participants: Mapping[str, int] | None = None,
    max_ticks: int | None = None,
) -> tuple[int, RuntimeStats | None]:
    """Run ``node`` on the bus and clock of ``args``; one-line errors.

    :returns: exit status and the driver's stats (``None`` if the bus never opened).
    """
    logging.basicConfig(level=logging.WARNING, format=f"{prog}: %(message)s")
    session = SESSION_UNSET
    if args.clock != "realtime":
        try:
            session = node_session(contract, args)
        except ValueError as exc:
            sys.stderr.write(f"{prog}: {exc}\n")
            return EXIT_FAILED, None
    stop = StopFlag().install()
    stats: RuntimeStats | None = None
    try:
        config = resolve(args.interface, args.channel, bus_options(args))
        daq_channel = getattr(args, "daq_channel", None)
        if daq_channel is None and getattr(args, "daq_port", None) is not None:
            raise TransportError("--daq-port needs --daq-channel")
        daq_port = getattr(args, "daq_port", None)
        daq = daq_config(config, daq_channel, daq_port) if daq_channel else None
        bus = open_bus(config)
        try:
            daq_bus = open_bus(daq) if daq is not None else None
        except BusLayerError:
            bus.shutdown()
            raise
        try:
            if args.clock == "realtime":
                period = contract.period_ms(node.identities)
                driver = RealtimeLoop(bus, node, contract, period, stop=stop, daq_bus=daq_bus)
                stats = driver.stats
                driver.run(max_ticks=max_ticks)
            elif master:
                chosen = dict(participants or default_participants(contract))
                lockstep = LockstepMaster(
                    contract,
                    bus,
                    node,
                    chosen,
                    timeout_s=args.lockstep_timeout,
                    join_timeout_s=args.join_timeout,
                    stop=stop,
                    session=session,
                    daq_bus=daq_bus,
                )
                stats = lockstep.stats
                lockstep.run(max_ticks=max_ticks)
            else:
                period = contract.period_ms(node.identities)
                follower = LockstepParticipant(
                    contract,
                    bus,
                    node,
                    period,
                    timeout_s=args.lockstep_timeout,
                    join_timeout_s=args.join_timeout,
                    stop=stop,
                    session=session,
                )
                stats = follower.stats
                follower.run()
        finally:
            node.close()
            bus.shutdown()
            if daq_bus is not None:
                daq_bus.shutdown()
    except BusLayerError as exc:
        sys.stderr.write(f"{prog}: {exc}\n")
        return EXIT_FAILED, stats
    finally:
        stop.restore()
        if stats is not None:
            _report(prog, stats, node, getattr(args, "stats_file", None))
    if stats is not None and stats.interrupted:
        return EXIT_INTERRUPTED, stats
    return EXIT_OK, stats
