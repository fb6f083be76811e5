"""The bench's recorder: every frame of a run to a standard log.

Logs are Vector BLF, written by python-can's :class:`can.BLFWriter` (readable
by python-can's ``LogReader``, cantools' ``decode`` over the logger's text
output, and Vector tools). The writer compresses and writes in containers as
it goes, so a run that is killed leaves every frame but the last container;
:meth:`Recorder.close` (called on the normal end, on SIGINT and on SIGTERM)
flushes the rest.

The recorder is a passive tap: it logs every frame the bench hears, those under
the bench's own source address included (a second sender must be visible in the
log; the runtime drops only the bench's true echoes, told apart by what it sent),
marked Rx, and every frame the bench sends, marked Tx.

Timestamps are the wall-clock start of the run, in whole seconds (so the BLF and
ASC headers carry the date), plus the simulated time of the tick a frame belongs
to; :func:`bench.logread.read_log` gives the times relative to that start.
In lockstep and inproc, a participant receives the plant's frames of tick
``k`` while it is still at ``k - 1`` (they precede SIM_SYNC(k)); those are
stamped ``k``: frames from any node that is not a lockstep participant (not a
sender of SIM_ACK in the DBC) get ``now + 1 ms``. Frames heard before the first
tick (the participants' SIM_ACK Join announcements) are stamped 0. In realtime,
the wall time since the start.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import can

from bench.files import OutputError
from dbc.database import Contract


class Recorder:
    """Writes frames to ``path`` (``.blf`` or ``.asc``, by suffix).

    :param contract: to tell lockstep participants' frames from the master's.
    :param realtime: stamp with the given time as is (wall-clock runs).
    """

    def __init__(
        self,
        path: Path,
        contract: Contract,
        realtime: bool = False,
        origin_s: float | None = None,
    ) -> None:
        self.path = path
        #: wall-clock start, whole seconds since the epoch (the log's time zero)
        self.origin_s = float(math.floor(time.time())) if origin_s is None else origin_s
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._writer = can.Logger(str(path))
        except OSError as exc:
            raise OutputError(f"cannot write the log {path}: {exc.strerror or exc}") from None
        participants = contract.message("SIM_ACK").senders
        self._participant_addresses = frozenset(contract.node_address[n] for n in participants)
        self.realtime = realtime
        self.frames = 0
        self.closed = False

    def record(self, msg: can.Message, now_ms: int, sent: bool = False) -> None:
        """Log ``msg``, heard (or, with ``sent``, sent by the bench) at tick ``now_ms``."""
        if self.closed:
            return
        tick = now_ms
        if not self.realtime and msg.arbitration_id & 0xFF not in self._participant_addresses:
            tick += 1  # the master's frames of tick k arrive before SIM_SYNC(k)
        copy = can.Message(
            # frames before the first tick (lockstep joins) at 0: the log starts there
            timestamp=self.origin_s + max(tick, 0) / 1000.0,
            arbitration_id=msg.arbitration_id,
            is_extended_id=msg.is_extended_id,
            dlc=msg.dlc,
            data=msg.data,
            channel=0,
            is_rx=not sent,
            check=False,
        )
        try:
            self._writer.on_message_received(copy)
        except OSError as exc:  # a log with a hole would lie: the run stops
            self._abandon()
            raise OutputError(f"cannot write the log {self.path}: {exc.strerror or exc}") from None
        self.frames += 1

    def close(self) -> None:
        """Flush and close the log (idempotent)."""
        if not self.closed:
            self.closed = True
            try:
                self._writer.stop()
            except OSError as exc:
                raise OutputError(
                    f"cannot write the log {self.path}: {exc.strerror or exc}"
                ) from None

    def _abandon(self) -> None:
        """Close the writer after a failed write, without raising again."""
        self.closed = True
        try:
            self._writer.stop()
        except OSError:
            pass
