"""The lockstep protocol's frames and timings (docs/design.md section 4).

SIM_SYNC(k, state, session, culprit) is sent by the time master
(:data:`MASTER_NODE`) after its frames of tick ``k``; SIM_ACK(k, node, kind,
session) by each participant after its step ``k`` (kind ``TICK_DONE``), or (kind
``JOIN``) every :data:`JOIN_RESEND_S` until the first SIM_SYNC. Both carry the
run's session value (chosen by the bench per run, :func:`new_session`): a driver
acts only on SIM frames of its own session and counts the others
(:data:`FOREIGN_SESSION`). An Abort names the node the master gave up on
(``SimCulprit``). :class:`SimFrames` packs and reads both; the states and kinds
are the DBC's value tables (:class:`~dbc.enums.SimState`,
:class:`~dbc.enums.AckKind`). The drivers are in :mod:`dbc.runtime.lockstep`
(and, in one process, :mod:`dbc.runtime.inproc`).
"""

from __future__ import annotations

import os
import secrets

import can

from dbc.codec import BitLayout, Packer, extended_frame
from dbc.database import Contract
from dbc.enums import AckKind, SimState
from dbc.j1939 import pgn, source_address

LOCKSTEP_TIMEOUT_S = 2.0  # s of wall time without the awaited SIM frame (docs/design.md 4)
JOIN_TIMEOUT_S = 30.0  # s for every participant to join (process start-up included)
JOIN_RESEND_S = 0.1  # s between a participant's Join announcements
WATCHDOG_S = 0.2  # s: a waiting participant consults its watchdog at least this often
SYNC_RESEND_S = 0.25  # s without every awaited SIM_ACK before SIM_SYNC(k) is said again
MASTER_NODE = "PLANT"  # DBC node that sends SIM_SYNC
#: SimSession of nodes started without one; the bench never chooses it
SESSION_UNSET = 0
#: the environment variable a node takes its session from when ``--session`` is absent
SESSION_ENV = "HEVAMT_SESSION"
NO_CULPRIT = 0xFF  # SimCulprit: no node named
#: kind under which a driver counts a SIM frame of another session (RuntimeStats.sim_refused)
FOREIGN_SESSION = "foreign_session"


def session_max(contract: Contract) -> int:
    """The largest session value both SIM_SYNC and SIM_ACK carry (from the DBC)."""
    return min(
        (1 << contract.message(name).message.get_signal_by_name("SimSession").length) - 1
        for name in ("SIM_SYNC", "SIM_ACK")
    )


def new_session(contract: Contract) -> int:
    """A random session value for one run, never :data:`SESSION_UNSET`."""
    return 1 + secrets.randbelow(session_max(contract))


def parse_session(text: str, contract: Contract, source: str = "--session") -> int:
    """A session value given by the user (decimal, or hex with 0x).

    :raises ValueError: one line naming ``source``, the value and the allowed range.
    """
    top = session_max(contract)
    try:
        value = int(text.strip(), 0)
    except ValueError:
        value = -1
    if not 1 <= value <= top:
        raise ValueError(f"{source}={text}: not a session value, allowed 1..{top}")
    return value


def session_from_env(contract: Contract) -> int | None:
    """The session in :data:`SESSION_ENV`; ``None`` if it is not set (or empty).

    :raises ValueError: it is set to something that is no session value.
    """
    text = os.environ.get(SESSION_ENV, "").strip()
    return parse_session(text, contract, SESSION_ENV) if text else None


