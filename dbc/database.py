"""The bus contract: the DBC file and what the nodes derive from it.

The DBC (``dbc/hev_amt.dbc``) is the single source of truth for frame IDs,
scalings, ranges, cycle times, source addresses and E2E protection. This
module loads it strictly once (:func:`load`) and builds a :class:`Contract`
with the lookups every node needs:

* J1939 identity of each message (priority, PGN, destination, default sender);
* receive lookup by PGN (and destination for PDU1 PGNs), so a frame is found
  whatever source address sent it, as J1939 receivers do;
* node source addresses (node attribute ``NmStationAddress``);
* cycle time (``GenMsgCycleTime``), E2E profile (``E2EProfile``) and E2E stream
  state parameters (``E2EMaxDeltaCounter``, ``E2EInvalidAfterErrors``,
  ``E2EValidAfterFrames``; :mod:`dbc.e2e_state`) per message.

No frame ID, scale or period is written anywhere else in the project.
"""

from __future__ import annotations

import enum
import functools
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

import cantools
from cantools.database.can import Database, Message

from dbc import j1939
from dbc.e2e_state import StreamConfig
from dbc.errors import ContractError

#: Path of the project's DBC file, shipped inside the package.
DBC_PATH = Path(__file__).with_name("hev_amt.dbc")

#: Messages that belong to the simulation's lockstep protocol, not to the vehicle.
SIM_MESSAGES = frozenset({"SIM_SYNC", "SIM_ACK"})

#: Names reserved for the E2E signals (see :mod:`dbc.e2e`).
COUNTER_SIGNAL = "Counter"
CHECKSUM_SIGNAL = "Checksum"  # J1939-71 TSC1 nibble checksum
CRC_SIGNAL = "CRC"  # CRC-8 SAE J1850


#: The E2E stream state attributes (dbc.e2e_state.StreamConfig's fields): DBC name,
#: lowest and highest value allowed. Max delta 14 at most: with a 4-bit counter a
#: delta of 15 is one frame behind (stale), 0 a repeat.
E2E_STREAM_ATTRIBUTES = {
    "max_delta": ("E2EMaxDeltaCounter", 1, 14),
    "invalid_after_errors": ("E2EInvalidAfterErrors", 1, 255),
    "valid_after_frames": ("E2EValidAfterFrames", 1, 255),
}
#: Used only for a DBC that does not define the attributes at all (the project's
#: defines them with these defaults, and the reasons, in BA_DEF_DEF_; docs/design.md 3).
E2E_STREAM_DEFAULT = StreamConfig(max_delta=3, invalid_after_errors=3, valid_after_frames=4)


class E2EProfile(enum.Enum):
    """End-to-end protection of a message (DBC message attribute ``E2EProfile``)."""

    NONE = "none"
    J1939_TSC1 = "J1939_TSC1"  # 4-bit counter + 4-bit checksum, J1939-71 (SPN 4206/4207)
    CRC8_SAE_J1850 = "CRC8_SAE_J1850"  # 4-bit counter + CRC-8 poly 0x1D


@dataclass(frozen=True)
class MessageSpec:
    """Everything the bus layer needs about one message, derived from the DBC once."""

    name: str
    message: Message  # the cantools message (signals, encode/decode)
    priority: int
    pgn: int
    #: Destination address for PDU1 PGNs (PF < 240), ``None`` for PDU2 broadcasts.
    destination: int | None
    #: Source address in the DBC frame ID (the primary sender).
    default_source: int
    senders: tuple[str, ...]
    cycle_ms: int
    e2e: E2EProfile
    dlc: int
    #: the E2E state parameters of its received streams (used with an E2E profile)
    e2e_stream: StreamConfig = E2E_STREAM_DEFAULT

    @property
    def key(self) -> int:
        """Receive lookup key: PGN with the destination folded in for PDU1."""
        return _lookup_key(self.pgn, self.destination)

    def frame_id(self, source_address: int) -> int:
        """29-bit identifier of this message sent from ``source_address``."""
        return j1939.frame_id(self.priority, self.pgn, source_address, self.destination)


def _lookup_key(pgn: int, destination: int | None) -> int:
    return pgn if destination is None else (pgn << 8) | destination


