"""Export a run's log for other tools.

Bus level, every frame as recorded:

* candump ``.log`` and Vector ``.asc``, written by python-can's own writers
  (``CanutilsLogWriter``, ``ASCWriter``), so ``cantools decode``, ``canplayer``,
  ``python -m can.player`` and Vector tools read them. J1939 receivers match by PGN,
  not by the full ID: decode with ``cantools decode --frame-id-mask 0x03FFFF00
  dbc/hev_amt.dbc < run.log`` so a message sent from another source address than the
  DBC's still decodes.
* ASAM MDF 4 bus logging ``.mf4`` (a ``CAN_DataFrame`` channel group, ASAM MDF bus
  logging associated standard), written with asammdf in one piece; python-can's own
  MF4 writer needs asammdf too, appends frame by frame and times them from its own
  creation. asammdf, CANalyzer and the CSS tools decode it with the DBC, e.g.
  ``MDF(path).extract_bus_logging({"CAN": [("dbc/hev_amt.dbc", 0)]})``. asammdf matches a
  29-bit frame to a DBC message by PGN, whatever its source address, when canmatrix
  sees the message as J1939: the DBC's ``ProtocolType`` "J1939" (or the message's
  ``VFrameFormat`` J1939PG, both set in ours) and the frame's IDE bit set (written).
  Each sender's frames become their own channel group ("SourceAddress = 0x..").

Decoded (``--decoded``), with the parser of the metrics (:mod:`bench.logread`: E2E,
DLC and ranges checked, rejected frames left out), time in s from the log's start (the
whole second of its first frame, as the metrics):

* one CSV per message, ``<log>_decoded/<MESSAGE>.csv``: ``t_s`` and every signal in
  physical units (the DBC's), written to round-trip exactly;
* ``<log>_decoded.mf4``: one channel group per message, one channel per signal with
  its unit and comment.

Every MF4 header starts at the log's start (the same origin), so its times read the
same as the CSV's and the metrics'.
"""

from __future__ import annotations

import csv
import datetime as dt
import math
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

import can
import numpy as np

from bench.logread import RunLog, iter_log, read_log
from dbc.database import Contract
from dbc.database import load as load_contract

#: export formats by name (``bench log-export --format``)
FORMATS = ("log", "asc", "mf4", "csv", "decoded-mf4")
#: what ``bench log-export LOG`` writes without options
DEFAULT_FORMATS = ("log", "asc")
#: ``--decoded``
DECODED_FORMATS = ("csv", "decoded-mf4")
#: the ID bits J1939 receivers compare: data page, PDU format, PDU specific
J1939_PGN_MASK = 0x03FFFF00
#: CAN channel number of the bus log (``CAN_DataFrame.BusChannel``; tools count from 1)
MF4_BUS_CHANNEL = 1

_SUFFIXES = {".log": "log", ".asc": "asc"}


def check_formats(formats: Iterable[str]) -> tuple[str, ...]:
    """``formats`` without repeats, in order; with the old suffix names (``.log``).

    :raises ValueError: an unknown format, in one line.
    """
    out: list[str] = []
    for f in formats:
        name = _SUFFIXES.get(f, f)
        if name not in FORMATS:
            raise ValueError(f"unknown export format {f!r}; valid: {', '.join(FORMATS)}")
        if name not in out:
            out.append(name)
    return tuple(out)


def export(
    source: Path,
    out_dir: Path | None = None,
    formats: Sequence[str] = DEFAULT_FORMATS,
    contract: Contract | None = None,
) -> list[Path]:
    """Write ``source`` (any python-can log) in each of ``formats`` (:data:`FORMATS`)
    into ``out_dir`` (default: beside it).

    :returns: the files written (for ``csv``, each message's file).
    :raises ValueError: an unknown format (nothing is written).
    :raises OSError: the source cannot be read or a target written.
    :raises ImportError: an MF4 format without asammdf (the ``bench`` extra).
    """
    names = check_formats(formats)
    target_dir = out_dir or source.parent
    paths: list[Path] = []
    bus = [f".{n}" for n in names if n in ("log", "asc")]
    if bus:
        paths += export_log(source, target_dir, bus)
    if "mf4" in names:
        paths.append(export_mf4(source, target_dir / (source.stem + ".mf4")))
    decoded = [n for n in names if n in DECODED_FORMATS]
    if decoded:
        paths += export_decoded(source, target_dir, decoded, contract)
    return paths


