"""Reading the bus in the drivers: undecodable datagrams counted and survived,
the process's own frames told apart by what it sent (:class:`EchoFilter`).

udp_multicast delivers every datagram back to its sender. A frame under one of
the process's source addresses is its own echo only if it is a frame the
process sent (same identifier, same bytes) and not yet seen back; any other
frame under its address was sent by someone else: an address conflict (J1939-81)
that the node must hear (it counts it, the recorder logs it), not drop.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable

import can
from can.interfaces.udp_multicast import UdpMulticastBus

from dbc.database import Contract
from dbc.runtime.node import Node
from dbc.runtime.stats import RuntimeStats

#: what ``bus.recv`` raises on a datagram it cannot turn into a frame
TRANSPORT_ERRORS = (can.CanOperationError, ValueError, TypeError, KeyError)


def recv_counting_errors(
    bus: can.BusABC, timeout: float, stats: RuntimeStats
) -> can.Message | None:
    """``bus.recv`` that counts and survives undecodable datagrams."""
    while True:
        try:
            return bus.recv(timeout=timeout)
        except TRANSPORT_ERRORS as exc:
            del exc
            stats.transport_errors += 1
            timeout = 0.0


def own_addresses(contract: Contract, node: Node) -> frozenset[int]:
    """Source addresses of the node's identities."""
    return frozenset(contract.node_address[n] for n in node.identities)


def echoes_own_frames(bus: can.BusABC) -> bool:
    """Whether ``bus`` hands a sender its own frames back: udp_multicast does (every
    datagram loops back); socketcan and virtual do not unless asked to, and this
    runtime never asks."""
    return isinstance(bus, UdpMulticastBus) or bool(getattr(bus, "receive_own_messages", False))


#: frames sent and not yet seen back that the filter remembers (about 3 s of a
#: node's traffic at the contract's rates): an echo lost by the transport is
#: forgotten after this many later frames instead of being held forever
ECHO_WINDOW = 4096


class EchoFilter:
    """Which frames under the process's own addresses are its own echoes.

    Sent frames wait, oldest first per (identifier, bytes), until their echo comes
    back; after :data:`ECHO_WINDOW` later frames one whose echo the transport lost
    is forgotten, so memory stays bounded.

    :param echoes: the transport delivers the sender's frames back
        (:func:`echoes_own_frames`); without echoes every such frame is foreign.
    """

    def __init__(self, echoes: bool) -> None:
        self.echoes = echoes
        self._pending: dict[tuple[int, bytes], deque[int]] = {}
        self._order: deque[tuple[int, tuple[int, bytes]]] = deque()
        self._sequence = 0

    def sent(self, msg: can.Message) -> None:
        """Remember a frame this process sent (call for every frame sent)."""
        if not self.echoes:
            return
        self._sequence += 1
        key = (msg.arbitration_id, bytes(msg.data))
        waiting = self._pending.get(key)
        if waiting is None:
            waiting = self._pending[key] = deque()
        waiting.append(self._sequence)
        order = self._order
        order.append((self._sequence, key))
        if len(order) > ECHO_WINDOW:
            sequence, old = order.popleft()
            queue = self._pending.get(old)
            if queue and queue[0] == sequence:  # never came back: forget it
                self._take(old, queue)

    def is_echo(self, msg: can.Message) -> bool:
        """True (and forgotten) if ``msg`` is a frame this process sent."""
        key = (msg.arbitration_id, bytes(msg.data))
        queue = self._pending.get(key)
        if not queue:
            return False
        self._take(key, queue)
        return True

    def _take(self, key: tuple[int, bytes], queue: deque[int]) -> None:
        queue.popleft()
        if not queue:
            del self._pending[key]

    @property
    def waiting(self) -> int:
        """Sent frames whose echo has not come back (yet)."""
        return sum(len(q) for q in self._pending.values())


def sender(bus: can.BusABC, echo: EchoFilter) -> Callable[[can.Message], None]:
    """``bus.send`` that remembers each frame for ``echo`` (plain ``bus.send`` when the
    transport has no echoes)."""
    if not echo.echoes:
        return bus.send
    send, remember = bus.send, echo.sent

    def send_and_remember(msg: can.Message) -> None:
        send(msg)
        remember(msg)

    return send_and_remember


#: messages a node with a second output bus (``--daq-channel``) sends there: the
#: plant emulator's own measurement stream to the bench (no ECU consumes it), not
#: LMC_STAT (the TCU reads the vehicle speed in it); docs/design.md section 3
DAQ_CHANNEL_MESSAGES = ("DAQ",)


def daq_sender(
    contract: Contract, send: Callable[[can.Message], None], daq_bus: can.BusABC
) -> Callable[[can.Message], None]:
    """``send`` (the control bus) that puts :data:`DAQ_CHANNEL_MESSAGES` on ``daq_bus``
    instead, and a copy of every SIM_SYNC on both: the DAQ channel's own tick marker,
    after that tick's DAQ frames there as on the control bus, so a recorder stamps the
    DAQ channel's frames from that channel alone (its order relative to the control
    bus is not fixed). The lockstep protocol stays on the control bus.
    """
    daq_ids = frozenset(
        contract.message(name).frame_id(contract.node_address[sender_name])
        for name in DAQ_CHANNEL_MESSAGES
        for sender_name in contract.message(name).senders
    )
    sync = contract.message("SIM_SYNC")
    sync_ids = frozenset(sync.frame_id(contract.node_address[n]) for n in sync.senders)
    daq_send = daq_bus.send

    def routed(msg: can.Message) -> None:
        arbitration_id = msg.arbitration_id
        if arbitration_id in daq_ids:
            daq_send(msg)
            return
        send(msg)
        if arbitration_id in sync_ids:
            daq_send(msg)

    return routed
