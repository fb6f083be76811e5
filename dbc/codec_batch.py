"""The parser over a whole run's frames at once: columns in, one array per signal out.

:meth:`dbc.codec.Parser.parse` takes one frame at a time; a run log holds half a
million. :func:`parse_table` gives the verdicts ``parse`` would give frame by frame, in
frame order, for a :class:`FrameTable` (the frames as columns): the same frames
accepted with the same values, the same rejections counted, and the parser left as
``parse`` would leave it (rolling counters, stream states, health, counts).

How: frames are grouped by received stream (message and sender, the key the parser
keeps its counters under; streams never share state). A stream whose frames all pass
the E2E check (intact CRC or checksum, every counter step 1, its state clean) is the
common case and is decoded with numpy, the same numbers as the decoders of
:mod:`dbc.codec` (``raw * scale + offset`` as Python computes it: integers exact,
then one float conversion, or a float product and sum, each correctly rounded); a
stream with anything else (a bad CRC, a lost or repeated frame, a layout wider than
64 bits) goes frame by frame through ``parse`` itself. ``fast=False`` gives ``parse``
over every frame in order: the reference the tests compare with.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import can
import numpy as np

from dbc.codec import _IGNORED, _UNKNOWN, Parser, Reject, _RxMessage
from dbc.e2e import COUNTER_MODULO, CRC8_TABLE, CRC8_XOR_OUT

_CRC8 = np.asarray(CRC8_TABLE, dtype=np.uint8)
#: largest raw field decoded in int64 arithmetic (wider ones go through ``parse``)
_MAX_FIELD_BITS = 52


@dataclass(frozen=True)
class FrameTable:
    """Frames in the order they were heard, as columns (one entry per frame).

    :param timestamp_s: time of each frame, s (as the log or the recorder gives it).
    :param arbitration_id: the CAN identifier (uint32).
    :param is_extended_id: 29-bit identifier.
    :param is_remote_frame: remote frame.
    :param is_error_frame: error frame.
    :param is_fd: CAN FD frame.
    :param is_rx: heard (``False``: sent by the recording node).
    :param dlc: the frame's DLC as python-can gives it (bytes for CAN FD).
    :param length: payload bytes of each frame.
    :param data: the payloads, one row per frame, zero-padded to the longest (uint8).
    :param channel: each frame's channel, python-can numbering (``None``: all on the
        first, 0).
    """

    timestamp_s: np.ndarray
    arbitration_id: np.ndarray
    is_extended_id: np.ndarray
    is_remote_frame: np.ndarray
    is_error_frame: np.ndarray
    is_fd: np.ndarray
    is_rx: np.ndarray
    dlc: np.ndarray
    length: np.ndarray
    data: np.ndarray
    channel: np.ndarray | None = None

    def __len__(self) -> int:
        return int(self.arbitration_id.size)

    @classmethod
    def from_messages(cls, messages: Iterable[can.Message]) -> FrameTable:
        """The table of python-can messages (a log read back)."""
        stamps: list[float] = []
        ids: list[int] = []
        flags: list[tuple[bool, bool, bool, bool, bool]] = []
        dlcs: list[int] = []
        payloads: list[bytes] = []
        for msg in messages:
            stamps.append(msg.timestamp)
            ids.append(msg.arbitration_id)
            flags.append(
                (msg.is_extended_id, msg.is_remote_frame, msg.is_error_frame, msg.is_fd, msg.is_rx)
            )
            dlcs.append(msg.dlc)
            payloads.append(bytes(msg.data))
        return cls.from_columns(stamps, ids, flags, dlcs, payloads)

    @classmethod
    def from_columns(
        cls,
        timestamp_s: Iterable[float],
        arbitration_id: Iterable[int],
        flags: Iterable[tuple[bool, bool, bool, bool, bool]],
        dlc: Iterable[int],
        payloads: list[bytes],
    ) -> FrameTable:
        """The table of per-frame values; ``flags`` are (extended, remote, error, FD, rx)."""
        lengths = np.fromiter((len(p) for p in payloads), dtype=np.int64, count=len(payloads))
        width = int(lengths.max()) if lengths.size else 8
        if lengths.size and (lengths == width).all():
            data = np.frombuffer(b"".join(payloads), dtype=np.uint8).reshape(-1, width)
        else:
            data = np.zeros((len(payloads), max(width, 8)), dtype=np.uint8)
            for row, payload in enumerate(payloads):
                data[row, : len(payload)] = np.frombuffer(payload, dtype=np.uint8)
        flag_array = np.asarray(list(flags), dtype=bool).reshape(-1, 5)
        return cls(
            timestamp_s=np.asarray(list(timestamp_s), dtype=np.float64),
            arbitration_id=np.asarray(list(arbitration_id), dtype=np.uint32),
            is_extended_id=flag_array[:, 0],
            is_remote_frame=flag_array[:, 1],
            is_error_frame=flag_array[:, 2],
            is_fd=flag_array[:, 3],
            is_rx=flag_array[:, 4],
            dlc=np.asarray(list(dlc), dtype=np.int64),
            length=lengths,
            data=data,
        )

    def message(self, row: int) -> can.Message:
        """Frame ``row`` as a python-can message (what ``Parser.parse`` takes)."""
        return can.Message(
            timestamp=float(self.timestamp_s[row]),
            arbitration_id=int(self.arbitration_id[row]),
            is_extended_id=bool(self.is_extended_id[row]),
            is_remote_frame=bool(self.is_remote_frame[row]),
            is_error_frame=bool(self.is_error_frame[row]),
            is_fd=bool(self.is_fd[row]),
            is_rx=bool(self.is_rx[row]),
            dlc=int(self.dlc[row]),
            data=self.data[row, : int(self.length[row])].tobytes(),
            check=False,
        )


@dataclass(frozen=True)
class Accepted:
    """The accepted frames of one message: their rows in the table (ascending) and
    one float64 array per signal (DBC order)."""

    rows: np.ndarray
    signals: dict[str, np.ndarray]


def parse_table(
    parser: Parser, table: FrameTable, now_ms: np.ndarray, *, fast: bool = True
) -> dict[str, Accepted]:
    """What ``parser.parse(frame, now_ms[row])`` gives for every row in order, at once.

    :param now_ms: the tick each frame was received at, ms (int array).
    :param fast: decode the clean streams with numpy; ``False``: ``parse`` over every
        frame (the same result, for the tests).
    :returns: the accepted frames of each message the parser consumes.
    """
    collected: dict[str, list[tuple[np.ndarray, dict[str, np.ndarray]]]] = {
        name: [] for name in parser.consumes
    }
    if not fast:
        rows = np.arange(len(table))
        for name, accepted in _parse_rows(parser, table, rows, now_ms).items():
            collected[name].append(accepted)
        return _merged(parser, collected, now_ms)
    data_frame = (
        table.is_extended_id & ~table.is_remote_frame & ~table.is_error_frame & ~table.is_fd
    )
    if not data_frame.all():  # counted under their IDs, nothing else (parse's first check)
        odd_ids, counts = np.unique(table.arbitration_id[~data_frame], return_counts=True)
        for arbitration_id, count in zip(odd_ids.tolist(), counts.tolist(), strict=True):
            parser.rejections[(f"0x{arbitration_id:X}", Reject.NOT_DATA_FRAME)] += count
    good = np.flatnonzero(data_frame)
    ids = table.arbitration_id[good]
    order = np.argsort(ids, kind="stable")  # each ID's rows stay in frame order
    unique_ids, starts = np.unique(ids[order], return_index=True)
    ends = [*starts[1:].tolist(), order.size] if starts.size else []
    streams: dict[tuple[str, int], tuple[_RxMessage, list[np.ndarray]]] = {}
    for arbitration_id, start, end in zip(unique_ids.tolist(), starts.tolist(), ends, strict=True):
        rows = good[order[start:end]]
        route = parser._routes.get(arbitration_id) or parser._route(arbitration_id)
        name, rx, verdict, key = route
        if verdict is not None:  # the verdict depends on the ID alone
            if verdict is _IGNORED:
                parser.ignored += rows.size
            elif route is _UNKNOWN:
                parser.rejections[(f"0x{arbitration_id:X}", Reject.UNKNOWN_ID)] += rows.size
            else:
                assert isinstance(verdict, Reject)
                parser.rejections[(name, verdict)] += rows.size
            continue
        assert rx is not None and key is not None
        streams.setdefault(key, (rx, []))[1].append(rows)
    for key, (rx, parts) in streams.items():
        rows = np.sort(np.concatenate(parts)) if len(parts) > 1 else parts[0]
        clean = _stream(parser, rx, key, table, rows, now_ms)
        if clean is None:  # not the clean case: frame by frame
            for name, part in _parse_rows(parser, table, rows, now_ms).items():
                collected[name].append(part)
        elif clean[0].size:
            collected[rx.name].append(clean)
    return _merged(parser, collected, now_ms)


def _stream(
    parser: Parser,
    rx: _RxMessage,
    key: tuple[str, int],
    table: FrameTable,
    rows: np.ndarray,
    now_ms: np.ndarray,
) -> tuple[np.ndarray, dict[str, np.ndarray]] | None:
    """One stream's frames (rows in frame order) decoded at once, or ``None`` if it is
    not the clean case (then nothing was counted or changed)."""
    length = rx.length
    if length > 8 or any(mask.bit_length() > _MAX_FIELD_BITS for _, _, mask, *_ in rx.fields):
        return None
    if any(type(scale) not in (int, float) or type(offset) not in (int, float)
           for *_, scale, offset in rx.fields):
        return None
    fits = (table.dlc[rows] == length) & (table.length[rows] == length)
    kept = rows if fits.all() else rows[fits]
    payload = table.data[kept, :length]
    counter = None
    if rx.has_e2e and kept.size:
        e2e = rx.e2e
        if e2e.crc8 is not None:
            crc = np.full(kept.size, e2e.data_id_state, dtype=np.uint8)
            for index in e2e.crc_covered:
                crc = _CRC8[crc ^ payload[:, index]]
            intact = bool(((crc ^ CRC8_XOR_OUT) == payload[:, e2e.crc_byte]).all())
        else:
            ids = table.arbitration_id[kept].tolist()
            intact = all(
                e2e.intact(i, bytes(p)) for i, p in zip(ids, payload.tolist(), strict=True)
            )
        counter = (payload[:, e2e.counter_byte] >> e2e.counter_shift) & 0x0F
        previous = parser._last_counter.get(key)
        steps = np.diff(counter.astype(np.int64)) % COUNTER_MODULO
        first_ok = previous is None or (int(counter[0]) - previous) % COUNTER_MODULO == 1
        if not (intact and first_ok and bool((steps == 1).all()) and key not in parser._streams):
            return None
    if kept.size < rows.size:  # the stream's frames of the wrong length: dropped first
        parser.rejections[(rx.name, Reject.WRONG_DLC)] += rows.size - kept.size
    if counter is not None and kept.size:
        parser._last_counter[key] = int(counter[-1])
    signals = _decode(rx, payload)
    in_range = np.ones(kept.size, dtype=bool)
    for signal, low, high in rx.ranges:
        values = signals[signal]
        in_range &= (low <= values) & (values <= high)
    if not in_range.all():
        parser.rejections[(rx.name, Reject.OUT_OF_RANGE)] += int(kept.size - in_range.sum())
        kept = kept[in_range]
        signals = {name: values[in_range] for name, values in signals.items()}
    if kept.size:
        parser.accepted[rx.name] += int(kept.size)
    return kept, signals


def _decode(rx: _RxMessage, payload: np.ndarray) -> dict[str, np.ndarray]:
    """Physical values of payloads of the message's length (one row each), as the
    codec's decoders compute them: ``raw * scale + offset`` in Python's arithmetic."""
    padded = np.zeros((payload.shape[0], 8), dtype=np.uint8)
    padded[:, : payload.shape[1]] = payload
    acc = padded.view("<u8").ravel()
    out: dict[str, np.ndarray] = {}
    for name, start, mask, sign_bit, scale, offset in rx.fields:
        raw = ((acc >> np.uint64(start)) & np.uint64(mask)).astype(np.int64)
        if sign_bit:
            raw = (raw ^ sign_bit) - sign_bit
        if type(scale) is int:  # int * int exact, then int + offset
            product = raw * scale
            if type(offset) is int:
                out[name] = (product + offset).astype(np.float64)
            else:
                out[name] = product.astype(np.float64) + offset
        else:  # float(raw) * scale, then + float(offset): each correctly rounded
            out[name] = raw.astype(np.float64) * scale + float(offset)
    return out


def _parse_rows(
    parser: Parser, table: FrameTable, rows: np.ndarray, now_ms: np.ndarray
) -> dict[str, tuple[np.ndarray, dict[str, np.ndarray]]]:
    """``parser.parse`` over ``rows`` in order: the accepted rows and values by message."""
    accepted: dict[str, tuple[list[int], dict[str, list[float]]]] = {}
    ticks = now_ms.tolist()
    for row in rows.tolist():
        decoded = parser.parse(table.message(row), ticks[row])
        if decoded is None:
            continue
        entry = accepted.get(decoded.name)
        if entry is None:
            entry = accepted[decoded.name] = ([], {s: [] for s in decoded.signals})
        entry[0].append(row)
        columns = entry[1]
        for signal, value in decoded.signals.items():
            columns[signal].append(value)
    return {
        name: (
            np.asarray(found, dtype=np.int64),
            {s: np.asarray(v, dtype=np.float64) for s, v in columns.items()},
        )
        for name, (found, columns) in accepted.items()
    }


def _merged(
    parser: Parser,
    collected: dict[str, list[tuple[np.ndarray, dict[str, np.ndarray]]]],
    now_ms: np.ndarray,
) -> dict[str, Accepted]:
    """Each message's parts (streams) in frame order; the health's last reception as
    ``parse`` leaves it (the tick of the message's last accepted frame)."""
    out: dict[str, Accepted] = {}
    for name, parts in collected.items():
        names = [f[0] for f in parser._rx[name].fields]
        if not parts:
            empty = np.zeros(0, dtype=np.float64)
            out[name] = Accepted(np.zeros(0, dtype=np.int64), dict.fromkeys(names, empty))
            continue
        if len(parts) == 1:
            rows, signals = parts[0]
        else:
            rows = np.concatenate([p[0] for p in parts])
            order = np.argsort(rows, kind="stable")
            rows = rows[order]
            signals = {s: np.concatenate([p[1][s] for p in parts])[order] for s in names}
        if rows.size:
            parser.health._last[name] = int(now_ms[rows[-1]])
        out[name] = Accepted(rows.astype(np.int64), {s: signals[s] for s in names})
    return out