class Contract:
    """Lookups derived from a loaded DBC; immutable after construction.

    :param db: a database loaded with ``strict=True``.
    :raises ContractError: if a message or node lacks an attribute the contract requires.
    """

    def __init__(self, db: Database) -> None:
        self.db = db
        self.node_address: dict[str, int] = {}
        for node in db.nodes:
            attrs = node.dbc.attributes if node.dbc is not None else {}
            if "NmStationAddress" not in attrs:
                raise ContractError(f"node {node.name} has no NmStationAddress attribute")
            self.node_address[node.name] = int(attrs["NmStationAddress"].value)
        self.node_by_address: dict[int, str] = {sa: n for n, sa in self.node_address.items()}
        if len(self.node_by_address) != len(self.node_address):
            raise ContractError("two nodes share a source address")
        self.messages: dict[str, MessageSpec] = {}
        self._by_key: dict[int, MessageSpec] = {}
        e2e_default = E2EProfile.NONE.value
        definitions = db.dbc.attribute_definitions if db.dbc is not None else {}
        if "E2EProfile" in definitions and definitions["E2EProfile"].default_value is not None:
            e2e_default = str(definitions["E2EProfile"].default_value)
        stream_default = _stream_default(definitions)
        for message in db.messages:
            spec = _message_spec(message, e2e_default, stream_default)
            self.messages[spec.name] = spec
            if spec.key in self._by_key:
                raise ContractError(f"{spec.name} and {self._by_key[spec.key].name} share a PGN")
            self._by_key[spec.key] = spec
            for sender in spec.senders:
                if sender not in self.node_address:
                    raise ContractError(f"{spec.name}: sender {sender} is not a DBC node")

    def message(self, name: str) -> MessageSpec:
        """The spec of message ``name``.

        :raises KeyError: with the list of valid names if ``name`` is unknown.
        """
        try:
            return self.messages[name]
        except KeyError:
            raise KeyError(f"unknown message {name!r}; known: {', '.join(self.messages)}") from None

    def lookup(self, arbitration_id: int) -> MessageSpec | None:
        """Find the message of a received 29-bit ID, whatever its source address.

        :returns: the spec, or ``None`` for an ID the DBC does not define.
        """
        key = _lookup_key(j1939.pgn(arbitration_id), j1939.destination(arbitration_id))
        return self._by_key.get(key)

    def sent_by(self, node: str) -> tuple[MessageSpec, ...]:
        """Messages whose DBC senders include ``node``."""
        return tuple(s for s in self.messages.values() if node in s.senders)

    def period_ms(self, nodes: Iterable[str]) -> int:
        """Participation period of a process sending as ``nodes``: the greatest
        common divisor of the cycle times of their vehicle messages (docs/design.md 4).

        :raises ContractError: if the nodes send no periodic vehicle message.
        """
        cycles = [
            s.cycle_ms
            for node in nodes
            for s in self.sent_by(node)
            if s.name not in SIM_MESSAGES and s.cycle_ms > 0
        ]
        if not cycles:
            raise ContractError(f"{', '.join(nodes)} send no periodic message")
        return functools.reduce(math.gcd, cycles)

    def reference_torque_nm(self, node: str = "ENG") -> float:
        """Engine reference torque (J1939 SPN 544) from the node attribute
        ``EngReferenceTorque``: the 100 % of every engine percent-torque signal."""
        for n in self.db.nodes:
            if n.name == node and n.dbc is not None and "EngReferenceTorque" in n.dbc.attributes:
                return float(n.dbc.attributes["EngReferenceTorque"].value)
        raise ContractError(f"node {node} has no EngReferenceTorque attribute")


def _attribute_int(where: str, name: str, value: object, low: int, high: int) -> int:
    """An INT attribute's value, checked against the range the contract allows.

    :raises ContractError: not a whole number, or outside ``low``..``high``.
    """
    if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
        raise ContractError(f"{where}: {name} must be a whole number {low}..{high}, not {value!r}")
    return value


def _stream_default(definitions: Mapping[str, object]) -> StreamConfig:
    """The E2E stream parameters of a message that sets none: the DBC's BA_DEF_DEF_
    (or :data:`E2E_STREAM_DEFAULT` for an attribute the DBC does not define)."""
    values: dict[str, int] = {}
    for field, (name, low, high) in E2E_STREAM_ATTRIBUTES.items():
        definition = definitions.get(name)
        if definition is None:
            values[field] = getattr(E2E_STREAM_DEFAULT, field)
            continue
        default = getattr(definition, "default_value", None)
        values[field] = _attribute_int(f"BA_DEF_DEF_ {name}", name, default, low, high)
    return StreamConfig(**values)


