"""Packer and parser of the bus contract, with E2E counters, checksums and health.

In the manner of opendbc's ``CANPacker``/``CANParser``:

* :class:`Packer` builds a :class:`can.Message` from a message name and physical
  signal values, sets the sender's source address in the ID, fills the rolling
  counter and the checksum or CRC, and saturates values to the DBC range
  (counting each saturation: a request the bus cannot carry is clipped, not
  silently wrapped).
* :class:`Parser` decodes a received frame or rejects it, counting every
  rejection per message and reason (:class:`Reject`): unknown ID, wrong DLC,
  bad checksum, repeated counter or one beyond the message's max delta, the
  node's own echoed frame, a sender not allowed to send that message,
  undecodable or out-of-range data. A counter step within the max delta is
  accepted and its lost frames counted (:attr:`Parser.frames_lost`). Each
  received stream (message and sender) keeps an E2E state (:mod:`dbc.e2e_state`):
  too many errors make it INVALID, which its message's health sees as a time-out.
  It feeds a :class:`~dbc.health.MessageHealth` and exposes :meth:`Parser.valid`.

Two implementations behind that one interface. The reference, here: the bit
placement of :class:`BitLayout` (a loop over the signals; cantools' scale and
offset), the checked pack walk, :func:`dbc.e2e.message_crc`; generic and
readable, checked against cantools by the tests. The fast path,
:mod:`dbc.codec_fast`: the same work generated as straight-line code once per
message layout, taken by default (``fast=True``) wherever it applies (every
message of the shipped DBC); the reference handles the rest (a missing signal,
which it names; a layout the generator has no exact literal for). ``fast=False``
gives the reference alone: the tests compare the two frame by frame.

The codec covers the contract's layouts: little-endian, integer, linear, not
multiplexed (:meth:`BitLayout.supports`); any other message is refused when a
packer or parser is built.

Only whole frames cross this boundary; the cores above see decoded signals.
"""

from __future__ import annotations

import enum
import functools
import math
from collections import Counter
from collections.abc import Callable, Collection, Iterable, Mapping
from typing import NamedTuple, cast

import can
from cantools.database.can import Message, Signal

from dbc import codec_fast
from dbc.database import (
    CHECKSUM_SIGNAL,
    COUNTER_SIGNAL,
    CRC_SIGNAL,
    Contract,
    E2EProfile,
    MessageSpec,
)
from dbc.e2e import (
    COUNTER_MODULO,
    crc_state,
    data_id_bytes,
    j1939_tsc1_checksum,
    message_crc,
)
from dbc.e2e_state import (
    CLEAN,
    CounterCheck,
    StreamConfig,
    StreamState,
    StreamStatus,
    counter_check,
    next_stream_status,
)
from dbc.errors import ContractError, EncodeError
from dbc.health import MessageHealth
from dbc.j1939 import source_address

SignalValues = Mapping[str, float]