class SimFrames:
    """Packs and reads the SIM_SYNC / SIM_ACK frames of the lockstep protocol.

    Both are plain unsigned integer layouts without E2E: the tick is shifted into
    the constant rest of the frame (padding, state or node and kind, session,
    culprit), as :class:`~dbc.codec.BitLayout` places it; start-up checks those
    bytes against the packer's and falls back to the packer if they differ.

    :param session: the run's session value, sent in every frame; the drivers
        compare a frame's session (:meth:`read_sync`, :meth:`read_ack`) with it.
    :raises ValueError: ``session`` does not fit ``SimSession``.
    """

    def __init__(self, contract: Contract, identity: str, session: int = SESSION_UNSET) -> None:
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
        if not 0 <= session <= min(sync["SimSession"][1], ack["SimSession"][1]):
            raise ValueError(f"session {session} does not fit SimSession")
        self.session = session
        #: (start, mask) of each field read
        self._sync_fields = (
            sync["SimTick"][:2],
            sync["SimState"][:2],
            sync["SimSession"][:2],
        )
        self._culprit_field = sync["SimCulprit"][:2]
        self._ack_fields = (ack["SimTick"][:2], ack["SimAckKind"][:2], ack["SimSession"][:2])
        self._tick_max = min(sync["SimTick"][1], ack["SimTick"][1])

        def bits(field: tuple[int, int, int, float, float], value: int) -> int:
            start, mask = field[:2]
            return (value & mask) << start

        self._sync_start = sync["SimTick"][0]
        self._ack_start = ack["SimTick"][0]
        #: the frame without its tick, per state / kind
        self._sync_rest = {
            s: self._sync_bits.padding
            | bits(sync["SimState"], int(s))
            | bits(sync["SimSession"], session)
            | bits(sync["SimCulprit"], NO_CULPRIT)
            for s in SimState
        }
        self._ack_rest = {
            k: self._ack_bits.padding
            | bits(ack["SimNode"], self.address)
            | bits(ack["SimAckKind"], int(k))
            | bits(ack["SimSession"], session)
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

    def _pack_sync(self, tick: int, state: SimState, culprit: int = NO_CULPRIT) -> can.Message:
        signals = {
            "SimTick": tick,
            "SimState": int(state),
            "SimSession": self.session,
            "SimCulprit": culprit,
        }
        return self.packer.pack("SIM_SYNC", signals)

    def _pack_ack(self, tick: int, kind: AckKind) -> can.Message:
        signals = {
            "SimTick": tick,
            "SimNode": self.address,
            "SimAckKind": int(kind),
            "SimSession": self.session,
        }
        return self.packer.pack("SIM_ACK", signals)

    def sync(self, tick: int, state: SimState, culprit: str | None = None) -> can.Message:
        """SIM_SYNC(tick, state) of this session; an Abort names ``culprit`` (a DBC
        node, the one whose SIM_ACK was missing), else no node."""
        if culprit is not None:
            return self._pack_sync(tick, state, self.contract.node_address.get(culprit, NO_CULPRIT))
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
        return pgn(msg.arbitration_id) == self.sync_pgn and msg.dlc == self.sync_length

    def is_ack(self, msg: can.Message) -> bool:
        return pgn(msg.arbitration_id) == self.ack_pgn and msg.dlc == self.ack_length

    def read_sync(self, msg: can.Message) -> tuple[int, SimState, int]:
        """Tick, state and session of a SIM_SYNC. :raises ValueError: an unknown SimState."""
        acc = int.from_bytes(msg.data, "little")
        (tick_start, tick_mask), (state_start, state_mask), (session_start, session_mask) = (
            self._sync_fields
        )
        try:
            state = _SIM_STATES[(acc >> state_start) & state_mask]
        except KeyError:
            raise ValueError(f"unknown SimState {(acc >> state_start) & state_mask}") from None
        return (acc >> tick_start) & tick_mask, state, (acc >> session_start) & session_mask

    def culprit(self, msg: can.Message) -> str | None:
        """The node a SIM_SYNC names (an Abort's ``SimCulprit``); ``None`` if none."""
        start, mask = self._culprit_field
        address = (int.from_bytes(msg.data, "little") >> start) & mask
        if address == NO_CULPRIT:
            return None
        return self.contract.node_by_address.get(address, f"0x{address:02X}")

    def read_ack(self, msg: can.Message) -> tuple[str, int, AckKind, int]:
        """Sender, tick, kind and session of a SIM_ACK. :raises ValueError: an unknown kind."""
        acc = int.from_bytes(msg.data, "little")
        (tick_start, tick_mask), (kind_start, kind_mask), (session_start, session_mask) = (
            self._ack_fields
        )
        try:
            kind = _ACK_KINDS[(acc >> kind_start) & kind_mask]
        except KeyError:
            raise ValueError(f"unknown SimAckKind {(acc >> kind_start) & kind_mask}") from None
        source = source_address(msg.arbitration_id)
        node = self.contract.node_by_address.get(source, f"0x{source:02X}")
        return node, (acc >> tick_start) & tick_mask, kind, (acc >> session_start) & session_mask


_SIM_STATES = {int(s): s for s in SimState}
_ACK_KINDS = {int(k): k for k in AckKind}


def default_participants(contract: Contract) -> dict[str, int]:
    """Lockstep participants from the DBC: every sender of SIM_ACK, with its
    period (the gcd of its vehicle messages' cycle times)."""
    return {name: contract.period_ms([name]) for name in contract.message("SIM_ACK").senders}