def export_log(
    source: Path,
    out_dir: Path | None = None,
    formats: Sequence[str] = (".log", ".asc"),
    channel: str = "can0",
) -> list[Path]:
    """Write ``source`` (any python-can log) as each of ``formats`` (``.log``,
    ``.asc``) beside it. A frame of channel ``n`` (``--daq-channel``: 0 control, 1
    DAQ) is ``can<n>`` in candump and channel ``n + 1`` in ASC; ``channel`` names
    the frames of a log without channel numbers.

    :raises ValueError: an unknown format.
    :raises OSError: the source cannot be read or a target written.
    """
    unknown = [f for f in formats if f not in _SUFFIXES]
    if unknown:
        raise ValueError(f"unknown export format {unknown[0]!r}; valid: {', '.join(_SUFFIXES)}")
    target_dir = out_dir or source.parent
    target_dir.mkdir(parents=True, exist_ok=True)
    paths = [target_dir / (source.stem + suffix) for suffix in formats]
    writers = [can.Logger(str(p)) for p in paths]
    try:
        for msg in iter_log(source):
            copy = can.Message(
                timestamp=msg.timestamp,
                arbitration_id=msg.arbitration_id,
                is_extended_id=msg.is_extended_id,
                dlc=msg.dlc,
                data=msg.data,
                channel=f"can{msg.channel}" if isinstance(msg.channel, int) else channel,
                is_rx=msg.is_rx,
                check=False,
            )
            for writer in writers:
                writer.on_message_received(copy)
    finally:
        for writer in writers:
            writer.stop()
    return paths


def _asammdf() -> Any:
    try:
        import asammdf  # only the MF4 exports need it
    except ImportError as exc:  # a core install (TCU / plant on a HIL) has no asammdf
        raise ImportError("MF4 export needs asammdf: pip install 'hev-amt-bench[bench]'") from exc
    return asammdf


def _start_time(origin_s: float) -> dt.datetime:
    return dt.datetime.fromtimestamp(origin_s, tz=dt.UTC)


def _relative_s(timestamp: float, origin: float) -> float:
    """Seconds from ``origin`` to the microsecond, exactly as :func:`bench.logread.read_log`."""
    return round((timestamp - origin) * 1e6) / 1e6


#: the ASAM MDF bus logging record of a classic CAN data frame (field names are the
#: standard's; asammdf, CANalyzer and python-can's MF4 reader look them up by name)
_CAN_FRAME = np.dtype(
    [
        ("CAN_DataFrame.BusChannel", "<u1"),
        ("CAN_DataFrame.ID", "<u4"),
        ("CAN_DataFrame.IDE", "<u1"),
        ("CAN_DataFrame.DLC", "<u1"),
        ("CAN_DataFrame.DataLength", "<u1"),
        ("CAN_DataFrame.DataBytes", "(8,)u1"),
        ("CAN_DataFrame.Dir", "<u1"),
    ]
)