class BitLayout:
    """Packs and unpacks an all-little-endian message with shifts and masks: the
    codec's reference bit placement.

    cantools' ``Message.encode``/``decode`` cost about 10 us and 6 us a frame
    here, most of it generic dispatch; the nodes pack and parse thousands of
    frames per simulated second, so the bit placement of the (all Intel,
    non-multiplexed, integer) J1939 messages is done here, while the value
    conversion stays cantools' own (``signal.conversion``). Tests check the
    bytes against cantools for every message. :attr:`fields` is what
    :mod:`dbc.codec_fast` generates its functions from.

    :raises ContractError: for a message :meth:`supports` refuses.
    """

    __slots__ = ("fields", "length", "padding")

    def __init__(self, message: Message) -> None:
        if not self.supports(message):
            raise ContractError(
                f"{message.name}: the codec packs little-endian, integer, linear signals "
                "without multiplexing only"
            )
        self.length = message.length
        used = 0
        for s in message.signals:
            used |= ((1 << s.length) - 1) << s.start
        #: unused bits are sent as 1, J1939's "not available" (cantools' padding=True)
        self.padding = ((1 << (8 * message.length)) - 1) & ~used
        #: (name, start bit, mask, sign bit or 0, scale, offset) per signal, in order
        self.fields: tuple[codec_fast.Field, ...] = tuple(
            (
                s.name,
                s.start,
                (1 << s.length) - 1,
                (1 << (s.length - 1)) if s.is_signed else 0,
                s.conversion.scale,
                s.conversion.offset,
            )
            for s in message.signals
        )

    @staticmethod
    def supports(message: Message) -> bool:
        """True for messages this layout reproduces exactly: little-endian,
        integer, linear (or identity) conversions, no multiplexing."""
        return not message.is_multiplexed() and all(
            s.byte_order == "little_endian"
            and not s.is_float
            and not s.is_multiplexer
            and type(s.conversion).__name__
            in (
                "LinearIntegerConversion",
                "IdentityConversion",
                "NamedSignalConversion",
                "LinearConversion",
            )
            for s in message.signals
        )

    def encode(self, values: Mapping[str, float]) -> bytearray:
        # raw = round((value - offset) / scale): cantools' numeric_scaled_to_raw
        acc = self.padding
        for name, start, mask, _, scale, offset in self.fields:
            acc |= (round((values[name] - offset) / scale) & mask) << start
        return bytearray(acc.to_bytes(self.length, "little"))

    def decode(self, data: bytes | bytearray) -> dict[str, float]:
        # value = raw * scale + offset: cantools' raw_to_scaled without choices
        acc = int.from_bytes(data, "little")
        out: dict[str, float] = {}
        for name, start, mask, sign_bit, scale, offset in self.fields:
            raw = (acc >> start) & mask
            if sign_bit and raw & sign_bit:
                raw -= mask + 1
            out[name] = raw * scale + offset
        return out


class Reject(enum.Enum):
    """Why a received frame was dropped."""

    NOT_DATA_FRAME = "not_data_frame"  # remote, error, standard-ID or CAN FD frame
    UNKNOWN_ID = "unknown_id"
    #: a frame under one of this node's own source addresses that it did not send
    #: (J1939-81 address conflict: a second sender, a replay, a spoof); the drivers
    #: drop the node's true echoes before the parser (dbc.runtime.bus_io.EchoFilter)
    ADDRESS_CONFLICT = "address_conflict"
    FOREIGN_SOURCE = "foreign_source"  # sender address not allowed for this message
    WRONG_DLC = "wrong_dlc"
    BAD_CHECKSUM = "bad_checksum"
    COUNTER_REPEATED = "counter_repeated"
    #: the counter stepped beyond the message's max delta (E2EMaxDeltaCounter): a
    #: stale or replayed frame, or more lost frames than the contract lets through;
    #: a step within the max delta is accepted (Parser.frames_lost)
    COUNTER_SKIPPED = "counter_skipped"
    BAD_DATA = "bad_data"  # cannot be decoded
    OUT_OF_RANGE = "out_of_range"  # a signal outside its DBC range


class Decoded(NamedTuple):
    """An accepted frame: message name, sender address and physical values."""

    name: str
    source: int
    signals: dict[str, float]


#: builds a Decoded from its three fields without the Python-level ``__new__``
#: (a third of the cost of a frozen dataclass; one per accepted frame)
_new_tuple = tuple.__new__


