"""What a node is to the runtime: the :class:`Node` interface, the project's
:class:`CanNode` base (parser, packers, schedule), the :class:`Schedule` of its
periodic messages on the 1 ms base tick, and the node's own account of the bus
(:class:`BusReport`) that the bench's verdict is built on.

A node never touches a bus or a clock: a driver (:mod:`dbc.runtime.inproc`,
:mod:`dbc.runtime.lockstep`, :mod:`dbc.runtime.realtime`) hands it the frames it
hears and asks it for the frames of each tick.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Collection, Iterable, Mapping, Sequence
from dataclasses import dataclass, field

import can

from dbc.codec import Decoded, Packer, Parser, Reject
from dbc.database import SIM_MESSAGES, Contract, MessageSpec

TICK_S = 0.001  # s, the base tick of every schedule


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


@dataclass(frozen=True)
class BusReport:
    """A node's own account of the bus over a run (its ``bus`` entry in metrics.json).

    :param rejected: frames dropped, by kind (:class:`~dbc.codec.Reject` values;
        address conflicts are counted apart).
    :param timeouts: alive -> timed-out transitions, by message.
    :param safe_state_entries: times the node entered its safe state (the TCU).
    :param address_conflicts: frames under the node's own source address that it did
        not send; ``None`` where the node does not count them.
    :param frames_lost: frames lost on the way, by message (counter steps within the
        message's max delta: the next frame was accepted; counted, not invalidating).
    :param streams_invalid: times a received stream of the message became INVALID
        (E2E state, :mod:`dbc.e2e_state`: too many counter/checksum errors), by message.
    :param sim_refused: lockstep SIM frames the node's driver refused, by kind
        (``foreign_session``: of another run's session, or forged).
    """

    rejected: Mapping[str, int] = field(default_factory=dict)
    timeouts: Mapping[str, int] = field(default_factory=dict)
    safe_state_entries: int = 0
    address_conflicts: int | None = None
    frames_lost: Mapping[str, int] = field(default_factory=dict)
    streams_invalid: Mapping[str, int] = field(default_factory=dict)
    sim_refused: Mapping[str, int] = field(default_factory=dict)

    @classmethod
    def from_json(cls, data: Mapping[str, object]) -> BusReport:
        """The report as :meth:`as_json` wrote it.

        :raises ValueError: a field has the wrong type.
        """

        def counts(key: str) -> dict[str, int]:
            value = data.get(key, {})
            if not isinstance(value, Mapping) or not all(
                isinstance(n, int) for n in value.values()
            ):
                raise ValueError(f"bus report: {key} is not a table of counts")
            return {str(k): int(n) for k, n in value.items()}

        entries = data.get("safe_state_entries", 0)
        conflicts = data.get("address_conflicts")
        if not isinstance(entries, int) or not (conflicts is None or isinstance(conflicts, int)):
            raise ValueError("bus report: safe_state_entries/address_conflicts not counts")
        return cls(
            counts("rejected"),
            counts("timeouts"),
            entries,
            conflicts,
            counts("frames_lost"),
            counts("streams_invalid"),
            counts("sim_refused"),
        )

    def as_json(self) -> dict[str, object]:
        """Non-zero counts only; ``address_conflicts`` absent where not counted."""
        out: dict[str, object] = {
            "rejected": {k: n for k, n in sorted(self.rejected.items()) if n},
            "timeouts": {k: n for k, n in sorted(self.timeouts.items()) if n},
            "safe_state_entries": self.safe_state_entries,
            "frames_lost": {k: n for k, n in sorted(self.frames_lost.items()) if n},
            "streams_invalid": {k: n for k, n in sorted(self.streams_invalid.items()) if n},
            "sim_refused": {k: n for k, n in sorted(self.sim_refused.items()) if n},
        }
        if self.address_conflicts is not None:
            out["address_conflicts"] = self.address_conflicts
        return out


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

    def bus_report(self) -> BusReport | None:
        """The node's account of the bus so far; ``None`` if it keeps none."""
        return None

    def refuse_sim(self, kind: str) -> None:  # noqa: B027 - optional hook
        """The lockstep driver refused a SIM frame of this kind (``foreign_session``)
        and did not act on it; a node that keeps a :class:`BusReport` counts it."""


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
        #: SIM frames the lockstep driver refused, by kind (:meth:`refuse_sim`)
        self.sim_refused: dict[str, int] = {}

    def receive(self, msg: can.Message, now_ms: int) -> None:
        decoded = self.parser.parse(msg, now_ms)
        if decoded is not None:
            self.on_message(decoded, now_ms)

    @abstractmethod
    def on_message(self, frame: Decoded, now_ms: int) -> None:
        """Act on an accepted frame."""

    def bus_report(self) -> BusReport:
        """The parser's rejections by kind, its message time-outs, the frames under
        the node's own addresses that it did not send (address conflicts), the frames
        lost and the streams that went INVALID, by message."""
        rejected: dict[str, int] = {}
        conflicts = 0
        for (_, reason), n in self.parser.rejections.items():
            if reason is Reject.ADDRESS_CONFLICT:
                conflicts += n
            else:
                rejected[reason.value] = rejected.get(reason.value, 0) + n
        return BusReport(
            rejected=rejected,
            timeouts=dict(self.parser.health.timeouts),
            address_conflicts=conflicts,
            frames_lost=dict(self.parser.frames_lost),
            streams_invalid=dict(self.parser.streams_invalid),
            sim_refused=dict(self.sim_refused),
        )

    def refuse_sim(self, kind: str) -> None:
        self.sim_refused[kind] = self.sim_refused.get(kind, 0) + 1

    def pack(self, name: str, signals: Mapping[str, float]) -> can.Message:
        """Pack ``name`` as the identity of this process that sends it."""
        try:
            pack = self._pack_of[name]
        except KeyError:  # not scheduled here: as before, the sender lookup fails
            return self.packers[self._sender_of[name]].pack(name, signals)
        return pack(name, signals)
