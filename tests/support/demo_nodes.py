"""Schedule nodes: the full docs/design.md message schedule with synthetic content.

Three stand-in nodes (plant, TCU, bench) that send every message of their DBC
identities at its cycle time, through the real packer (counters, CRCs) and
parser (E2E checks, health), with no physics and no control. Each value sent
depends on the tick and on everything the node accepted so far, so a frame
delivered late, twice or out of order changes what is sent afterwards: two
runs with the same frames per sender prove the runtime's ordering.

Used by the runtime tests (imported as ``demo_nodes``: pytest's ``pythonpath``
has ``tests/support``), by ``scripts/bench_runtime.py`` (loaded from this file)
and as a demo, run by its path from the checkout:

    python tests/support/demo_nodes.py --role all --ticks 2000          # inproc
    python tests/support/demo_nodes.py --role plant --ticks 2000 & \\
    python tests/support/demo_nodes.py --role tcu & \\
    python tests/support/demo_nodes.py --role bench                    # lockstep, udp

Lockstep roles take the run's session value from ``--session`` or ``HEVAMT_SESSION``
(none: 0, as nodes started by hand), as ``tcu`` and ``plant-node`` do.

Not part of the shipped ``dbc`` package: a stand-in for nodes, not a node.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TextIO

import can

from dbc import database
from dbc.codec import Decoded
from dbc.database import Contract, received_by
from dbc.errors import BusLayerError
from dbc.runtime import (
    SESSION_UNSET,
    CanNode,
    LockstepMaster,
    LockstepParticipant,
    Node,
    RealtimeLoop,
    RuntimeStats,
    StopFlag,
    default_participants,
    parse_session,
    run_inproc,
    session_from_env,
)
from dbc.transport import open_bus, resolve

#: DBC identities of each demo role (the first one takes part in lockstep).
ROLES: dict[str, tuple[str, ...]] = {
    "plant": ("PLANT", "ENG", "MG1", "CLU", "EMT", "LMC", "BMS"),
    "tcu": ("TCU",),
    "bench": ("BENCH",),
}
_MIX_MODULO = 2**31 - 1
#: What each role decodes. The bench, like the real recorder, stores every frame
#: raw and decodes only the status it steers the run by.
CONSUMES: dict[str, tuple[str, ...] | None] = {
    "plant": None,  # everything its identities receive in the DBC
    "tcu": None,
    "bench": ("ETC2", "TCU_STAT", "LMC_STAT", "BMS_STAT"),
}


class LossyBus(can.BusABC):
    """Test hook: a bus that loses the first SIM_SYNC of one tick, as a datagram
    network may (the lockstep resend must recover)."""

    def __init__(self, inner: can.BusABC, sync_id: int, tick: int) -> None:
        self.inner, self.sync_id, self.tick, self.dropped = inner, sync_id, tick, False
        super().__init__(channel=inner.channel_info)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        msg = self.inner.recv(timeout)
        if (
            msg is not None
            and not self.dropped
            and msg.arbitration_id == self.sync_id
            and int.from_bytes(msg.data[:4], "little") == self.tick
        ):
            self.dropped = True
            return None, False
        return msg, False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.inner.send(msg, timeout)

    def shutdown(self) -> None:
        self.inner.shutdown()
        super().shutdown()


class ScheduleNode(CanNode):
    """Sends its identities' messages at their cycle times with synthetic values.

    :param role: ``plant``, ``tcu`` or ``bench``.
    :param ticks: the plant (master) finishes after this many ticks.
    :param tx_log: if given, every sent frame is written as ``tick id data``.
    """

    def __init__(
        self,
        contract: Contract,
        role: str,
        ticks: int | None = None,
        tx_log: TextIO | None = None,
        die_at: int | None = None,
        fixed_content: bool = False,
    ) -> None:
        identities = ROLES[role]
        consumes = CONSUMES[role] or sorted(
            {m for i in identities for m in received_by(contract, i)}
        )
        super().__init__(contract, identities, consumes)
        self.role = role
        self.ticks = ticks
        self.mix = 0
        self.tx_log = tx_log
        self.die_at = die_at
        self._last_tick = -1
        self._signals = {
            name: [
                (s.name, float(s.minimum or 0.0), float(s.maximum or 0.0), abs(s.scale))
                for s in contract.message(name).message.signals
                if s.name not in ("Counter", "CRC", "Checksum")
            ]
            for name in self.schedule.names
        }
        #: fixed content: the same values every time (still packed and parsed per
        #: frame), so a benchmark measures the runtime and codec, not this node
        self.fixed_content = fixed_content
        self._fixed = {name: self._values(name, 0) for name in self.schedule.names}

    def on_message(self, frame: Decoded, now_ms: int) -> None:
        if self.fixed_content:
            return
        # commutative: the order of frames within one delivery batch does not matter
        self.mix = (
            self.mix + sum(round(v * 1000) for v in frame.signals.values()) + now_ms
        ) % _MIX_MODULO

    def _values(self, name: str, tick: int) -> Mapping[str, float]:
        values = {}
        for i, (signal, low, high, scale) in enumerate(self._signals[name]):
            frac = ((tick * 7919 + self.mix + i * 104729) % 1000) / 1000.0
            raw_steps = round((high - low) * frac / scale) if scale else 0
            values[signal] = low + raw_steps * scale
        return values

    def step(self, tick: int) -> list[can.Message]:
        if self.die_at is not None and tick >= self.die_at:
            if self.tx_log is not None:
                self.tx_log.flush()
            os._exit(9)  # a crash, for the tests: no clean-up, no goodbye frame
        self._last_tick = tick
        if self.fixed_content:
            out = [self.pack(name, self._fixed[name]) for name in self.schedule.due(tick)]
        else:
            out = [self.pack(name, self._values(name, tick)) for name in self.schedule.due(tick)]
        if self.tx_log is not None:
            for msg in out:
                self.tx_log.write(f"{tick} {msg.arbitration_id:08X} {msg.data.hex()}\n")
        return out

    @property
    def finished(self) -> bool:
        return self.ticks is not None and self._last_tick + 1 >= self.ticks


def run_role(
    role: str,
    ticks: int,
    interface: str | None,
    channel: str | None,
    port: int | None,
    clock: str,
    tx_log: TextIO | None,
    participants: Sequence[str] | None = None,
    timeout_s: float = 2.0,
    join_timeout_s: float = 30.0,
    die_at: int | None = None,
    fixed_content: bool = False,
    drop_sync: int | None = None,
    session: int | None = None,
) -> list[RuntimeStats]:
    """Run one demo role (or ``all`` in process) and return the stats.

    :param session: the lockstep session (``None``: ``HEVAMT_SESSION``, else unset).
    """
    contract = database.load()
    if session is None:
        env = session_from_env(contract)
        session = env if env is not None else SESSION_UNSET
    stop = StopFlag().install()
    try:
        if role == "all":
            nodes: list[Node] = [
                ScheduleNode(contract, r, ticks, tx_log, fixed_content=fixed_content) for r in ROLES
            ]
            periods = default_participants(contract)
            stats = run_inproc(
                contract,
                nodes[0],
                [(n, periods[n.identities[0]]) for n in nodes[1:]],
                max_ticks=ticks,
                stop=stop,
                session=session,
            )
            return list(stats.values())
        options = {"port": port} if port is not None else {}
        config = resolve(interface, channel, options)
        node = ScheduleNode(contract, role, ticks, tx_log, die_at, fixed_content)
        bus = open_bus(config)
        if drop_sync is not None:
            bus = LossyBus(bus, contract.message("SIM_SYNC").message.frame_id, drop_sync)
        try:
            if clock == "realtime":
                period = contract.period_ms(node.identities)
                return [RealtimeLoop(bus, node, contract, period, stop=stop).run(max_ticks=ticks)]
            chosen = default_participants(contract)
            if participants is not None:
                chosen = {p: chosen[p] for p in participants}
            if role == "plant":
                master = LockstepMaster(
                    contract,
                    bus,
                    node,
                    chosen,
                    timeout_s=timeout_s,
                    join_timeout_s=join_timeout_s,
                    stop=stop,
                    session=session,
                )
                return [master.run(max_ticks=ticks)]
            period = chosen.get(node.identities[0], contract.period_ms(node.identities))
            return [
                LockstepParticipant(
                    contract,
                    bus,
                    node,
                    period,
                    timeout_s=timeout_s,
                    join_timeout_s=join_timeout_s,
                    stop=stop,
                    session=session,
                ).run()
            ]
        finally:
            bus.shutdown()
    finally:
        stop.restore()


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python tests/support/demo_nodes.py",
        description="Run the DBC message schedule between stand-in nodes (runtime demo).",
    )
    parser.add_argument(
        "--role",
        choices=[*ROLES, "all"],
        default="all",
        help="node to run; 'all' runs the three in process (inproc clock)",
    )
    parser.add_argument("--ticks", type=int, default=2000, help="ticks (ms) to run (default 2000)")
    parser.add_argument("--interface", help="python-can interface (default udp_multicast)")
    parser.add_argument("--channel", help="channel (default: the interface's)")
    parser.add_argument("--port", type=int, help="udp_multicast port")
    parser.add_argument("--clock", choices=["lockstep", "realtime"], default="lockstep")
    parser.add_argument(
        "--participants",
        help="comma-separated lockstep participants the plant waits for (default: TCU,BENCH)",
    )
    parser.add_argument("--timeout", type=float, default=2.0, help="lockstep timeout, s")
    parser.add_argument(
        "--join-timeout",
        type=float,
        default=30.0,
        help="seconds for all participants to join (default 30)",
    )
    parser.add_argument("--die-at", type=int, help=argparse.SUPPRESS)  # crash test hook
    parser.add_argument("--drop-sync", type=int, help=argparse.SUPPRESS)  # loss test hook
    parser.add_argument("--tx-log", type=Path, help="write every sent frame to this file")
    parser.add_argument(
        "--session", help="lockstep session value, 1..65535 (default $HEVAMT_SESSION, else none)"
    )
    args = parser.parse_args(argv)
    if args.ticks <= 0:
        parser.error("--ticks must be positive")
    try:
        session = None if args.session is None else parse_session(args.session, database.load())
    except ValueError as exc:
        parser.error(str(exc))
    log = args.tx_log.open("w") if args.tx_log else None
    try:
        stats = run_role(
            args.role,
            args.ticks,
            args.interface,
            args.channel,
            args.port,
            args.clock,
            log,
            args.participants.split(",") if args.participants else None,
            args.timeout,
            args.join_timeout,
            args.die_at,
            drop_sync=args.drop_sync,
            session=session,
        )
    except BusLayerError as exc:
        print(f"{args.role}: {exc}", file=sys.stderr)
        return 2
    finally:
        if log is not None:
            log.close()
    for s in stats:
        late = s.lateness_summary()
        extra = (
            (
                f" lateness median {late['median_ms']:.3f} ms p99 {late['p99_ms']:.3f} ms"
                f" misses {s.deadline_misses}"
            )
            if late
            else ""
        )
        print(
            f"{s.node}: {s.clock} {s.ticks} ticks in {s.wall_s:.2f} s (rtf {s.rtf:.2f}), "
            f"sent {s.frames_sent}, received {s.frames_received}{extra}"
            + (f", SIM_SYNC resent {s.sync_resends}" if s.sync_resends else "")
            + "".join(f", SIM refused {n} {kind}" for kind, n in sorted(s.sim_refused.items()))
        )
    return 1 if any(s.interrupted for s in stats) else 0


if __name__ == "__main__":
    sys.exit(main())