class _E2ELayout:
    """Where the counter and checksum sit in one message's payload."""

    __slots__ = (
        "checksum_byte",
        "checksum_shift",
        "counter_byte",
        "counter_shift",
        "crc8",
        "crc_byte",
        "crc_covered",
        "data_id",
        "data_id_state",
        "profile",
    )

    def __init__(self, spec: MessageSpec, fast: bool = True) -> None:
        self.profile = spec.e2e
        self.data_id = data_id_bytes(spec.pgn)
        self.data_id_state = crc_state(self.data_id)  # the constant prefix, once
        self.counter_byte = self.counter_shift = 0
        self.crc_byte = self.checksum_byte = self.checksum_shift = 0
        #: CRC-8 SAE J1850 of the data ID and the payload around the CRC byte:
        #: :func:`dbc.e2e.message_crc`, or with ``fast`` the same as straight-line
        #: code for this layout (the hot path of every pack and parse; payloads of
        #: the message's length only); ``None`` without a CRC
        self.crc8: Callable[[bytes | bytearray], int] | None = None
        #: the payload bytes the CRC covers, in order (all but the CRC byte)
        self.crc_covered: tuple[int, ...] = ()
        if spec.e2e is E2EProfile.NONE:
            return
        counter = spec.message.get_signal_by_name(COUNTER_SIGNAL)
        self.counter_byte, self.counter_shift = divmod(counter.start, 8)
        if spec.e2e is E2EProfile.CRC8_SAE_J1850:
            self.crc_byte = spec.message.get_signal_by_name(CRC_SIGNAL).start // 8
            self.crc_covered = tuple(i for i in range(spec.message.length) if i != self.crc_byte)
            if fast:
                self.crc8 = codec_fast.crc8_function(self.crc_covered, self.data_id_state)
            else:
                self.crc8 = functools.partial(
                    message_crc,
                    self.data_id,
                    crc_byte=self.crc_byte,
                    data_id_state=self.data_id_state,
                )
        else:
            checksum = spec.message.get_signal_by_name(CHECKSUM_SIGNAL)
            self.checksum_byte, self.checksum_shift = divmod(checksum.start, 8)

    def seal(self, arbitration_id: int, data: bytearray) -> None:
        """Write the checksum or CRC into ``data`` (counter already set)."""
        if self.crc8 is not None:
            data[self.crc_byte] = self.crc8(data)
        elif self.profile is E2EProfile.J1939_TSC1:
            mask = 0x0F << self.checksum_shift
            data[self.checksum_byte] &= ~mask & 0xFF
            checksum = j1939_tsc1_checksum(arbitration_id, data)
            data[self.checksum_byte] |= checksum << self.checksum_shift

    def intact(self, arbitration_id: int, data: bytes | bytearray) -> bool:
        if self.crc8 is not None:
            return data[self.crc_byte] == self.crc8(data)
        if self.profile is E2EProfile.J1939_TSC1:
            got = (data[self.checksum_byte] >> self.checksum_shift) & 0x0F
            return got == j1939_tsc1_checksum(arbitration_id, data)
        return True


class _TxMessage:
    """Pre-computed packing data of one message for one sender."""

    __slots__ = ("bits", "e2e", "fast_pack", "frame_id", "has_e2e", "limits", "name")

    def __init__(self, spec: MessageSpec, source_address: int, fast: bool) -> None:
        self.name = spec.name
        self.bits = BitLayout(spec.message)
        self.frame_id = spec.frame_id(source_address)
        self.e2e = _E2ELayout(spec, fast)
        self.has_e2e = spec.e2e is not E2EProfile.NONE
        reserved = {COUNTER_SIGNAL, CHECKSUM_SIGNAL, CRC_SIGNAL} if self.has_e2e else set()
        #: (signal, low, high) in signal order, the E2E signals left out: what the
        #: checked walk goes through per frame (no DBC range: unbounded)
        self.limits = tuple(
            (
                s.name,
                float(s.minimum) if s.minimum is not None else -math.inf,
                float(s.maximum) if s.maximum is not None else math.inf,
            )
            for s in spec.message.signals
            if s.name not in reserved
        )
        #: the generated pack (dbc.codec_fast.pack_function), counter and CRC
        #: included: (values, counter, clip) -> payload; only for messages whose
        #: signals all have finite ranges (then a value inside its range is finite)
        #: and a 4-bit raw counter
        self.fast_pack: codec_fast.PackPayload | None = None
        if fast:
            self.fast_pack = self._fast_pack()

    def _fast_pack(self) -> codec_fast.PackPayload | None:
        if not all(math.isfinite(b) for _, low, high in self.limits for b in (low, high)):
            return None
        placement = {f[0]: f[1:] for f in self.bits.fields}
        fields = tuple(
            (n, low, high, *_start_mask_scale_offset(placement[n])) for n, low, high in self.limits
        )
        base = self.bits.padding
        counter_start = None
        if self.has_e2e:
            check = CRC_SIGNAL if self.e2e.profile is E2EProfile.CRC8_SAE_J1850 else CHECKSUM_SIGNAL
            base |= _raw_bits(placement[check], 0)
            start, mask, _, scale, offset = placement[COUNTER_SIGNAL]
            if (scale, offset, mask) != (1, 0, COUNTER_MODULO - 1):
                return None  # the raw counter is not the 4-bit value: the checked walk
            counter_start = start
        crc = None
        if self.e2e.crc8 is not None:
            crc = (self.e2e.crc_byte, self.e2e.crc_covered, self.e2e.data_id_state)
        return codec_fast.pack_function(
            self.name, fields, base, self.bits.length, counter_start, crc
        )


