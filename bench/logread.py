"""Reading a run's bus log back into decoded signal series.

Frames are matched to DBC messages by PGN (whatever the sender address),
checked with the same parser as the nodes (E2E, DLC, ranges) and decoded;
what fails is counted, never used. The result holds, per message, the
timestamps and one array per signal.
"""

from __future__ import annotations

import math
from collections.abc import Collection, Iterator
from dataclasses import dataclass, field
from pathlib import Path

import can
import numpy as np

from dbc.codec import Parser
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
    """A decoded run log."""

    path: Path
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


def read_log(path: Path, contract: Contract, messages: Collection[str]) -> RunLog:
    """Decode ``messages`` from the log at ``path``; times in s from the log's start
    (the whole second of its first frame: the recorder's wall-clock origin), to the
    microsecond.

    :raises OSError: if the file cannot be read.
    """
    # every sender is allowed: the log holds the whole bus, spoofed frames included
    allowed = {name: list(contract.node_address) for name in messages}
    parser = Parser(contract, messages, allowed_senders=allowed)
    times: dict[str, list[float]] = {name: [] for name in messages}
    values: dict[str, dict[str, list[float]]] = {
        name: {s.name: [] for s in contract.message(name).message.signals} for name in messages
    }
    frames = 0
    origin: float | None = None
    for msg in iter_log(path):
        frames += 1
        if origin is None:
            origin = math.floor(msg.timestamp)
        t_s = round((msg.timestamp - origin) * 1e6) / 1e6
        decoded = parser.parse(msg, round(t_s * 1000))
        if decoded is None:
            continue
        times[decoded.name].append(t_s)
        columns = values[decoded.name]
        for signal, value in decoded.signals.items():
            columns[signal].append(value)
    rejected: dict[str, int] = {}
    for (name, reason), count in parser.rejections.items():
        key = f"{name}:{reason.value}"
        rejected[key] = rejected.get(key, 0) + count
    series = {
        name: Series(
            np.asarray(times[name], dtype=float),
            {s: np.asarray(v, dtype=float) for s, v in values[name].items()},
        )
        for name in messages
    }
    return RunLog(path, series, frames, rejected)
