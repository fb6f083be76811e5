"""Reading the bus in the drivers: undecodable datagrams counted and survived,
the process's own frames recognised by their source address."""

from __future__ import annotations

import can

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
    """Source addresses of the node's identities (its own frames, echoed back)."""
    return frozenset(contract.node_address[n] for n in node.identities)