def _start_mask_scale_offset(
    field: tuple[int, int, int, float, float],
) -> tuple[int, int, float, float]:
    start, mask, _, scale, offset = field
    return start, mask, scale, offset


def _raw_bits(field: tuple[int, int, int, float, float], value: float) -> int:
    """The bits of ``value`` in its field, as :meth:`BitLayout.encode` places them."""
    start, mask, _, scale, offset = field
    return (round((value - offset) / scale) & mask) << start


def _check_message_signature() -> bool:
    """The frames are built with positional arguments (half the cost of keywords):
    check python-can's parameter order once."""
    import inspect

    names = list(inspect.signature(can.Message).parameters)[:8]
    return names == [
        "timestamp",
        "arbitration_id",
        "is_extended_id",
        "is_remote_frame",
        "is_error_frame",
        "channel",
        "dlc",
        "data",
    ]


_POSITIONAL_MESSAGE = _check_message_signature()


class Packer:
    """Builds frames sent by one node (one source address).

    :param contract: the loaded bus contract.
    :param node: the DBC node name whose source address goes into the IDs.
    :param fast: pack with the generated functions where they apply
        (:mod:`dbc.codec_fast`); ``False``: the reference walk alone (same frames).
    :raises KeyError: if ``node`` is not a DBC node.
    :raises ContractError: a message the codec does not support.
    """

    def __init__(self, contract: Contract, node: str, *, fast: bool = True) -> None:
        if node not in contract.node_address:
            raise KeyError(f"unknown node {node!r}; known: {', '.join(contract.node_address)}")
        self.node = node
        self.source_address = contract.node_address[node]
        self._tx = {
            spec.name: _TxMessage(spec, self.source_address, fast)
            for spec in contract.messages.values()
        }
        self._counters: dict[str, int] = {}
        #: (message, signal) -> number of values clipped to the DBC range.
        self.saturations: Counter[tuple[str, str]] = Counter()
        self._clip = self._saturated  # bound once: the generated pack's clip

    def reset(self) -> None:
        """Restart every rolling counter at 0 (as after an ECU power-up)."""
        self._counters.clear()

    def pack(self, name: str, signals: SignalValues) -> can.Message:
        """Build message ``name`` from physical values.

        Counter and checksum are filled in; values outside the DBC range are
        clipped to it and counted in :attr:`saturations`.

        :raises EncodeError: unknown message, a missing signal or a non-finite value.
        """
        try:
            tx = self._tx[name]
        except KeyError:
            raise EncodeError(f"unknown message {name!r}") from None
        fast_pack = tx.fast_pack
        if fast_pack is None:
            return self._pack_checked(tx, name, signals)
        counters = self._counters
        counter = (counters.get(name, -1) + 1) % COUNTER_MODULO if tx.has_e2e else 0
        try:
            data = fast_pack(signals, counter, self._clip)
        except KeyError:  # a missing signal: the checked walk names it
            return self._pack_checked(tx, name, signals)
        if tx.has_e2e:
            counters[name] = counter
            if tx.e2e.crc8 is None:  # J1939 TSC1 checksum over the whole frame
                tx.e2e.seal(tx.frame_id, data)
        return extended_frame(tx.frame_id, data)

    def _saturated(self, name: str, signal: str, value: float, low: float, high: float) -> float:
        """``value``, outside [``low``, ``high``], clipped to it and counted.

        :raises EncodeError: ``value`` is not finite.
        """
        if not math.isfinite(value):
            raise EncodeError(f"{name}.{signal} is not finite: {value}")
        self.saturations[(name, signal)] += 1
        return low if value < low else high

    def _pack_checked(self, tx: _TxMessage, name: str, signals: SignalValues) -> can.Message:
        """The reference: each value checked (present, finite) and clipped to its
        range in signal order, then placed by :meth:`BitLayout.encode` with the
        counter, then sealed."""
        values: dict[str, float] = {}
        for signal, low, high in tx.limits:
            try:
                value = signals[signal]
            except KeyError:
                raise EncodeError(f"{name}: missing signal {signal}") from None
            if not (math.isfinite(value) and low <= value <= high):
                value = self._saturated(name, signal, value, low, high)
            values[signal] = value
        if tx.has_e2e:
            counter = self._counters.get(name, -1) + 1
            counter %= COUNTER_MODULO
            self._counters[name] = counter
            values[COUNTER_SIGNAL] = counter
            values[
                CRC_SIGNAL if tx.e2e.profile is E2EProfile.CRC8_SAE_J1850 else CHECKSUM_SIGNAL
            ] = 0
        data = tx.bits.encode(values)
        if tx.has_e2e:
            tx.e2e.seal(tx.frame_id, data)
        return extended_frame(tx.frame_id, data)


