"""Node runtime: one node code under three clocks (DESIGN.md section 4).

A node (:class:`Node`) is written once: it is handed every frame it hears
(:meth:`Node.receive`, with the time in ms) and, on each of its ticks, returns
the frames to send (:meth:`Node.step`). It never touches a bus or a clock.
The drivers here decide when those calls happen:

``inproc`` (:func:`run_inproc`)
    All nodes in one process, single-threaded, frames handed from node to node
    directly (same bytes, same codec). Order per tick ``k``: the master steps
    (integrates to ``t_k`` and emits what is due at ``k``), then SIM_SYNC(k);
    each participant whose period divides ``k`` steps and sends SIM_ACK(k);
    participants' frames are delivered after every participant has stepped.

``lockstep`` (:class:`LockstepMaster`, :class:`LockstepParticipant`)
    The same order across processes, enforced with SIM_SYNC/SIM_ACK frames on
    the bus. The master (the plant) waits for SIM_ACK(k) from every participant
    whose period divides ``k`` before going on; a participant acts on
    SIM_SYNC(k) having handled everything received before it. A missing ACK
    within the lockstep timeout raises :class:`~dbc.errors.LockstepError`
    naming the silent node. Participants join by sending SIM_ACK (Join) until
    the first SIM_SYNC.

``realtime`` (:class:`RealtimeLoop`)
    No SIM frames: each node runs its schedule on the wall clock (sleep, then
    spin for the last fraction of a millisecond), reads the bus between ticks,
    and counts late ticks, overruns and deadline misses.

Because a participant's step at ``k`` sees exactly the frames sent before
SIM_SYNC(k) under every driver, a run's frames are the same under all three
(per sender; the interleaving of two participants within one tick is not
defined, as on a real bus).

Time seen by a node: in lockstep and inproc, ``now_ms`` passed to
:meth:`Node.receive` is the tick of the last SIM_SYNC (the master's frames
for tick ``k`` arrive while the participant is still at ``k - 1``).
"""

from __future__ import annotations

import enum
import gc
import math
import signal
import statistics
import time
from abc import ABC, abstractmethod
from array import array
from collections.abc import Callable, Collection, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from types import FrameType

import can

from dbc.codec import BitLayout, Decoded, Packer, Parser, extended_frame
from dbc.database import SIM_MESSAGES, Contract, MessageSpec
from dbc.errors import LockstepError

TICK_S = 0.001  # s, the base tick of every schedule
LOCKSTEP_TIMEOUT_S = 2.0  # s of wall time without the awaited SIM frame (DESIGN.md 4)
JOIN_TIMEOUT_S = 30.0  # s for every participant to join (process start-up included)
JOIN_RESEND_S = 0.1  # s between a participant's Join announcements
WATCHDOG_S = 0.2  # s: a waiting participant consults its watchdog at least this often
SYNC_RESEND_S = 0.25  # s without every awaited SIM_ACK before SIM_SYNC(k) is said again
#: realtime: a cyclic garbage collection starts after the node's work only with at
#: least this much of the tick left (a young-generation pass: tens of us, a few
#: hundred with three processes on two cores; a full one can take longer); started
#: by the allocator in the middle of a read or a step it could make the next tick late
GC_SLACK_S = 0.0004
GC_OVERDUE_FACTOR = 10  # x gc's threshold: then collected even without the slack
MASTER_NODE = "PLANT"  # DBC node that sends SIM_SYNC


class SimState(enum.IntEnum):
    """SIM_SYNC ``SimState``: what the participants do after this tick."""

    RUN = 0
    END = 1  # the run is over: every frame of the last tick was acknowledged; exit
    ABORT = 2  # the master failed: exit with an error


class AckKind(enum.IntEnum):
    """SIM_ACK ``SimAckKind``."""

    TICK_DONE = 0
    JOIN = 1


class Schedule:
    """Which of a node's messages are due on a tick (``tick % cycle == 0``).

    :param specs: the periodic messages the node sends.
    """

    def __init__(self, specs: Iterable[MessageSpec]) -> None:
        self._specs = tuple(s for s in specs if s.cycle_ms > 0)
        self._cycles = sorted({s.cycle_ms for s in self._specs})
        self._horizon = math.lcm(*self._cycles) if self._cycles else 1
        self._table: list[tuple[str, ...]] | None = None
        if self._horizon <= 10_000:
            self._table = [self._compute(k) for k in range(self._horizon)]

    def _compute(self, tick: int) -> tuple[str, ...]:
        return tuple(s.name for s in self._specs if tick % s.cycle_ms == 0)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(s.name for s in self._specs)

    def due(self, tick: int) -> tuple[str, ...]:
        """Names of the messages due at ``tick``, in DBC order."""
        if self._table is not None:
            return self._table[tick % self._horizon]
        return self._compute(tick)


