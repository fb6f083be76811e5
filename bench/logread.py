"""Reading a run's bus log back into decoded signal series.

Frames are matched to DBC messages by PGN (whatever the sender address),
checked with the same parser as the nodes (E2E, DLC, ranges) and decoded;
what fails is counted, never used. The result holds, per message, the
timestamps and one array per signal.

The frames come from a log file (:func:`read_frames`) or from the recorder's
memory (:meth:`bench.recorder.Recorder.frame_table`, the frames it wrote or would
have written): one :class:`~dbc.codec_batch.FrameTable`, one reader.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import can
import numpy as np

from dbc.codec import Parser
from dbc.codec_batch import FrameTable, parse_table
from dbc.database import Contract


@dataclass
class Series:
    """Decoded frames of one message: time (s) and one array per signal."""

    t_s: np.ndarray
    signals: dict[str, np.ndarray]

    def __getitem__(self, name: str) -> np.ndarray:
        return self.signals[name]

    def __len__(self) -> int:
        return int(self.t_s.size)


@dataclass
class RunLog:
    """A decoded run log (``path``: ``None`` for frames read from memory)."""

    path: Path | None
    series: dict[str, Series]
    frames: int
    rejected: dict[str, int] = field(default_factory=dict)

    def get(self, name: str) -> Series:
        """The series of ``name`` (empty if the log holds none).

        :raises KeyError: if the message was not asked for when reading.
        """
        return self.series[name]


def iter_log(path: Path) -> Iterator[can.Message]:
    """Frames of a log readable by python-can (BLF, ASC, candump .log, ...)."""
    reader = can.LogReader(str(path))
    try:
        yield from reader
    finally:
        reader.stop()


def read_frames(path: Path) -> FrameTable:
    """Every frame of the log at ``path``, as columns.

    :raises OSError: if the file cannot be read.
    """
    return FrameTable.from_messages(iter_log(path))


def read_log(
    source: Path | FrameTable, contract: Contract, messages: Collection[str], *, fast: bool = True
) -> RunLog:
    """Decode ``messages`` from the log at ``source``, or from its frames (the
    recorder's, :meth:`bench.recorder.Recorder.frame_table`: the same reader for a
    log on disk and for one kept in memory); times in s from the log's start (the
    whole second of its first frame: the recorder's wall-clock origin), to the
    microsecond.

    :param fast: decode with :func:`dbc.codec_batch.parse_table`'s numpy path;
        ``False``: the parser frame by frame (the same result).
    :raises OSError: if the file cannot be read.
    """
    table = source if isinstance(source, FrameTable) else read_frames(source)
    # every sender is allowed: the log holds the whole bus, spoofed frames included
    allowed = {name: list(contract.node_address) for name in messages}
    parser = Parser(contract, messages, allowed_senders=allowed)
    stamps = table.timestamp_s
    origin = math.floor(stamps[0]) if stamps.size else 0.0
    t_s = np.round((stamps - origin) * 1e6) / 1e6  # round() half to even, as Python's
    now_ms = np.round(t_s * 1000).astype(np.int64)
    accepted = parse_table(parser, table, now_ms, fast=fast)
    rejected: dict[str, int] = {}
    for (name, reason), count in parser.rejections.items():
        key = f"{name}:{reason.value}"
        rejected[key] = rejected.get(key, 0) + count
    series = {
        name: Series(t_s[accepted[name].rows], dict(accepted[name].signals)) for name in messages
    }
    path = source if isinstance(source, Path) else None
    return RunLog(path, series, len(table), rejected)