def export_mf4(source: Path, target: Path) -> Path:
    """Write ``source`` as ASAM MDF 4 bus logging (one ``CAN_DataFrame`` group).

    :raises OSError: the source cannot be read or the target written.
    :raises ImportError: without asammdf.
    """
    asammdf = _asammdf()
    from asammdf.blocks import v4_constants as v4c
    from asammdf.blocks.source_utils import Source

    frames = list(iter_log(source))
    origin = math.floor(frames[0].timestamp) if frames else 0.0
    records = np.zeros(len(frames), dtype=_CAN_FRAME)
    times = np.empty(len(frames), dtype="<f8")
    for i, msg in enumerate(frames):
        data = bytes(msg.data)[:8]
        record = records[i]
        # the control bus CAN1, a DAQ channel (--daq-channel, log channel 1) CAN2
        bus_offset = msg.channel if isinstance(msg.channel, int) else 0
        record["CAN_DataFrame.BusChannel"] = MF4_BUS_CHANNEL + bus_offset
        record["CAN_DataFrame.ID"] = msg.arbitration_id
        record["CAN_DataFrame.IDE"] = int(msg.is_extended_id)
        record["CAN_DataFrame.DLC"] = msg.dlc
        record["CAN_DataFrame.DataLength"] = len(data)
        record["CAN_DataFrame.DataBytes"][: len(data)] = np.frombuffer(data, dtype="u1")
        record["CAN_DataFrame.Dir"] = 0 if msg.is_rx else 1  # 0 Rx, 1 Tx
        times[i] = _relative_s(msg.timestamp, origin)
    mdf = asammdf.MDF(version="4.10")
    try:
        mdf.header.start_time = _start_time(origin)
        mdf.header.comment = f"CAN bus log of {source.name} (hev-amt-bench)"
        bus = Source(
            name=f"CAN{MF4_BUS_CHANNEL}",
            path=f"CAN{MF4_BUS_CHANNEL}",
            comment="",
            source_type=v4c.SOURCE_BUS,
            bus_type=v4c.BUS_TYPE_CAN,
        )
        mdf.append(
            asammdf.Signal(
                samples=records,
                timestamps=times,
                name="CAN_DataFrame",
                source=bus,
                flags=v4c.FLAG_CN_BUS_EVENT,
            ),
            acq_name=f"CAN{MF4_BUS_CHANNEL}",
            acq_source=bus,
            comment="CAN bus logging",
        )
        group = mdf.groups[-1]
        group.channel_group.flags |= v4c.FLAG_CG_BUS_EVENT
        for channel in group.channels[1:]:  # the frame and its fields, not the time
            channel.flags |= v4c.FLAG_CN_BUS_EVENT
        target.parent.mkdir(parents=True, exist_ok=True)
        mdf.save(target, overwrite=True)
    finally:
        mdf.close()
    return target


def export_decoded(
    source: Path,
    out_dir: Path,
    formats: Sequence[str] = DECODED_FORMATS,
    contract: Contract | None = None,
) -> list[Path]:
    """Decode every DBC message of ``source`` (:func:`bench.logread.read_log`) and write
    ``csv`` (one file per message with frames) and/or ``decoded-mf4``.

    :raises ValueError: an unknown format.
    :raises OSError: the source cannot be read or a target written.
    """
    bad = [f for f in formats if f not in DECODED_FORMATS]
    if bad:
        raise ValueError(f"unknown decoded format {bad[0]!r}; valid: {', '.join(DECODED_FORMATS)}")
    contract = contract or load_contract()
    log = read_log(source, contract, list(contract.messages))
    present = {name: s for name, s in log.series.items() if len(s)}
    paths: list[Path] = []
    if "csv" in formats:
        folder = out_dir / f"{source.stem}_decoded"
        folder.mkdir(parents=True, exist_ok=True)
        for name, series in present.items():
            path = folder / f"{name}.csv"
            with path.open("w", newline="") as f:
                writer = csv.writer(f)
                writer.writerow(["t_s", *series.signals])
                columns = [series.t_s, *series.signals.values()]
                for row in zip(*(c.tolist() for c in columns), strict=True):
                    writer.writerow([_number(v) for v in row])
            paths.append(path)
    if "decoded-mf4" in formats:
        paths.append(_decoded_mf4(source, out_dir / f"{source.stem}_decoded.mf4", contract, log))
    return paths


def _number(value: float) -> str:
    """A value as the shortest text that reads back as the same float."""
    return str(int(value)) if value.is_integer() else repr(value)


def _decoded_mf4(source: Path, target: Path, contract: Contract, log: RunLog) -> Path:
    asammdf = _asammdf()
    origin = 0.0
    for msg in iter_log(source):  # the first frame's whole second, as read_log
        origin = math.floor(msg.timestamp)
        break
    mdf = asammdf.MDF(version="4.10")
    try:
        mdf.header.start_time = _start_time(origin)
        mdf.header.comment = f"signals of {source.name} decoded with dbc/hev_amt.dbc"
        for name, series in log.series.items():
            if not len(series):
                continue
            message = contract.message(name).message
            signals = [
                asammdf.Signal(
                    samples=values,
                    timestamps=series.t_s,
                    name=signal,
                    unit=message.get_signal_by_name(signal).unit or "",
                    comment=message.get_signal_by_name(signal).comment or "",
                )
                for signal, values in series.signals.items()
            ]
            mdf.append(signals, acq_name=name, comment=message.comment or name)
        target.parent.mkdir(parents=True, exist_ok=True)
        mdf.save(target, overwrite=True)
    finally:
        mdf.close()
    return target