class Node(ABC):
    """A bus node as the runtime sees it.

    :attr identities: DBC node names this process sends as; the first one is
        the name it takes part in lockstep under.
    """

    identities: tuple[str, ...]

    @abstractmethod
    def receive(self, msg: can.Message, now_ms: int) -> None:
        """Handle one frame heard on the bus (never one this process sent)."""

    @abstractmethod
    def step(self, tick: int) -> list[can.Message]:
        """Run tick ``tick`` (ms) and return the frames to send, in order."""

    @property
    def finished(self) -> bool:
        """True once the node wants the run to end (the master's decides)."""
        return False

    def close(self) -> None:  # noqa: B027 - optional hook, does nothing by default
        """Release what the node holds (logs, files) at the end of a run."""


class CanNode(Node):
    """Base of the project's nodes: a parser, one packer per identity, a schedule.

    Subclasses implement :meth:`on_message` (a decoded, accepted frame) and
    :meth:`step`.

    :param contract: the bus contract.
    :param identities: DBC node names this process sends as.
    :param consumes: messages acted on (others are ignored, own echoes rejected).
    :param allowed_senders: per consumed message, the nodes allowed to send it.
    """

    def __init__(
        self,
        contract: Contract,
        identities: Sequence[str],
        consumes: Iterable[str],
        allowed_senders: Mapping[str, Collection[str]] | None = None,
    ) -> None:
        self.contract = contract
        self.identities = tuple(identities)
        self.parser = Parser(
            contract, consumes, own_nodes=self.identities, allowed_senders=allowed_senders
        )
        self.packers = {name: Packer(contract, name) for name in self.identities}
        sent = [
            s
            for name in self.identities
            for s in contract.sent_by(name)
            if s.name not in SIM_MESSAGES
        ]
        # a message sent by two identities of this process is scheduled once,
        # by the first identity that lists it
        unique: dict[str, MessageSpec] = {}
        for spec in sent:
            unique.setdefault(spec.name, spec)
        self.schedule = Schedule(unique.values())
        self._sender_of = {
            name: next(i for i in self.identities if i in spec.senders)
            for name, spec in unique.items()
        }
        #: message name -> the pack method of the packer that sends it
        self._pack_of = {
            name: self.packers[sender].pack for name, sender in self._sender_of.items()
        }

    def receive(self, msg: can.Message, now_ms: int) -> None:
        decoded = self.parser.parse(msg, now_ms)
        if decoded is not None:
            self.on_message(decoded, now_ms)

    @abstractmethod
    def on_message(self, frame: Decoded, now_ms: int) -> None:
        """Act on an accepted frame."""

    def pack(self, name: str, signals: Mapping[str, float]) -> can.Message:
        """Pack ``name`` as the identity of this process that sends it."""
        try:
            pack = self._pack_of[name]
        except KeyError:  # not scheduled here: as before, the sender lookup fails
            return self.packers[self._sender_of[name]].pack(name, signals)
        return pack(name, signals)


@dataclass
class RuntimeStats:
    """What a driver measured about one node's run."""

    node: str
    clock: str
    #: simulated ticks (ms) the run covered
    ticks: int = 0
    #: ticks on which the node stepped (every ``period`` ticks)
    steps: int = 0
    frames_sent: int = 0
    frames_received: int = 0
    #: datagrams or frames the transport could not turn into a CAN frame
    transport_errors: int = 0
    #: wall and CPU time of the ticks (lockstep: from the first tick, after joining)
    wall_s: float = 0.0
    cpu_s: float = 0.0
    #: lockstep: wall time spent waiting for every participant to join
    join_s: float = 0.0
    #: realtime only: lateness of each tick start, in s
    lateness_s: array = field(default_factory=lambda: array("d"))
    overruns: int = 0  # realtime: a tick started after the next one was due
    sync_resends: int = 0  # lockstep master: SIM_SYNC said again (a frame was lost)
    deadline_misses: int = 0  # realtime: a tick late by more than the budget
    #: realtime with managed garbage collection: collections run in a tick's slack
    gc_collections: int = 0
    gc_max_s: float = 0.0  # the longest of them
    interrupted: bool = False
    end_state: str = "finished"

    @property
    def rtf(self) -> float:
        """Real-time factor: simulated time over wall time."""
        return self.ticks * TICK_S / self.wall_s if self.wall_s > 0 else math.inf

    def lateness_summary(self) -> dict[str, float]:
        """Median, p99 and max lateness in ms (realtime runs)."""
        if not self.lateness_s:
            return {}
        ordered = sorted(self.lateness_s)
        p99 = ordered[min(len(ordered) - 1, math.ceil(0.99 * len(ordered)) - 1)]
        return {
            "median_ms": statistics.median(ordered) * 1e3,
            "p99_ms": p99 * 1e3,
            "max_ms": ordered[-1] * 1e3,
        }