def _stream_config(
    message: Message, attrs: Mapping[str, object], default: StreamConfig
) -> StreamConfig:
    """The message's own E2E stream parameters where it sets them (BA_ ... BO_)."""
    values: dict[str, int] = {}
    for field, (name, low, high) in E2E_STREAM_ATTRIBUTES.items():
        attribute = attrs.get(name)
        if attribute is None:
            values[field] = getattr(default, field)
        else:
            value = getattr(attribute, "value", None)
            values[field] = _attribute_int(message.name, name, value, low, high)
    return StreamConfig(**values)


def _message_spec(message: Message, e2e_default: str, stream_default: StreamConfig) -> MessageSpec:
    if not message.is_extended_frame:
        raise ContractError(f"{message.name}: every frame of the contract is 29-bit J1939")
    frame_id = message.frame_id
    if message.cycle_time is None:
        raise ContractError(f"{message.name} has no GenMsgCycleTime")
    attrs = message.dbc.attributes if message.dbc is not None else {}
    profile_value: object = e2e_default
    if "E2EProfile" in attrs:
        attribute = attrs["E2EProfile"]
        profile_value = attribute.value
        choices = attribute.definition.choices
        if isinstance(profile_value, int) and choices and 0 <= profile_value < len(choices):
            profile_value = choices[profile_value]  # cantools gives ENUM values as indices
    try:
        e2e = E2EProfile(str(profile_value))
    except ValueError:
        raise ContractError(f"{message.name}: unknown E2EProfile {profile_value!r}") from None
    names = {s.name for s in message.signals}
    if e2e is E2EProfile.J1939_TSC1 and not {COUNTER_SIGNAL, CHECKSUM_SIGNAL} <= names:
        raise ContractError(f"{message.name}: J1939_TSC1 needs Counter and Checksum signals")
    if e2e is E2EProfile.CRC8_SAE_J1850:
        if not {COUNTER_SIGNAL, CRC_SIGNAL} <= names:
            raise ContractError(f"{message.name}: CRC8_SAE_J1850 needs Counter and CRC signals")
        crc = message.get_signal_by_name(CRC_SIGNAL)
        if crc.length != 8 or crc.start % 8 != 0 or crc.byte_order != "little_endian":
            raise ContractError(f"{message.name}: CRC must be one whole byte")
    return MessageSpec(
        name=message.name,
        message=message,
        priority=j1939.priority(frame_id),
        pgn=j1939.pgn(frame_id),
        destination=j1939.destination(frame_id),
        default_source=j1939.source_address(frame_id),
        senders=tuple(message.senders),
        cycle_ms=int(message.cycle_time),
        e2e=e2e,
        dlc=message.length,
        e2e_stream=_stream_config(message, attrs, stream_default),
    )


@functools.cache
def load(path: str | None = None) -> Contract:
    """Load the DBC strictly (once per path) and build its :class:`Contract`.

    :param path: a DBC file; the project's ``hev_amt.dbc`` when ``None``.
    :raises ContractError: if the file cannot be parsed or breaks the contract.
    """
    file = Path(path) if path is not None else DBC_PATH
    try:
        db = cantools.database.load_file(str(file), strict=True)
    except (OSError, cantools.database.UnsupportedDatabaseFormatError) as exc:
        raise ContractError(f"cannot load {file}: {exc}") from exc
    if not isinstance(db, Database):
        raise ContractError(f"{file} is not a CAN database")
    return Contract(db)


def signal_ranges(message: Message) -> Mapping[str, tuple[float, float]]:
    """Physical (min, max) of every signal with a range in the DBC."""
    out: dict[str, tuple[float, float]] = {}
    for s in message.signals:
        if s.minimum is not None and s.maximum is not None:
            out[s.name] = (float(s.minimum), float(s.maximum))
    return out


def received_by(contract: Contract, node: str) -> tuple[str, ...]:
    """Names of the vehicle messages whose DBC receivers include ``node``."""
    return tuple(
        s.name
        for s in contract.messages.values()
        if node in s.message.receivers and s.name not in SIM_MESSAGES
    )
