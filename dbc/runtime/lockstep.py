"""The ``lockstep`` clock across processes (:class:`LockstepMaster`, :class:`LockstepParticipant`).

The master (the plant) steps tick ``k``, sends SIM_SYNC(k) and waits for
SIM_ACK(k) from every participant whose period divides ``k``; a participant
steps on SIM_SYNC(k) having handled everything received before it. A missing
frame within the lockstep timeout raises :class:`~dbc.errors.LockstepError`
naming the silent node (the master tells the others to abort first, naming it in
the Abort). Every SIM frame carries the run's session: one of another session (a
second run on the bus, a forger) is counted (``RuntimeStats.sim_refused`` and the
node's :meth:`~dbc.runtime.node.Node.refuse_sim`) and never acted on: the master
does not count such an ACK, a participant does not obey such a SYNC. The frames
and timings are :mod:`dbc.runtime.sim_protocol`'s.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping

import can

from dbc.database import Contract
from dbc.enums import AckKind, SimState
from dbc.errors import LockstepError
from dbc.j1939 import pgn, source_address
from dbc.runtime.bus_io import (
    TRANSPORT_ERRORS,
    EchoFilter,
    daq_sender,
    echoes_own_frames,
    own_addresses,
    recv_counting_errors,
    sender,
)
from dbc.runtime.node import Node
from dbc.runtime.sim_protocol import (
    FOREIGN_SESSION,
    JOIN_RESEND_S,
    JOIN_TIMEOUT_S,
    LOCKSTEP_TIMEOUT_S,
    MASTER_NODE,
    SESSION_UNSET,
    SYNC_RESEND_S,
    WATCHDOG_S,
    SimFrames,
)
from dbc.runtime.stats import RuntimeStats
from dbc.runtime.stop_flag import StopFlag


class _Refusals:
    """SIM frames of another session: counted in the driver's stats and by the node,
    and remembered per sender for the error that names a node."""

    def __init__(self, stats: RuntimeStats, node: Node, session: int) -> None:
        self.stats, self.node, self.session = stats, node, session
        self.by_sender: dict[str, tuple[int, int]] = {}  # name -> (count, last session)

    def refuse(self, sender: str, session: int) -> None:
        refused = self.stats.sim_refused
        refused[FOREIGN_SESSION] = refused.get(FOREIGN_SESSION, 0) + 1
        count, _ = self.by_sender.get(sender, (0, 0))
        self.by_sender[sender] = (count + 1, session)
        self.node.refuse_sim(FOREIGN_SESSION)

    def detail(self, names: tuple[str, ...], frame: str) -> str:
        """`` (refused ...)`` for the named senders of refused frames, else empty."""
        parts = [
            f"{count} {frame} from {name} of session {session}"
            for name in names
            for count, session in [self.by_sender.get(name, (0, 0))]
            if count
        ]
        if not parts:
            return ""
        return f" (refused {', '.join(parts)}, not this run's {self.session})"


class LockstepMaster:
    """Drives the lockstep protocol from the time master (the plant).

    :param bus: an open bus.
    :param node: the master node; its first identity must send SIM_SYNC.
    :param participants: DBC node name -> period in ms of every participant.
    :param timeout_s: wall time to wait for an awaited SIM_ACK.
    :param join_timeout_s: wall time for every participant to join.
    :param daq_bus: a second output bus (``--daq-channel``): the DAQ stream goes
        there, with a copy of each SIM_SYNC as its tick marker
        (:func:`~dbc.runtime.bus_io.daq_sender`); never read.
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
        session: int = SESSION_UNSET,
        daq_bus: can.BusABC | None = None,
    ) -> None:
        self.bus = bus
        self.node = node
        self.participants = dict(participants)
        self.timeout_s = timeout_s
        self.join_timeout_s = join_timeout_s
        self.stop = stop if stop is not None else StopFlag()
        self.on_tick = on_tick
        self.sim = SimFrames(contract, node.identities[0], session)
        self.own = own_addresses(contract, node)
        #: own frames coming back are dropped; others under our address reach the node
        self.echo = EchoFilter(echoes_own_frames(bus))
        self._send_frame = sender(bus, self.echo)
        if daq_bus is not None:
            self._send_frame = daq_sender(contract, self._send_frame, daq_bus)
        self.stats = RuntimeStats(node.identities[0], "lockstep")
        self._refusals = _Refusals(self.stats, node, session)
        self._due: tuple[frozenset[str], ...] | None = None  # set by run()

    def _handle(self, msg: can.Message, now_ms: int) -> tuple[str, int, AckKind] | None:
        if source_address(msg.arbitration_id) in self.own and self.echo.is_echo(msg):
            return None
        self.stats.frames_received += 1
        self.node.receive(msg, now_ms)
        if self.sim.is_ack(msg):
            try:
                name, tick, kind, session = self.sim.read_ack(msg)
            except ValueError:  # an unknown SimAckKind: not an acknowledgement
                return None
            if session != self.sim.session:  # another run's, or forged: not counted
                self._refusals.refuse(name, session)
                return None
            return name, tick, kind
        if self.sim.is_sync(msg):  # not ours: a second run's master, or a forger
            try:
                synced_session = self.sim.read_sync(msg)[2]
            except ValueError:
                return None
            if synced_session != self.sim.session:
                self._refusals.refuse(MASTER_NODE, synced_session)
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
                    f"lockstep: {', '.join(names)} did not join within {self.join_timeout_s:g} s"
                    + self._refusals.detail(names, "SIM_ACKs"),
                    names,
                )
            msg = recv_counting_errors(self.bus, min(remaining, 0.2), self.stats)
            if msg is None:
                continue
            ack = self._handle(msg, -1)
            if ack is not None and ack[2] is AckKind.JOIN:
                waiting.discard(ack[0])

    def _send(self, msg: can.Message) -> None:
        self._send_frame(msg)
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
            send, step, stats, sync = self._send_frame, self.node.step, self.stats, self.sim.sync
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
        except LockstepError as exc:
            self.stats.end_state = "error"
            self._abort(tick, exc.silent_nodes[0] if exc.silent_nodes else None)
            raise
        except BaseException:
            self.stats.end_state = "error"
            self._abort(tick)
            raise
        finally:
            self.stats.wall_s = time.perf_counter() - wall0
            self.stats.cpu_s = time.process_time() - cpu0
        return self.stats

    def _abort(self, tick: int, culprit: str | None = None) -> None:
        """SIM_SYNC Abort, naming the node whose SIM_ACK was missing (if any)."""
        try:
            self._send_frame(self.sim.sync(tick, SimState.ABORT, culprit))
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
        is_echo = self.echo.is_echo
        ack_pgn, ack_length, session = sim.ack_pgn, sim.ack_length, sim.session
        sync_pgn, sync_length, read_sync = sim.sync_pgn, sim.sync_length, sim.read_sync
        source_of, pgn_of = source_address, pgn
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
                    f"{self.timeout_s:g} s: node silent or dead"
                    + self._refusals.detail(names, "SIM_ACKs"),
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
            except TRANSPORT_ERRORS:
                stats.transport_errors += 1
                msg = recv_counting_errors(bus, 0.0, stats)
            if msg is None:
                continue
            # _handle, inline: one iteration per frame heard
            arbitration_id = msg.arbitration_id
            if source_of(arbitration_id) in own and is_echo(msg):
                continue
            stats.frames_received += 1
            receive(msg, tick)
            dlc = msg.dlc
            if dlc != ack_length and dlc != sync_length:
                continue
            frame_pgn = pgn_of(arbitration_id)
            if frame_pgn == sync_pgn and dlc == sync_length:
                # a SIM_SYNC not ours: a second run's master, or a forger
                try:
                    synced_session = read_sync(msg)[2]
                except ValueError:
                    continue
                if synced_session != session:
                    self._refusals.refuse(MASTER_NODE, synced_session)
                continue
            if frame_pgn == ack_pgn and dlc == ack_length:  # sim.is_ack
                try:
                    name, acked, kind, acked_session = read_ack(msg)
                except ValueError:  # an unknown SimAckKind: not an acknowledgement
                    continue
                if acked_session != session:  # another run's, or forged: not counted
                    self._refusals.refuse(name, acked_session)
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
        session: int = SESSION_UNSET,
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
        self.sim = SimFrames(contract, node.identities[0], session)
        self.own = own_addresses(contract, node)
        self.echo = EchoFilter(echoes_own_frames(bus))
        self._send_frame = sender(bus, self.echo)
        self.master_name = MASTER_NODE
        self.stats = RuntimeStats(node.identities[0], "lockstep")
        self._refusals = _Refusals(self.stats, node, session)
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
        source = source_address(arbitration_id)
        holding = self._held
        batch = holding.get(source)
        if batch is None:
            batch = holding[source] = []
        batch.append(msg)
        sim = self.sim
        if msg.dlc != sim.ack_length or pgn(arbitration_id) != sim.ack_pgn:
            return  # not its SIM_ACK (sim.is_ack)
        try:
            name, tick, kind, session = self.sim.read_ack(msg)
        except ValueError:
            tick, kind, session = self._last_tick, AckKind.TICK_DONE, self.sim.session
        else:
            if session != self.sim.session:  # not the peer's ACK: its batch goes on
                batch.pop()
                self._refusals.refuse(name, session)
                self.node.receive(msg, self._last_tick)
                return
        del holding[source]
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
        recv, send, receive, monotonic = bus.recv, self._send_frame, node.receive, time.monotonic
        is_echo = self.echo.is_echo
        own, peers, period, timeout_s = self.own, self._peers, self.period_ms, self.timeout_s
        sync_pgn, sync_length, session = sim.sync_pgn, sim.sync_length, sim.session
        source_of, pgn_of = source_address, pgn
        master = self.master_name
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
                            f"lockstep: no SIM_SYNC from {master} for "
                            f"{timeout_s:g} s after tick {last_tick}: master silent or dead"
                            + self._refusals.detail((master,), "SIM_SYNCs"),
                            (master,),
                        )
                else:
                    if now >= join_deadline:
                        raise LockstepError(
                            f"lockstep: no SIM_SYNC from {master} within "
                            f"{self.join_timeout_s:g} s of joining"
                            + self._refusals.detail((master,), "SIM_SYNCs"),
                            (master,),
                        )
                    if now >= next_join:
                        send(sim.ack(0, AckKind.JOIN))
                        stats.frames_sent += 1
                        next_join = now + JOIN_RESEND_S
                    timeout = max(0.0, min(next_join, join_deadline) - now)
                try:
                    msg = recv(timeout if timeout < WATCHDOG_S else WATCHDOG_S)
                except TRANSPORT_ERRORS:
                    stats.transport_errors += 1
                    msg = recv_counting_errors(bus, 0.0, stats)
                if msg is None:
                    self._check_watchdog()
                    continue
                arbitration_id = msg.arbitration_id
                source = source_of(arbitration_id)
                if source in own and is_echo(msg):
                    continue
                stats.frames_received += 1
                if msg.dlc != sync_length or pgn_of(arbitration_id) != sync_pgn:  # sim.is_sync
                    if source in peers:
                        self._deliver_peer(msg)
                    else:
                        receive(msg, last_tick)
                    continue
                try:
                    tick, state, synced_session = sim.read_sync(msg)
                except ValueError:  # an unknown SimState: not a sync frame
                    continue
                if synced_session != session:  # another run's, or forged: never obeyed
                    receive(msg, last_tick)  # heard (the bench records it), not acted on
                    self._refusals.refuse(master, synced_session)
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
                        culprit = sim.culprit(msg)
                        if culprit is not None and culprit != master:
                            raise LockstepError(
                                f"lockstep: no SIM_ACK from {culprit} in time: {master} "
                                f"ended the run at tick {tick}",
                                (culprit,),
                            )
                        raise LockstepError(
                            f"lockstep: {master} aborted the run at tick {tick}", (master,)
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
