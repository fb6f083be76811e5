"""Bus load of the contract: worst case from the DBC, measured from a log.

Two figures, both as a fraction of the bit rate (1.0 = the bus is busy all the
time):

* :func:`worst_case_load` -- every periodic message of the DBC sent at its
  ``GenMsgCycleTime`` with its worst-case frame length (maximum bit stuffing).
  By default the measurement and simulation traffic (``DAQ``, ``SIM_SYNC``,
  ``SIM_ACK``) is left out: what remains is the control traffic docs/design.md
  section 3 keeps under 60 % of 1 Mbit/s. Spontaneous extra transmissions
  (``TCU_STAT`` at a phase change) are not counted; they are rare events, not
  a rate.
* :func:`measured_load` / :func:`measured_load_from_log` -- the frames of a
  recording, each counted at its worst-case length too (the stuff bits of
  a logged frame depend on its CRC, which logs do not keep), so the measured
  figure is an upper bound of the real load. Mean over the recording and peak
  over fixed windows (10 ms by default).

* :func:`worst_case_by_channel` / :func:`measured_loads_from_log` -- the same per
  bus with ``--daq-channel`` (DAQ on a second bus, SIM_SYNC copied there in
  lockstep; docs/design.md section 3), and a log's load per channel.

Pure functions; the DBC is passed in (see :func:`dbc.database.load`), never
loaded here. The only I/O is :func:`measured_load_from_log` reading a log
with :func:`can.LogReader` (BLF, ASC, candump, CSV, ... by file extension).
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Collection, Iterable, Mapping
from dataclasses import dataclass, field
from os import PathLike
from types import MappingProxyType

import can
from cantools.database.can import Database

from dbc import j1939

#: Messages left out of the control load by default: the bench's measurement
#: stream and the lockstep protocol (docs/design.md section 3).
NON_CONTROL_MESSAGES: tuple[str, ...] = ("DAQ", "SIM_SYNC", "SIM_ACK")

#: Bits before the data field that are subject to bit stuffing, plus the
#: 15-bit CRC: SOF, identifier, control bits and DLC (Davis et al. 2007, g).
_STUFFED_OVERHEAD_STANDARD = 34
_STUFFED_OVERHEAD_EXTENDED = 54
#: Bits never stuffed: CRC delimiter, ACK slot, ACK delimiter, 7 bits of end of
#: frame and the 3-bit interframe space.
_UNSTUFFED_TAIL = 13

_US_PER_S = 1_000_000


def frame_bits_worst_case(dlc: int, extended: bool = True) -> int:
    """Longest possible length in bits of a classic CAN data frame on the wire,
    including the 3-bit interframe space.

    From Davis, Burns, Bril and Lukkien, "Controller Area Network (CAN)
    schedulability analysis: Refuted, revisited and revised", Real-Time
    Systems 35(3), 2007::

        bits = g + 8 n + 13 + floor((g + 8 n - 1) / 4)

    with ``n`` the number of data bytes, ``g`` = 34 for an 11-bit identifier and
    54 for a 29-bit identifier (the bits exposed to stuffing besides the data),
    13 the unstuffed tail (CRC delimiter, ACK, end of frame, interframe space)
    and one stuff bit at most per 4 bits after the first of the stuffed
    region. Extended frames: ``8 n + 67 + floor((54 + 8 n - 1) / 4)``, 80 bits
    for DLC 0 and 160 bits for DLC 8; standard frames 55 and 135 bits.

    :param dlc: number of data bytes, 0..8 (classic CAN).
    :param extended: 29-bit identifier (the J1939 case) if ``True``, 11-bit otherwise.
    :returns: the frame length in bits.
    :raises ValueError: if ``dlc`` is not 0..8.
    """
    if not 0 <= dlc <= 8:
        raise ValueError(f"classic CAN data length must be 0..8 bytes, got {dlc}")
    g = _STUFFED_OVERHEAD_EXTENDED if extended else _STUFFED_OVERHEAD_STANDARD
    stuffed = g + 8 * dlc
    return stuffed + _UNSTUFFED_TAIL + (stuffed - 1) // 4


@dataclass(frozen=True)
class LoadRow:
    """Worst-case load of one periodic message."""

    name: str
    frame_id: int
    cycle_ms: int
    dlc: int
    #: Worst-case frame length (:func:`frame_bits_worst_case`).
    bits: int
    #: Share of the bit rate: ``bits / (cycle_ms / 1000 * bitrate)``.
    fraction: float


@dataclass(frozen=True)
class BusLoad:
    """Worst-case load of a set of periodic messages."""

    bitrate: int
    #: Sum of the rows' fractions.
    total: float
    #: One row per counted message, in DBC order.
    rows: tuple[LoadRow, ...]
    #: Messages of the DBC left out of the total.
    excluded: tuple[str, ...]


@dataclass(frozen=True)
class MeasuredLoad:
    """Load of a recorded frame sequence (each frame at its worst-case length)."""

    bitrate: int
    window_s: float
    frames: int
    total_bits: int
    #: Number of windows times ``window_s``: the windows run back to back from the
    #: first frame and the last window is the one holding the last frame.
    duration_s: float
    #: ``total_bits / (duration_s * bitrate)``.
    mean: float
    #: Highest window load: bits of the frames in one window / (window_s * bitrate).
    peak: float
    #: Start of the peak window, in the recording's timestamps.
    peak_start_s: float
    #: Number of frames per arbitration ID.
    frame_counts: Mapping[int, int] = field(default_factory=lambda: MappingProxyType({}))


def worst_case_load(
    db: Database,
    bitrate: int = 1_000_000,
    exclude: Collection[str] = NON_CONTROL_MESSAGES,
) -> BusLoad:
    """Worst-case load of the DBC's periodic messages at their ``GenMsgCycleTime``.

    :param db: the contract, e.g. ``dbc.database.load().db``.
    :param bitrate: bit rate in bit/s.
    :param exclude: names of messages to leave out (default: the non-control
        messages ``DAQ``, ``SIM_SYNC``, ``SIM_ACK``).
    :returns: the total and one row per counted message.
    :raises ValueError: if ``bitrate`` is not positive, ``exclude`` names a
        message the DBC does not have (other than the default names), or a
        counted message has no cycle time, is CAN FD or is longer than 8 bytes.
    """
    if bitrate <= 0:
        raise ValueError(f"bit rate must be positive, got {bitrate}")
    names = {m.name for m in db.messages}
    # the default names may be absent from another DBC; any other unknown name is a typo
    unknown = sorted(set(exclude) - names - set(NON_CONTROL_MESSAGES))
    if unknown:
        raise ValueError(f"exclude names messages not in the DBC: {', '.join(unknown)}")
    rows: list[LoadRow] = []
    for message in db.messages:
        if message.name in exclude:
            continue
        cycle = message.cycle_time
        if cycle is None or cycle <= 0:
            raise ValueError(f"{message.name} has no GenMsgCycleTime; its worst case is unbounded")
        if message.is_fd:
            raise ValueError(f"{message.name} is a CAN FD frame; only classic CAN is modelled")
        bits = frame_bits_worst_case(message.length, message.is_extended_frame)
        rows.append(
            LoadRow(
                name=message.name,
                frame_id=message.frame_id,
                cycle_ms=int(cycle),
                dlc=message.length,
                bits=bits,
                fraction=bits * 1000 / (int(cycle) * bitrate),
            )
        )
    return BusLoad(
        bitrate=bitrate,
        total=sum(r.fraction for r in rows),
        rows=tuple(rows),
        excluded=tuple(m.name for m in db.messages if m.name in exclude),
    )


def _measure(
    frames: Iterable[tuple[float, int, int, bool]], bitrate: int, window_s: float
) -> MeasuredLoad:
    if bitrate <= 0:
        raise ValueError(f"bit rate must be positive, got {bitrate}")
    window_us = round(window_s * _US_PER_S)
    if window_us <= 0:
        raise ValueError(f"window must be at least 1 us, got {window_s} s")
    sized = [(t, arb, frame_bits_worst_case(dlc, ext)) for t, arb, dlc, ext in frames]
    counts = Counter(arb for _, arb, _ in sized)
    if not sized:
        return MeasuredLoad(bitrate, window_s, 0, 0, 0.0, 0.0, 0.0, 0.0)
    t0 = min(t for t, _, _ in sized)
    # Integer microseconds so that frames exactly on a window boundary land in
    # the later window whatever the float rounding of the timestamps.
    per_window: Counter[int] = Counter()
    for t, _, bits in sized:
        per_window[round((t - t0) * _US_PER_S) // window_us] += bits
    n_windows = max(per_window) + 1
    total_bits = sum(bits for _, _, bits in sized)
    peak_index, peak_bits = max(per_window.items(), key=lambda kv: (kv[1], -kv[0]))
    window_capacity = window_us / _US_PER_S * bitrate
    duration_s = n_windows * window_us / _US_PER_S
    return MeasuredLoad(
        bitrate=bitrate,
        window_s=window_us / _US_PER_S,
        frames=len(sized),
        total_bits=total_bits,
        duration_s=duration_s,
        mean=total_bits / (duration_s * bitrate),
        peak=peak_bits / window_capacity,
        peak_start_s=t0 + peak_index * window_us / _US_PER_S,
        frame_counts=MappingProxyType(dict(sorted(counts.items()))),
    )


def measured_load(
    frames: Iterable[tuple[float, int, int]],
    bitrate: int = 1_000_000,
    window_s: float = 0.010,
    extended: bool = True,
) -> MeasuredLoad:
    """Load of a frame sequence, e.g. ``(m.timestamp, m.arbitration_id, m.dlc)``
    of the messages of a :class:`can.LogReader`.

    Timestamps are cut to microseconds; windows of ``window_s`` run back to back
    from the earliest frame (a frame on a boundary belongs to the later window).

    :param frames: ``(timestamp_s, arbitration_id, dlc)`` tuples, in any order.
    :param bitrate: bit rate in bit/s.
    :param window_s: length of the peak-load windows in seconds.
    :param extended: count every frame with a 29-bit identifier (the contract's
        only kind) if ``True``, an 11-bit one otherwise.
    :returns: mean and peak load, per-ID frame counts; all zero for no frames.
    :raises ValueError: on a non-positive bit rate or window, or a DLC outside 0..8.
    """
    return _measure(((t, arb, dlc, extended) for t, arb, dlc in frames), bitrate, window_s)


def measured_load_from_log(
    path: str | PathLike[str], bitrate: int = 1_000_000, window_s: float = 0.010
) -> MeasuredLoad:
    """Load of the frames in a log file read with :func:`can.LogReader`.

    Error frames are skipped; a remote frame counts with no data bytes; each
    frame counts with its own identifier length.

    :param path: a log python-can reads (``.blf``, ``.asc``, ``.log``, ``.csv``, ...).
    :param bitrate: bit rate in bit/s.
    :param window_s: length of the peak-load windows in seconds.
    :raises ValueError: if the log holds a CAN FD frame, or on bad arguments.
    :raises OSError: if the file cannot be read.
    """
    rows: list[tuple[float, int, int, bool]] = []
    with can.LogReader(path) as reader:
        for msg in reader:
            if msg.is_error_frame:
                continue
            if msg.is_fd:
                raise ValueError(f"{path}: CAN FD frame 0x{msg.arbitration_id:X}; classic only")
            dlc = 0 if msg.is_remote_frame else msg.dlc
            rows.append((msg.timestamp, msg.arbitration_id, dlc, msg.is_extended_id))
    return _measure(rows, bitrate, window_s)


#: the lockstep protocol's messages: on simulated buses only (docs/design.md section 4)
SIM_MESSAGES: tuple[str, ...] = ("SIM_SYNC", "SIM_ACK")
#: messages on the DAQ channel with ``--daq-channel`` (as dbc.runtime.bus_io's
#: DAQ_CHANNEL_MESSAGES), SIM_SYNC copied there in lockstep as its tick marker
DAQ_CHANNEL_MESSAGES: tuple[str, ...] = ("DAQ",)


@dataclass(frozen=True)
class ChannelWorstCase:
    """Worst-case load of one bus of a layout, without and with the lockstep frames.

    :param name: which bus (``control``, ``DAQ``, ``one channel``).
    :param realtime: the bus on the wall clock (what a real bench bus carries).
    :param lockstep: the same with the SIM frames a lockstep run adds on it.
    """

    name: str
    realtime: BusLoad
    lockstep: BusLoad


def worst_case_by_channel(db: Database, bitrate: int = 1_000_000) -> tuple[ChannelWorstCase, ...]:
    """Worst-case loads of the two layouts: one channel, and ``--daq-channel`` (the
    control bus keeps SIM_SYNC and SIM_ACK; the DAQ channel carries DAQ and, in
    lockstep, a copy of SIM_SYNC).

    :raises ValueError: as :func:`worst_case_load`.
    """
    names = [m.name for m in db.messages]
    daq_only = [n for n in names if n not in DAQ_CHANNEL_MESSAGES]
    daq_sync = [n for n in daq_only if n != "SIM_SYNC"]

    def load(exclude: Collection[str]) -> BusLoad:
        return worst_case_load(db, bitrate, exclude)

    return (
        ChannelWorstCase("one channel", load(SIM_MESSAGES), load(())),
        ChannelWorstCase("control", load(NON_CONTROL_MESSAGES), load(DAQ_CHANNEL_MESSAGES)),
        ChannelWorstCase("DAQ", load(daq_only), load(daq_sync)),
    )


def measured_loads_from_log(
    path: str | PathLike[str],
    bitrate: int = 1_000_000,
    window_s: float = 0.010,
    exclude_pgns: Collection[int] = (),
) -> dict[int, MeasuredLoad]:
    """:func:`measured_load_from_log` per channel of the log (``can.Message.channel``,
    0 where a log keeps none), leaving out the frames of ``exclude_pgns``.

    :raises ValueError: if the log holds a CAN FD frame, or on bad arguments.
    :raises OSError: if the file cannot be read.
    """
    rows: dict[int, list[tuple[float, int, int, bool]]] = {}
    excluded = frozenset(exclude_pgns)
    with can.LogReader(path) as reader:
        for msg in reader:
            if msg.is_error_frame:
                continue
            if msg.is_fd:
                raise ValueError(f"{path}: CAN FD frame 0x{msg.arbitration_id:X}; classic only")
            if excluded and msg.is_extended_id and j1939.pgn(msg.arbitration_id) in excluded:
                continue
            channel = msg.channel if isinstance(msg.channel, int) else 0
            dlc = 0 if msg.is_remote_frame else msg.dlc
            rows.setdefault(channel, []).append(
                (msg.timestamp, msg.arbitration_id, dlc, msg.is_extended_id)
            )
    return {channel: _measure(r, bitrate, window_s) for channel, r in sorted(rows.items())}


def format_channels(
    worst: Iterable[ChannelWorstCase],
    measured: Mapping[int, MeasuredLoad] | None = None,
    without_sim: Mapping[int, MeasuredLoad] | None = None,
) -> str:
    """The per-channel summary of ``bench busload``: the worst case of each layout's
    buses, and each channel of a log, with and without the lockstep frames.

    :returns: lines separated by ``\\n``, no trailing newline.
    """
    worst = tuple(worst)
    rate = worst[0].realtime.bitrate if worst else 1_000_000
    lines = [
        f"Worst case per channel at {rate / 1e6:g} Mbit/s: on the wall clock (a real bench "
        "bus) / in lockstep (SIM frames added)"
    ]
    for c in worst:
        lines.append(
            f"{c.name:<12} {100 * c.realtime.total:>6.2f} % / {100 * c.lockstep.total:>6.2f} %"
        )
    for channel, load in (measured or {}).items():
        name = {0: "control", 1: "DAQ"}.get(channel, "?")
        lines.append(
            f"channel {channel} ({name}): {load.frames} frames in {load.duration_s:.3f} s, "
            f"mean {100 * load.mean:.2f} %, peak {100 * load.peak:.2f} % over "
            f"{1000 * load.window_s:g} ms"
        )
        bare = (without_sim or {}).get(channel)
        if bare is not None and bare.frames != load.frames:
            lines.append(
                f"  without SIM_SYNC/SIM_ACK (none on a real bus): mean {100 * bare.mean:.2f} %, "
                f"peak {100 * bare.peak:.2f} %"
            )
    return "\n".join(lines)


def _pgn_key(frame_id: int) -> tuple[int, int | None]:
    """PGN and destination of a 29-bit ID (priority and source address dropped)."""
    return j1939.pgn(frame_id), j1939.destination(frame_id)


def format_table(
    worst: BusLoad | None = None,
    measured: MeasuredLoad | None = None,
    db: Database | None = None,
) -> str:
    """Text tables of a worst-case and/or a measured load, for the CLI.

    :param worst: result of :func:`worst_case_load`.
    :param measured: result of :func:`measured_load` or :func:`measured_load_from_log`.
    :param db: if given, the measured IDs are named by their DBC message
        (matched on PGN and destination, whatever the source address).
    :returns: the tables, lines separated by ``\\n``, no trailing newline.
    :raises ValueError: if neither ``worst`` nor ``measured`` is given.
    """
    if worst is None and measured is None:
        raise ValueError("nothing to format: give a worst-case or a measured load")
    lines: list[str] = []
    if worst is not None:
        lines.append(
            f"Worst-case load from the DBC at {worst.bitrate / 1e6:g} Mbit/s "
            "(maximum bit stuffing, 3-bit interframe space)"
        )
        lines.append(
            f"{'message':<12} {'id':>10} {'cycle ms':>8} {'dlc':>3} {'bits':>4} {'load %':>7}"
        )
        for r in worst.rows:
            lines.append(
                f"{r.name:<12} {r.frame_id:#010x} {r.cycle_ms:>8} {r.dlc:>3} "
                f"{r.bits:>4} {100 * r.fraction:>7.2f}"
            )
        lines.append(f"{'total':<12} {'':>10} {'':>8} {'':>3} {'':>4} {100 * worst.total:>7.2f}")
        if worst.excluded:
            lines.append(f"(not counted: {', '.join(worst.excluded)})")
    if measured is not None:
        if lines:
            lines.append("")
        names: dict[tuple[int, int | None], str] = {}
        if db is not None:
            names = {_pgn_key(m.frame_id): m.name for m in db.messages if m.is_extended_frame}
        lines.append(
            f"Measured load at {measured.bitrate / 1e6:g} Mbit/s: {measured.frames} "
            f"frames in {measured.duration_s:.3f} s, mean {100 * measured.mean:.2f} %, "
            f"peak {100 * measured.peak:.2f} % over {1000 * measured.window_s:g} ms "
            f"at t = {measured.peak_start_s:.3f} s"
        )
        lines.append(f"{'id':>10} {'message':<12} {'frames':>8} {'per s':>9}")
        for arb, count in measured.frame_counts.items():
            rate = count / measured.duration_s if measured.duration_s > 0 else 0.0
            name = names.get(_pgn_key(arb), "?") if arb > 0x7FF else "?"
            lines.append(f"{arb:#010x} {name:<12} {count:>8} {rate:>9.1f}")
    return "\n".join(lines)