def extended_frame(frame_id: int, data: bytearray) -> can.Message:
    """An extended data frame (python-can's keyword call costs twice as much)."""
    if _POSITIONAL_MESSAGE:
        return can.Message(0.0, frame_id, True, False, False, None, len(data), data)
    return can.Message(
        arbitration_id=frame_id, is_extended_id=True, data=data, dlc=len(data), check=False
    )


class _RxMessage:
    __slots__ = (
        "allowed", "decode", "e2e", "fields", "has_e2e", "length", "name", "ranges", "stream"
    )

    def __init__(self, spec: MessageSpec, allowed: frozenset[int], fast: bool) -> None:
        self.name = spec.name
        bits = BitLayout(spec.message)
        #: the bit placement the decoders follow (what dbc.codec_batch reads columns by)
        self.fields = bits.fields
        #: payload of the message's length -> physical values (may raise on garbage):
        #: the generated decode (dbc.codec_fast) or the reference
        self.decode: codec_fast.Decoder = bits.decode
        if fast:
            self.decode = codec_fast.decode_function(bits.fields) or bits.decode
        self.length = spec.dlc
        self.allowed = allowed
        self.e2e = _E2ELayout(spec, fast)
        self.has_e2e = spec.e2e is not E2EProfile.NONE
        self.stream: StreamConfig = spec.e2e_stream
        # half a resolution step of tolerance: the decoded value of a clipped raw value
        self.ranges = tuple(
            (s.name, float(s.minimum) - abs(s.scale) / 2, float(s.maximum) + abs(s.scale) / 2)
            for s in spec.message.signals
            if s.minimum is not None and s.maximum is not None and _can_exceed(s)
        )


def _can_exceed(signal: Signal) -> bool:
    """True if some raw value of the signal decodes outside its DBC range (only
    those signals need a range check on receive)."""
    if signal.is_signed:
        raw_low, raw_high = -(1 << (signal.length - 1)), (1 << (signal.length - 1)) - 1
    else:
        raw_low, raw_high = 0, (1 << signal.length) - 1
    ends = (raw_low * signal.scale + signal.offset, raw_high * signal.scale + signal.offset)
    tolerance = abs(signal.scale) / 2
    assert signal.minimum is not None and signal.maximum is not None
    return min(ends) < signal.minimum - tolerance or max(ends) > signal.maximum + tolerance


_IGNORED = "ignored"  # a known message this node does not consume
_UNKNOWN: tuple[str, None, Reject, None] = ("", None, Reject.UNKNOWN_ID, None)
#: (message name, its receive data, verdict, rolling-counter key (name, source))
_Route = tuple[str, "_RxMessage | None", "Reject | str | None", "tuple[str, int] | None"]
_MAX_ROUTES = 4096


