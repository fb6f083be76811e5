"""Export a run's log for other tools: candump ``.log`` and Vector ``.asc``.

Both written by python-can's own writers (``CanutilsLogWriter``, ``ASCWriter``),
so ``cantools decode``, ``canplayer``, ``python -m can.player`` and Vector
tools read them. J1939 receivers match by PGN, not by the full ID: decode with
``cantools decode --frame-id-mask 0x03FFFF00 dbc/hev_amt.dbc < run.log`` so a
message sent from another source address than the DBC's still decodes.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import can

from bench.logread import iter_log

FORMATS = (".log", ".asc")
#: the ID bits J1939 receivers compare: data page, PDU format, PDU specific
J1939_PGN_MASK = 0x03FFFF00


def export_log(
    source: Path,
    out_dir: Path | None = None,
    formats: Sequence[str] = FORMATS,
    channel: str = "can0",
) -> list[Path]:
    """Write ``source`` (any python-can log) as each of ``formats`` beside it.

    :raises ValueError: an unknown format.
    :raises OSError: the source cannot be read or a target written.
    """
    unknown = [f for f in formats if f not in FORMATS]
    if unknown:
        raise ValueError(f"unknown export format {unknown[0]!r}; valid: {', '.join(FORMATS)}")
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
                channel=channel,
                is_rx=msg.is_rx,
                check=False,
            )
            for writer in writers:
                writer.on_message_received(copy)
    finally:
        for writer in writers:
            writer.stop()
    return paths