class StopFlag:
    """Set by SIGINT/SIGTERM (or by hand); the drivers end the run cleanly when set."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self._previous: dict[int, object] = {}

    def __bool__(self) -> bool:
        return self.signum is not None

    def set(self, signum: int = signal.SIGTERM) -> None:
        self.signum = signum

    def _handler(self, signum: int, frame: FrameType | None) -> None:
        del frame
        self.signum = signum

    def install(self) -> StopFlag:
        """Catch SIGINT and SIGTERM until :meth:`restore`."""
        for signum in (signal.SIGINT, signal.SIGTERM):
            self._previous[signum] = signal.signal(signum, self._handler)
        return self

    def restore(self) -> None:
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)  # type: ignore[arg-type]
        self._previous.clear()


class _SimFrames:
    """Packs and reads the SIM_SYNC / SIM_ACK frames of the lockstep protocol.

    Both are plain unsigned integer layouts without E2E: the tick is shifted into
    the constant rest of the frame (padding, state or node and kind), as
    :class:`~dbc.codec.BitLayout` places it; start-up checks those bytes against
    the packer's and falls back to the packer if they differ.
    """

    def __init__(self, contract: Contract, identity: str) -> None:
        self.contract = contract
        self.identity = identity
        self.address = contract.node_address[identity]
        self.packer = Packer(contract, identity)
        self.sync_spec = contract.message("SIM_SYNC")
        self.ack_spec = contract.message("SIM_ACK")
        self.sync_pgn = self.sync_spec.pgn  # PDU2 PGNs: no destination to compare
        self.ack_pgn = self.ack_spec.pgn
        self._sync_bits = BitLayout(self.sync_spec.message)
        self._ack_bits = BitLayout(self.ack_spec.message)
        self.sync_length = self._sync_bits.length
        self.ack_length = self._ack_bits.length
        sync = {f[0]: f[1:] for f in self._sync_bits.fields}
        ack = {f[0]: f[1:] for f in self._ack_bits.fields}
        #: (start, mask) of each field read
        self._sync_fields = (sync["SimTick"][:2], sync["SimState"][:2])
        self._ack_fields = (ack["SimTick"][:2], ack["SimAckKind"][:2])
        self._tick_max = min(sync["SimTick"][1], ack["SimTick"][1])

        def bits(field: tuple[int, int, int, float, float], value: int) -> int:
            start, mask = field[:2]
            return (value & mask) << start

        self._sync_start = sync["SimTick"][0]
        self._ack_start = ack["SimTick"][0]
        #: the frame without its tick, per state / kind
        self._sync_rest = {
            s: self._sync_bits.padding | bits(sync["SimState"], int(s)) for s in SimState
        }
        self._ack_rest = {
            k: self._ack_bits.padding
            | bits(ack["SimNode"], self.address)
            | bits(ack["SimAckKind"], int(k))
            for k in AckKind
        }
        self._sync_id = self._pack_sync(0, SimState.RUN).arbitration_id
        self._ack_id = self._pack_ack(0, AckKind.JOIN).arbitration_id
        plain = all(
            f[2:] == (0, 1, 0) for f in (*sync.values(), *ack.values())
        )  # unsigned, scale 1, offset 0
        self._fast = plain
        for tick in (0, 1, 0x1234_5678, self._tick_max):
            for state in SimState:
                self._fast &= self.sync(tick, state).data == self._pack_sync(tick, state).data
            for kind in AckKind:
                self._fast &= self.ack(tick, kind).data == self._pack_ack(tick, kind).data

    def _pack_sync(self, tick: int, state: SimState) -> can.Message:
        return self.packer.pack("SIM_SYNC", {"SimTick": tick, "SimState": int(state)})

    def _pack_ack(self, tick: int, kind: AckKind) -> can.Message:
        return self.packer.pack(
            "SIM_ACK", {"SimTick": tick, "SimNode": self.address, "SimAckKind": int(kind)}
        )

    def sync(self, tick: int, state: SimState) -> can.Message:
        if self._fast and 0 <= tick <= self._tick_max:
            acc = self._sync_rest[state] | tick << self._sync_start
            return extended_frame(
                self._sync_id, bytearray(acc.to_bytes(self.sync_length, "little"))
            )
        return self._pack_sync(tick, state)

    def ack(self, tick: int, kind: AckKind) -> can.Message:
        if self._fast and 0 <= tick <= self._tick_max:
            acc = self._ack_rest[kind] | tick << self._ack_start
            return extended_frame(self._ack_id, bytearray(acc.to_bytes(self.ack_length, "little")))
        return self._pack_ack(tick, kind)

    def is_sync(self, msg: can.Message) -> bool:
        return (msg.arbitration_id >> 8) & 0x3FFFF == self.sync_pgn and msg.dlc == self.sync_length

    def is_ack(self, msg: can.Message) -> bool:
        return (msg.arbitration_id >> 8) & 0x3FFFF == self.ack_pgn and msg.dlc == self.ack_length

    def read_sync(self, msg: can.Message) -> tuple[int, SimState]:
        """Tick and state of a SIM_SYNC. :raises ValueError: an unknown SimState."""
        acc = int.from_bytes(msg.data, "little")
        (tick_start, tick_mask), (state_start, state_mask) = self._sync_fields
        try:
            state = _SIM_STATES[(acc >> state_start) & state_mask]
        except KeyError:
            raise ValueError(f"unknown SimState {(acc >> state_start) & state_mask}") from None
        return (acc >> tick_start) & tick_mask, state

    def read_ack(self, msg: can.Message) -> tuple[str, int, AckKind]:
        """Sender, tick and kind of a SIM_ACK. :raises ValueError: an unknown kind."""
        acc = int.from_bytes(msg.data, "little")
        (tick_start, tick_mask), (kind_start, kind_mask) = self._ack_fields
        try:
            kind = _ACK_KINDS[(acc >> kind_start) & kind_mask]
        except KeyError:
            raise ValueError(f"unknown SimAckKind {(acc >> kind_start) & kind_mask}") from None
        source = msg.arbitration_id & 0xFF
        node = self.contract.node_by_address.get(source, f"0x{source:02X}")
        return node, (acc >> tick_start) & tick_mask, kind


_SIM_STATES = {int(s): s for s in SimState}
_ACK_KINDS = {int(k): k for k in AckKind}


def default_participants(contract: Contract) -> dict[str, int]:
    """Lockstep participants from the DBC: every sender of SIM_ACK, with its
    period (the gcd of its vehicle messages' cycle times)."""
    return {name: contract.period_ms([name]) for name in contract.message("SIM_ACK").senders}


#: what ``bus.recv`` raises on a datagram it cannot turn into a frame
_TRANSPORT_ERRORS = (can.CanOperationError, ValueError, TypeError, KeyError)


def _recv(bus: can.BusABC, timeout: float, stats: RuntimeStats) -> can.Message | None:
    """``bus.recv`` that counts and survives undecodable datagrams."""
    while True:
        try:
            return bus.recv(timeout=timeout)
        except _TRANSPORT_ERRORS as exc:
            del exc
            stats.transport_errors += 1
            timeout = 0.0


def _own_addresses(contract: Contract, node: Node) -> frozenset[int]:
    return frozenset(contract.node_address[n] for n in node.identities)


# --------------------------------------------------------------------------- inproc


def run_inproc(
    contract: Contract,
    master: Node,
    participants: Sequence[tuple[Node, int]],
    max_ticks: int | None = None,
    stop: StopFlag | None = None,
) -> dict[str, RuntimeStats]:
    """Run master and participants in this process, in lockstep order, no threads.

    :param participants: ``(node, period_ms)`` pairs, in the order they step.
    :param max_ticks: stop after this many ticks even if the master goes on.
    :returns: stats per node identity.
    """
    master_sim = _SimFrames(contract, master.identities[0])
    sims = [
        (_SimFrames(contract, node.identities[0]), node, period) for node, period in participants
    ]
    stats = {
        n.identities[0]: RuntimeStats(n.identities[0], "inproc")
        for n in [master, *[p for p, _ in participants]]
    }
    wall0, cpu0 = time.perf_counter(), time.process_time()
    tick = 0
    try:
        while True:
            out = master.step(tick)
            out.append(master_sim.sync(tick, SimState.RUN))
            stats[master.identities[0]].frames_sent += len(out)
            for _, node, _ in sims:
                stats[node.identities[0]].frames_received += len(out)
                for msg in out:
                    node.receive(msg, tick - 1)
            produced: list[tuple[Node, list[can.Message]]] = []
            for sim, node, period in sims:
                if tick % period:
                    continue
                frames = node.step(tick)
                frames.append(sim.ack(tick, AckKind.TICK_DONE))
                stats[node.identities[0]].frames_sent += len(frames)
                stats[node.identities[0]].steps += 1
                produced.append((node, frames))
            for sender, frames in produced:
                stats[master.identities[0]].frames_received += len(frames)
                for msg in frames:
                    master.receive(msg, tick)
                for _, node, _ in sims:
                    if node is not sender:
                        stats[node.identities[0]].frames_received += len(frames)
                        for msg in frames:
                            node.receive(msg, tick)
            stats[master.identities[0]].steps += 1
            tick += 1
            for s in stats.values():
                s.ticks = tick
            if stop:
                stats[master.identities[0]].interrupted = True
            if master.finished or stop or (max_ticks is not None and tick >= max_ticks):
                # every frame of the last tick is out: tell the participants it is over
                end = master_sim.sync(tick, SimState.END)
                stats[master.identities[0]].frames_sent += 1
                for _, node, _ in sims:
                    node.receive(end, tick - 1)
                break
    finally:
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
        for s in stats.values():
            s.wall_s, s.cpu_s = wall, cpu
    return stats


# ------------------------------------------------------------------------- lockstep


class LockstepMaster:
    """Drives the lockstep protocol from the time master (the plant).

    :param bus: an open bus.
    :param node: the master node; its first identity must send SIM_SYNC.
    :param participants: DBC node name -> period in ms of every participant.
    :param timeout_s: wall time to wait for an awaited SIM_ACK.
    :param join_timeout_s: wall time for every participant to join.
    """

    def __init__(
        self,
        contract: Contract,
        bus: can.BusABC,
        node: Node,
        participants: Mapping[str, int],
        timeout_s: float = LOCKSTEP_TIMEOUT_S,
        join_timeout_s: float = JOIN_TIMEOUT_S,
        stop: StopFlag | None = None,
        on_tick: Callable[[int], None] | None = None,
    ) -> None:
        self.bus = bus
        self.node = node
        self.participants = dict(participants)
        self.timeout_s = timeout_s
        self.join_timeout_s = join_timeout_s
        self.stop = stop if stop is not None else StopFlag()
        self.on_tick = on_tick
        self.sim = _SimFrames(contract, node.identities[0])
        self.own = _own_addresses(contract, node)
        self.stats = RuntimeStats(node.identities[0], "lockstep")
        self._due: tuple[frozenset[str], ...] | None = None  # set by run()

    def _handle(self, msg: can.Message, now_ms: int) -> tuple[str, int, AckKind] | None:
        if msg.arbitration_id & 0xFF in self.own:
            return None
        self.stats.frames_received += 1
        self.node.receive(msg, now_ms)
        if self.sim.is_ack(msg):
            try:
                return self.sim.read_ack(msg)
            except ValueError:  # an unknown SimAckKind: not an acknowledgement
                return None
        return None

    def _join(self) -> None:
        waiting = set(self.participants)
        deadline = time.monotonic() + self.join_timeout_s
        while waiting:
            if self.stop:
                raise LockstepError("interrupted while waiting for participants to join")
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                names = tuple(sorted(waiting))
                raise LockstepError(
                    f"lockstep: {', '.join(names)} did not join within {self.join_timeout_s:g} s",
                    names,
                )
            msg = _recv(self.bus, min(remaining, 0.2), self.stats)
            if msg is None:
                continue
            ack = self._handle(msg, -1)
            if ack is not None and ack[2] is AckKind.JOIN:
                waiting.discard(ack[0])

    def _send(self, msg: can.Message) -> None:
        self.bus.send(msg)
        self.stats.frames_sent += 1

    def run(self, max_ticks: int | None = None) -> RuntimeStats:
        """Run until the node finishes, ``max_ticks`` or a stop signal.

        :raises LockstepError: a participant did not join or went silent (the
            participants are told to abort first).
        """
        wall0, cpu0 = time.perf_counter(), time.process_time()
        tick = 0
        try:
            self._join()
            self.stats.join_s = time.perf_counter() - wall0
            self._due = self._due_table()
            wall0, cpu0 = time.perf_counter(), time.process_time()
            send, step, stats, sync = self.bus.send, self.node.step, self.stats, self.sim.sync
            while True:
                for msg in step(tick):
                    send(msg)
                    stats.frames_sent += 1
                send(sync(tick, SimState.RUN))
                stats.frames_sent += 1
                self._await_acks(tick)
                self.stats.ticks += 1
                self.stats.steps += 1
                if self.on_tick is not None:
                    self.on_tick(tick)
                tick += 1
                if self.stop:
                    self.stats.interrupted = True
                if self.node.finished or self.stop or (max_ticks is not None and tick >= max_ticks):
                    # every participant acknowledged the last tick, so every frame
                    # of it is out: END tells them the run is over
                    self._send(self.sim.sync(tick, SimState.END))
                    break
        except LockstepError:
            self.stats.end_state = "error"
            self._abort(tick)
            raise
        except BaseException:
            self.stats.end_state = "error"
            self._abort(tick)
            raise
        finally:
            self.stats.wall_s = time.perf_counter() - wall0
            self.stats.cpu_s = time.process_time() - cpu0
        return self.stats

    def _abort(self, tick: int) -> None:
        try:
            self.bus.send(self.sim.sync(tick, SimState.ABORT))
        except can.CanError:
            pass

    def _await_acks(self, tick: int) -> None:
        table = self._due
        if table is not None:
            waiting = set(table[tick % len(table)])
        else:
            waiting = {n for n, period in self.participants.items() if tick % period == 0}
        stats, stop, sim, bus, monotonic = self.stats, self.stop, self.sim, self.bus, time.monotonic
        recv, receive, read_ack, own = bus.recv, self.node.receive, sim.read_ack, self.own
        ack_pgn, ack_length = sim.ack_pgn, sim.ack_length
        start = monotonic()
        deadline = start + self.timeout_s
        resend_at = start + SYNC_RESEND_S
        while waiting:
            if stop.signum is not None:  # SIGINT/SIGTERM: the run ends after this tick (END)
                return
            now = monotonic()
            remaining = deadline - now
            if remaining <= 0:
                names = tuple(sorted(waiting))
                raise LockstepError(
                    f"lockstep: no SIM_ACK({tick}) from {', '.join(names)} within "
                    f"{self.timeout_s:g} s: node silent or dead",
                    names,
                )
            if now >= resend_at:
                # a datagram bus may drop frames: say SIM_SYNC(k) again; a participant
                # that already stepped k only repeats its SIM_ACK(k)
                self._send(sim.sync(tick, SimState.RUN))
                stats.sync_resends += 1
                resend_at = now + SYNC_RESEND_S
            try:
                msg = recv(min(remaining, resend_at - now, WATCHDOG_S))
            except _TRANSPORT_ERRORS:
                stats.transport_errors += 1
                msg = _recv(bus, 0.0, stats)
            if msg is None:
                continue
            # _handle, inline: one iteration per frame heard
            arbitration_id = msg.arbitration_id
            if arbitration_id & 0xFF in own:
                continue
            stats.frames_received += 1
            receive(msg, tick)
            if (arbitration_id >> 8) & 0x3FFFF == ack_pgn and msg.dlc == ack_length:
                try:
                    name, acked, kind = read_ack(msg)
                except ValueError:  # an unknown SimAckKind: not an acknowledgement
                    continue
                if kind is AckKind.TICK_DONE and acked == tick:
                    waiting.discard(name)

    def _due_table(self) -> tuple[frozenset[str], ...] | None:
        """Participants that step on each tick, over the lcm of their periods
        (``None`` if that is too long a table)."""
        horizon = math.lcm(*self.participants.values()) if self.participants else 1
        if horizon > 10_000:
            return None
        items = tuple(self.participants.items())
        return tuple(frozenset(n for n, period in items if k % period == 0) for k in range(horizon))


class LockstepParticipant:
    """Takes part in lockstep: steps on SIM_SYNC(k) when its period divides ``k``.

    :param node: the participant; its first identity must send SIM_ACK.
    :param period_ms: participation period (ticks between steps).
    """

    def __init__(
        self,
        contract: Contract,
        bus: can.BusABC,
        node: Node,
        period_ms: int,
        timeout_s: float = LOCKSTEP_TIMEOUT_S,
        join_timeout_s: float = JOIN_TIMEOUT_S,
        stop: StopFlag | None = None,
        on_tick: Callable[[int], None] | None = None,
        watchdog: Callable[[], str | None] | None = None,
    ) -> None:
        self.bus = bus
        self.node = node
        self.period_ms = period_ms
        #: called while waiting and every 100 ticks; a returned reason stops the run
        self.watchdog = watchdog
        self.timeout_s = timeout_s
        self.join_timeout_s = join_timeout_s
        self.stop = stop if stop is not None else StopFlag()
        self.on_tick = on_tick
        self.sim = _SimFrames(contract, node.identities[0])
        self.own = _own_addresses(contract, node)
        self.master_name = MASTER_NODE
        self.stats = RuntimeStats(node.identities[0], "lockstep")
        #: the other participants' addresses: their frames of tick k end with their
        #: SIM_ACK(k), and are handed over only once this node has stepped k (so a lost
        #: and repeated SIM_SYNC(k) cannot let them in before our step k)
        self._peers = (
            frozenset(contract.node_address[n] for n in contract.message("SIM_ACK").senders)
            - self.own
        )
        self._held: dict[int, list[can.Message]] = {}
        self._pending: list[tuple[int, list[can.Message]]] = []
        self._last_tick = -1

    def _deliver_peer(self, msg: can.Message) -> None:
        """Hold a peer's frame until its SIM_ACK says which tick it belongs to."""
        arbitration_id = msg.arbitration_id
        source = arbitration_id & 0xFF
        holding = self._held
        batch = holding.get(source)
        if batch is None:
            batch = holding[source] = []
        batch.append(msg)
        sim = self.sim
        if (arbitration_id >> 8) & 0x3FFFF != sim.ack_pgn or msg.dlc != sim.ack_length:
            return  # not its SIM_ACK (sim.is_ack)
        del holding[source]
        try:
            _, tick, kind = self.sim.read_ack(msg)
        except ValueError:
            tick, kind = self._last_tick, AckKind.TICK_DONE
        if kind is AckKind.TICK_DONE and tick > self._last_tick:
            self._pending.append((tick, batch))
            return
        for held in batch:
            self.node.receive(held, self._last_tick)

    def _release(self, tick: int) -> None:
        """Hand over the peers' frames of ticks up to ``tick`` (we have stepped it)."""
        pending = self._pending
        if not pending:
            return
        receive = self.node.receive
        if len(pending) == 1 and pending[0][0] <= tick:  # the usual case: one batch, due
            for held in pending[0][1]:
                receive(held, tick)
            pending.clear()
            return
        keep = []
        for owner_tick, batch in pending:
            if owner_tick <= tick:
                for held in batch:
                    receive(held, tick)
            else:
                keep.append((owner_tick, batch))
        self._pending = keep

    def run(self) -> RuntimeStats:
        """Join, then follow SIM_SYNC until END.

        :raises LockstepError: the master went silent or aborted.
        """
        wall0, cpu0 = time.perf_counter(), time.process_time()
        last_tick = -1
        joined = False
        next_join = 0.0
        join_deadline = time.monotonic() + self.join_timeout_s
        silent_since = time.monotonic()
        # the per-frame path, looked up once (one iteration per frame heard)
        stats, stop, sim, bus, node = self.stats, self.stop, self.sim, self.bus, self.node
        recv, send, receive, monotonic = bus.recv, bus.send, node.receive, time.monotonic
        own, peers, period, timeout_s = self.own, self._peers, self.period_ms, self.timeout_s
        sync_pgn, sync_length = sim.sync_pgn, sim.sync_length
        try:
            while True:
                now = monotonic()
                if stop.signum is not None:  # bool(stop), without the call
                    stats.interrupted = True
                    stats.end_state = "interrupted"
                    return stats
                if joined:
                    timeout = silent_since + timeout_s - now
                    if timeout <= 0.0:
                        raise LockstepError(
                            f"lockstep: no SIM_SYNC from {self.master_name} for "
                            f"{timeout_s:g} s after tick {last_tick}: master silent or dead",
                            (self.master_name,),
                        )
                else:
                    if now >= join_deadline:
                        raise LockstepError(
                            f"lockstep: no SIM_SYNC from {self.master_name} within "
                            f"{self.join_timeout_s:g} s of joining",
                            (self.master_name,),
                        )
                    if now >= next_join:
                        send(sim.ack(0, AckKind.JOIN))
                        stats.frames_sent += 1
                        next_join = now + JOIN_RESEND_S
                    timeout = max(0.0, min(next_join, join_deadline) - now)
                try:
                    msg = recv(timeout if timeout < WATCHDOG_S else WATCHDOG_S)
                except _TRANSPORT_ERRORS:
                    stats.transport_errors += 1
                    msg = _recv(bus, 0.0, stats)
                if msg is None:
                    self._check_watchdog()
                    continue
                arbitration_id = msg.arbitration_id
                source = arbitration_id & 0xFF
                if source in own:
                    continue
                stats.frames_received += 1
                if (arbitration_id >> 8) & 0x3FFFF != sync_pgn or msg.dlc != sync_length:
                    if source in peers:
                        self._deliver_peer(msg)
                    else:
                        receive(msg, last_tick)
                    continue
                try:
                    tick, state = sim.read_sync(msg)
                except ValueError:  # an unknown SimState: not a sync frame
                    continue
                if not joined:
                    stats.join_s = time.perf_counter() - wall0
                    wall0, cpu0 = time.perf_counter(), time.process_time()
                receive(msg, last_tick)
                joined = True
                silent_since = monotonic()
                if state is not SimState.RUN:
                    if state is SimState.ABORT:
                        stats.end_state = "aborted"
                        raise LockstepError(
                            f"lockstep: {self.master_name} aborted the run at tick {tick}",
                            (self.master_name,),
                        )
                    return stats  # END
                if tick == last_tick:  # a repeated SIM_SYNC: our ACK was lost, or its SYNC
                    if tick % period == 0:
                        send(sim.ack(tick, AckKind.TICK_DONE))
                        stats.frames_sent += 1
                    continue
                last_tick = self._last_tick = tick
                stats.ticks = tick + 1
                if tick % 100 == 0:
                    self._check_watchdog()
                if tick % period == 0:
                    for out in node.step(tick):
                        send(out)
                        stats.frames_sent += 1
                    send(sim.ack(tick, AckKind.TICK_DONE))
                    stats.frames_sent += 1
                    stats.steps += 1
                    if self.on_tick is not None:
                        self.on_tick(tick)
                if self._pending:
                    self._release(tick)
        except LockstepError:
            if stats.end_state == "finished":
                stats.end_state = "error"
            raise
        finally:
            stats.wall_s = time.perf_counter() - wall0
            stats.cpu_s = time.process_time() - cpu0

    def _check_watchdog(self) -> None:
        if self.watchdog is not None:
            reason = self.watchdog()
            if reason is not None:
                raise LockstepError(reason)


# ------------------------------------------------------------------------- realtime


class RealtimeLoop:
    """Runs a node on the wall clock (HIL): 1 ms ticks, sleep then spin.

    Each wait sleeps until ``spin_s`` before the tick is due, then spends that
    spin window reading the frames already queued (they are handed to the node
    with the coming tick's time, as if read when it starts) as long as
    ``drain_guard_s`` is left, then spins until the tick is due. At the tick's
    start it reads what came in since, then steps.

    :param period_ms: the node steps on ticks divisible by this; it reads the
        bus every tick.
    :param spin_s: the last part of each wait is spent spinning, not sleeping
        (``time.sleep`` overshoots by up to a scheduler quantum).
    :param drain_guard_s: no frame is read in the spin window later than this
        before the tick is due (reading one must not make the tick late).
    :param deadline_budget_s: a tick starting later than this counts as a
        deadline miss.
    :param manage_gc: run Python's cyclic garbage collector after a tick's work
        when at least :data:`GC_SLACK_S` is left before the next tick, at gc's
        own thresholds (not CPython's extra rule that holds a full collection
        back until a quarter of the long-lived objects are new), instead of
        wherever an allocation trips it (openpilot's realtime processes switch
        it off altogether); without the slack, only a generation
        :data:`GC_OVERDUE_FACTOR` times over its threshold is collected, and that
        can make the next tick late. Objects alive at the start are frozen (never
        traversed again) unless the caller froze them already; automatic
        collection is switched on again when the loop ends. A loop started while
        gc is off (e.g. inside another managed loop) leaves gc alone.
    """

    def __init__(
        self,
        bus: can.BusABC,
        node: Node,
        contract: Contract,
        period_ms: int = 1,
        spin_s: float = 0.0002,
        deadline_budget_s: float = 0.0005,
        stop: StopFlag | None = None,
        on_tick: Callable[[int], None] | None = None,
        clock: Callable[[], float] = time.perf_counter,
        sleep: Callable[[float], None] = time.sleep,
        drain_guard_s: float = 0.0001,
        manage_gc: bool = True,
        collect: Callable[[int], int] = gc.collect,
    ) -> None:
        self.bus = bus
        self.manage_gc = manage_gc
        self._collect = collect
        self.node = node
        self.period_ms = period_ms
        self.spin_s = spin_s
        self.drain_guard_s = drain_guard_s
        self.deadline_budget_s = deadline_budget_s
        self.stop = stop if stop is not None else StopFlag()
        self.on_tick = on_tick
        self.clock = clock
        self.sleep = sleep
        self.own = _own_addresses(contract, node)
        self.stats = RuntimeStats(node.identities[0], "realtime")

    def _drain(self, now_ms: int, until: float | None = None) -> None:
        """Hand over the queued frames (as long as ``clock() < until``, if given)."""
        stats, own, receive, recv, clock = (
            self.stats,
            self.own,
            self.node.receive,
            self.bus.recv,
            self.clock,
        )
        while until is None or clock() < until:
            try:
                msg = recv(0.0)
            except _TRANSPORT_ERRORS:
                stats.transport_errors += 1
                continue
            if msg is None:
                return
            if msg.arbitration_id & 0xFF in own:
                continue
            stats.frames_received += 1
            receive(msg, now_ms)

    def run(self, max_ticks: int | None = None) -> RuntimeStats:
        """Run until the node finishes, ``max_ticks`` or a stop signal."""
        managed = self.manage_gc and gc.isenabled()
        freeze = managed and gc.get_freeze_count() == 0  # not undoing a caller's freeze
        try:
            if managed:
                gc.collect()
                if freeze:  # the node's set-up (contract, tables) is never traversed again
                    gc.freeze()
                gc.disable()
            return self._run(max_ticks, managed)
        finally:
            if freeze:
                gc.unfreeze()
            if managed:
                gc.enable()

    def _collect_in_slack(self, next_due: float) -> None:
        """Collect the oldest generation over its threshold (as gc picks it), if the
        tick has :data:`GC_SLACK_S` left; without the slack only a generation
        :data:`GC_OVERDUE_FACTOR` times over its threshold (an overloaded node must
        not grow its garbage without bound)."""
        counts, thresholds = gc.get_count(), gc.get_threshold()
        factor = 1 if next_due - self.clock() >= GC_SLACK_S else GC_OVERDUE_FACTOR
        generation = next(
            (g for g in (2, 1, 0) if thresholds[g] and counts[g] > factor * thresholds[g]),
            None,
        )
        if generation is None:
            return
        started = self.clock()
        self._collect(generation)
        took = self.clock() - started
        stats = self.stats
        stats.gc_collections += 1
        if took > stats.gc_max_s:
            stats.gc_max_s = took

    def _run(self, max_ticks: int | None, managed: bool) -> RuntimeStats:
        wall0, cpu0 = time.perf_counter(), time.process_time()
        clock, sleep, stats, stop, node, send = (
            self.clock,
            self.sleep,
            self.stats,
            self.stop,
            self.node,
            self.bus.send,
        )
        spin_s, budget_s, period = self.spin_s, self.deadline_budget_s, self.period_ms
        drain_before_s = self.drain_guard_s
        lateness = stats.lateness_s
        start = clock()
        tick = 0
        try:
            while not stop and (max_ticks is None or tick < max_ticks):
                due = start + tick * TICK_S
                remaining = due - clock()
                if remaining > spin_s:
                    sleep(remaining - spin_s)
                if remaining > drain_before_s:  # the spin window: read the queue first
                    self._drain(tick, due - drain_before_s)
                while clock() < due:
                    pass
                late = clock() - due
                lateness.append(late)
                if late > TICK_S:
                    stats.overruns += 1
                if late > budget_s:
                    stats.deadline_misses += 1
                self._drain(tick)
                if tick % period == 0:
                    for msg in node.step(tick):
                        send(msg)
                        stats.frames_sent += 1
                    stats.steps += 1
                    if self.on_tick is not None:
                        self.on_tick(tick)
                stats.ticks += 1
                tick += 1
                if managed:
                    self._collect_in_slack(start + tick * TICK_S)
                if node.finished:
                    break
            if stop:
                stats.interrupted = True
                stats.end_state = "interrupted"
        finally:
            stats.wall_s = time.perf_counter() - wall0
            stats.cpu_s = time.process_time() - cpu0
        return stats