class Parser:
    """Decodes the frames a node consumes and rejects everything it must not act on.

    :param contract: the loaded bus contract.
    :param consumes: names of the messages this node acts on; other known
        messages are ignored silently (they are for other nodes).
    :param own_nodes: DBC names this process sends as; a frame under their
        addresses reaching the parser was sent by someone else and is rejected as
        :attr:`Reject.ADDRESS_CONFLICT` (the drivers have dropped the true echoes).
    :param allowed_senders: per consumed message, the DBC nodes allowed to send
        it; by default the message's DBC senders.
    :param timeouts_ms: overrides of the health timeouts per message.
    :param fast: decode (and check CRCs) with the generated functions
        (:mod:`dbc.codec_fast`); ``False``: the reference alone (same results).
    :raises KeyError: on an unknown message or node name.
    :raises ContractError: a consumed message the codec does not support.
    """

    def __init__(
        self,
        contract: Contract,
        consumes: Iterable[str],
        own_nodes: Collection[str] = (),
        allowed_senders: Mapping[str, Collection[str]] | None = None,
        timeouts_ms: Mapping[str, int] | None = None,
        *,
        fast: bool = True,
    ) -> None:
        self.contract = contract
        self.own_addresses = frozenset(contract.node_address[n] for n in own_nodes)
        allowed_senders = allowed_senders or {}
        self._rx: dict[str, _RxMessage] = {}
        for name in consumes:
            spec = contract.message(name)
            senders = allowed_senders.get(name, spec.senders)
            allowed = frozenset(contract.node_address[s] for s in senders)
            self._rx[name] = _RxMessage(spec, allowed, fast)
        self._last_counter: dict[tuple[str, int], int] = {}
        #: E2E state of the streams that are not clean (dbc.e2e_state.CLEAN: no entry)
        self._streams: dict[tuple[str, int], StreamStatus] = {}
        #: message name -> its streams that are INVALID now
        self._invalid: Counter[str] = Counter()
        self._routes: dict[int, _Route] = {}
        self.health = MessageHealth(
            {n: contract.message(n).cycle_ms for n in self._rx}, timeouts_ms
        )
        #: (message name or ``"0x<id>"``, reason) -> number of frames dropped.
        self.rejections: Counter[tuple[str, Reject]] = Counter()
        #: message name -> number of frames accepted.
        self.accepted: Counter[str] = Counter()
        #: frames of known messages that this node does not consume.
        self.ignored = 0
        #: message name -> frames lost on the way (counter steps 2..max delta: the
        #: frame after the gap was accepted; not counted while its stream is INVALID).
        self.frames_lost: Counter[str] = Counter()
        #: message name -> times one of its streams became INVALID (E2E state).
        self.streams_invalid: Counter[str] = Counter()
        #: message name -> frames that passed their checks while their stream was
        #: INVALID (not acted on; they count towards its recovery).
        self.untrusted: Counter[str] = Counter()

    @property
    def consumes(self) -> tuple[str, ...]:
        return tuple(self._rx)

    def reset(self) -> None:
        """Forget counters, stream states and health (e.g. when a run restarts)."""
        self._last_counter.clear()
        self._streams.clear()
        self._invalid.clear()
        self.health.reset()

    def stream_status(self, name: str, source: int) -> StreamStatus:
        """The E2E state of message ``name`` from source address ``source``."""
        return self._streams.get((name, source), CLEAN)

    def _stream_frame(self, rx: _RxMessage, key: tuple[str, int], frame_ok: bool) -> bool:
        """Advance a stream's E2E state by one frame (:func:`next_stream_status`).

        :returns: True if the stream is VALID afterwards.
        """
        before = self._streams.get(key, CLEAN)
        config = rx.stream
        after = next_stream_status(
            before,
            frame_ok=frame_ok,
            invalid_after_errors=config.invalid_after_errors,
            valid_after_frames=config.valid_after_frames,
        )
        if after is CLEAN:
            self._streams.pop(key, None)
        else:
            self._streams[key] = after
        name = rx.name
        if before.state is not after.state:
            if after.state is StreamState.INVALID:
                self.streams_invalid[name] += 1
                self._invalid[name] += 1
            else:
                self._invalid[name] -= 1
            # the message is not alive while any of its streams is INVALID
            self.health.set_invalid(name, self._invalid[name] > 0)
        return after.state is StreamState.VALID

    def _counter_step(
        self, rx: _RxMessage, key: tuple[str, int], counter: int, previous: int
    ) -> bool:
        """A counter that is not the next one (the slow path): lost frames within the
        max delta are counted and the frame accepted, a repeat or a larger step is
        rejected; either way the stream's E2E state is advanced.

        :returns: True to accept the frame.
        """
        check, lost = counter_check(previous, counter, rx.stream.max_delta)
        name = rx.name
        if check is CounterCheck.LOST:
            if self._stream_frame(rx, key, True):
                self.frames_lost[name] += lost  # only where the frame is taken
                return True
            self.untrusted[name] += 1
            return False
        self._reject(
            name,
            Reject.COUNTER_REPEATED if check is CounterCheck.REPEATED else Reject.COUNTER_SKIPPED,
        )
        self._stream_frame(rx, key, False)
        return False

    def _reject(self, key: str, reason: Reject) -> None:
        self.rejections[(key, reason)] += 1

    def _route(self, arbitration_id: int) -> _Route:
        """Classify an ID once (the verdict depends on the ID alone) and cache it."""
        spec = self.contract.lookup(arbitration_id)
        route: _Route
        if spec is None:
            route = _UNKNOWN
        else:
            source = source_address(arbitration_id)
            rx = self._rx.get(spec.name)
            if source in self.own_addresses:
                route = (spec.name, rx, Reject.ADDRESS_CONFLICT, None)
            elif rx is None:
                route = (spec.name, None, _IGNORED, None)
            elif source not in rx.allowed:
                route = (spec.name, rx, Reject.FOREIGN_SOURCE, None)
            else:
                route = (spec.name, rx, None, (spec.name, source))
        if len(self._routes) < _MAX_ROUTES:  # bounded: garbage IDs cannot grow it forever
            self._routes[arbitration_id] = route
        return route

    def parse(self, msg: can.Message, now_ms: int) -> Decoded | None:
        """Decode ``msg`` received at ``now_ms``, or drop it and count why.

        :returns: the decoded frame, or ``None`` if it was dropped or ignored.
        """
        if msg.is_error_frame or msg.is_remote_frame or not msg.is_extended_id or msg.is_fd:
            self._reject(f"0x{msg.arbitration_id:X}", Reject.NOT_DATA_FRAME)
            return None
        arbitration_id = msg.arbitration_id
        route = self._routes.get(arbitration_id)
        if route is None:
            route = self._route(arbitration_id)
        name, rx, verdict, key = route
        if verdict is not None:
            if verdict is _IGNORED:
                self.ignored += 1
            elif route is _UNKNOWN:
                self._reject(f"0x{arbitration_id:X}", Reject.UNKNOWN_ID)
            else:
                self.rejections[(name, cast(Reject, verdict))] += 1
            return None
        assert rx is not None and key is not None
        data = msg.data
        length = rx.length
        if msg.dlc != length or len(data) != length:
            self._reject(name, Reject.WRONG_DLC)
            return None
        if rx.has_e2e:
            e2e = rx.e2e
            crc8 = e2e.crc8
            if crc8 is not None:
                intact = data[e2e.crc_byte] == crc8(data)
            else:
                intact = e2e.intact(arbitration_id, data)
            if not intact:
                self._reject(name, Reject.BAD_CHECKSUM)
                self._stream_frame(rx, key, False)
                return None
            counter = (data[e2e.counter_byte] >> e2e.counter_shift) & 0x0F
            last_counter = self._last_counter
            previous = last_counter.get(key)
            last_counter[key] = counter  # resynchronised on this one, whatever its step
            if previous is not None and (counter - previous) % COUNTER_MODULO != 1:
                if not self._counter_step(rx, key, counter, previous):
                    return None
            elif self._streams and key in self._streams:  # not clean: count it as good
                if not self._stream_frame(rx, key, True):
                    self.untrusted[name] += 1
                    return None
        try:
            signals = rx.decode(data)
        except Exception:  # a decoder failing on garbage: counted, never raised
            self._reject(name, Reject.BAD_DATA)
            return None
        for signal, low, high in rx.ranges:
            value = signals[signal]
            if not low <= value <= high:
                self._reject(name, Reject.OUT_OF_RANGE)
                return None
        # MessageHealth.seen (every consumed message is watched), without the call
        self.health._last[name] = now_ms
        self.accepted[name] += 1
        return _new_tuple(Decoded, (name, key[1], signals))  # key: (name, source address)

    def valid(self, now_ms: int, names: Iterable[str] | None = None) -> bool:
        """True when every consumed message (or each of ``names``) is alive."""
        return self.health.valid(now_ms, names)

    @property
    def rejected_total(self) -> int:
        return sum(self.rejections.values())
