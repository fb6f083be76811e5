"""The bench's recorder: every frame of a run, in memory and to a standard log.

The recorder keeps every frame as columns (:meth:`Recorder.frame_table`, what
:func:`bench.logread.read_log` reads the metrics from, as it reads a log file) and,
unless told not to (``keep_log=False``: a sweep's row), writes them to the log.
Logs are Vector BLF, written by python-can's :class:`can.BLFWriter`
(:class:`bench.blf.TableBLFWriter`: fed a batch of frames at once; readable by
python-can's ``LogReader``, cantools' ``decode`` over the logger's text output, and
Vector tools). The writer compresses and writes in containers as it goes (a batch
of :data:`BATCH_FRAMES`), so a run that is killed leaves every frame but the last
batch; :meth:`Recorder.close` (called on the normal end, on SIGINT and on SIGTERM)
flushes the rest. Another suffix (``.asc``) goes through ``can.Logger`` frame by frame.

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
import threading
import time
from array import array
from pathlib import Path

import can
import numpy as np
from can.util import dlc2len, len2dlc

from bench.blf import TableBLFWriter
from bench.files import OutputError
from dbc.codec_batch import FrameTable
from dbc.database import Contract
from dbc.enums import SimState
from dbc.runtime import MASTER_NODE
from dbc.runtime.bus_io import TRANSPORT_ERRORS
from dbc.runtime.sim_protocol import SimFrames

#: frames handed to the log writer at once (about one 128 KiB BLF container)
BATCH_FRAMES = 2730
#: channel number (``can.Message.channel``, python-can numbering: 0 is the log's first)
#: of the control bus and of the DAQ channel
CONTROL_CHANNEL = 0
DAQ_CHANNEL = 1
# flag bits of a recorded frame
_EXTENDED, _REMOTE, _ERROR, _FD, _RX = 1, 2, 4, 8, 16


def _as_logged(msg: can.Message, sent: bool) -> tuple[int, int, bytes, int]:
    """The ID, DLC, payload and flag bits a BLF log gives back for ``msg`` (python-can's
    writer and reader: a 29-bit ID, bit 31 read as the extended flag, classic payloads
    as 8 bytes cut to the DLC, an error frame's DLC coded and its direction and other
    flags lost, a CAN FD DLC coded and decoded, a remote frame without payload)."""
    data = bytes(msg.data)
    arbitration_id = msg.arbitration_id & 0x1FFFFFFF
    ext = _EXTENDED if msg.is_extended_id or msg.arbitration_id & 0x80000000 else 0
    if msg.is_error_frame:
        code = len2dlc(msg.dlc)
        return arbitration_id, code, data[:8].ljust(8, b"\0")[:code], ext | _ERROR | _RX
    flags = ext | (_REMOTE if msg.is_remote_frame else 0) | (0 if sent else _RX)
    if msg.is_fd:
        length = len(data)
        return arbitration_id, dlc2len(len2dlc(msg.dlc)), data[:64].ljust(64, b"\0")[:length], (
            flags | _FD
        )
    if msg.is_remote_frame:  # python-can's Message keeps no payload for a remote frame
        return arbitration_id, msg.dlc, b"", flags
    return arbitration_id, msg.dlc, data[:8].ljust(8, b"\0")[: msg.dlc], flags


class Recorder:
    """Keeps every frame and writes it to ``path`` (``.blf`` or ``.asc``, by suffix).

    :param contract: to tell lockstep participants' frames from the master's.
    :param realtime: stamp with the given time as is (wall-clock runs).
    :param origin_s: the log's time zero, whole seconds since the epoch (``None``: now).
    :param keep_log: write the log; ``False``: the frames stay in memory only (nothing
        is written, ``path`` is not created).
    :param channels: buses recorded (2 with a :class:`ChannelTap`: every record then
        holds a lock, the tap recording from its own thread).
    """

    def __init__(
        self,
        path: Path,
        contract: Contract,
        realtime: bool = False,
        origin_s: float | None = None,
        keep_log: bool = True,
        channels: int = 1,
    ) -> None:
        self.path = path
        #: wall-clock start, whole seconds since the epoch (the log's time zero)
        self.origin_s = float(math.floor(time.time())) if origin_s is None else origin_s
        self._writer: TableBLFWriter | can.Listener | None = None
        if keep_log:
            try:
                path.parent.mkdir(parents=True, exist_ok=True)
                if path.suffix.lower() == ".blf":
                    self._writer = TableBLFWriter(str(path), channel=CONTROL_CHANNEL)
                else:
                    self._writer = can.Logger(str(path))
            except OSError as exc:
                raise OutputError(f"cannot write the log {path}: {exc.strerror or exc}") from None
        participants = contract.message("SIM_ACK").senders
        self._participant_addresses = frozenset(contract.node_address[n] for n in participants)
        self.realtime = realtime
        self.frames = 0
        self.closed = False
        # the frames as columns: stamped tick (ms), ID, flag bits, DLC, payload
        self._ticks = array("q")
        self._ids = array("I")
        self._flags = array("B")
        self._dlc = array("B")
        self._lengths = array("B")
        self._data = bytearray()
        # bound once: record() runs for every frame of the run
        self._append_tick = self._ticks.append
        self._append_id = self._ids.append
        self._append_flags = self._flags.append
        self._append_dlc = self._dlc.append
        self._append_length = self._lengths.append
        self._written = 0  # frames handed to the writer
        self._written_bytes = 0  # and their payload bytes
        # the channel of each frame, kept only once a frame of another channel came
        self._channels: array[int] | None = None
        self._lock: threading.Lock | None = None
        if channels > 1:  # the control bus's records take the tap's lock too
            self._lock = threading.Lock()
            self._channels = array("B")
            plain = self.record

            def record(msg: can.Message, now_ms: int, sent: bool = False) -> None:
                with self._lock:  # type: ignore[union-attr]
                    plain(msg, now_ms, sent)

            self.record = record  # type: ignore[method-assign]

    def record(self, msg: can.Message, now_ms: int, sent: bool = False) -> None:
        """Keep ``msg``, heard (or, with ``sent``, sent by the bench) at tick ``now_ms``."""
        if self.closed:
            return
        arbitration_id = msg.arbitration_id
        tick = now_ms
        if not self.realtime and arbitration_id & 0xFF not in self._participant_addresses:
            tick += 1  # the master's frames of tick k arrive before SIM_SYNC(k)
        # frames before the first tick (lockstep joins) at 0: the log starts there
        self._append_tick(tick if tick > 0 else 0)
        data: bytes | bytearray = msg.data
        dlc = msg.dlc
        if (
            msg.is_error_frame or msg.is_fd or msg.is_remote_frame or dlc > 8
            or len(data) != dlc or arbitration_id > 0x1FFFFFFF
        ):
            arbitration_id, dlc, data, flags = _as_logged(msg, sent)
        else:
            flags = (_EXTENDED if msg.is_extended_id else 0) | (0 if sent else _RX)
        self._append_id(arbitration_id)
        self._append_flags(flags)
        self._append_dlc(dlc)
        self._append_length(len(data))
        self._data += data
        if self._channels is not None:
            self._channels.append(CONTROL_CHANNEL)
        self.frames += 1
        if self._writer is not None and self.frames - self._written >= BATCH_FRAMES:
            self._write_batch()

    def record_channel(self, msg: can.Message, now_ms: int, channel: int) -> None:
        """Keep ``msg`` heard on bus ``channel`` at that bus's tick ``now_ms`` (the
        :class:`ChannelTap`'s thread; the stamp rule of :meth:`record`).

        :raises OutputError: the log cannot be written.
        """
        lock = self._lock if self._lock is not None else threading.Lock()
        with lock:
            if self.closed:
                return
            if self._channels is None:
                self._channels = array("B", bytes(self.frames))  # every frame before: 0
            tick = now_ms
            if not self.realtime and msg.arbitration_id & 0xFF not in self._participant_addresses:
                tick += 1  # the master's frames of tick k come before its SIM_SYNC(k) copy
            self._append_tick(tick if tick > 0 else 0)
            arbitration_id, dlc, data, flags = _as_logged(msg, sent=False)
            self._append_id(arbitration_id)
            self._append_flags(flags)
            self._append_dlc(dlc)
            self._append_length(len(data))
            self._data += data
            self._channels.append(channel)
            self.frames += 1
            if self._writer is not None and self.frames - self._written >= BATCH_FRAMES:
                self._write_batch()

    def frame_table(self) -> FrameTable:
        """Every frame recorded, as the log gives it back, stamped
        ``origin_s + tick / 1000`` s."""
        return self._table(0, self.frames, 0)

    def _table(self, start: int, stop: int, first_byte: int) -> FrameTable:
        """Frames ``start`` to ``stop``, whose payloads begin at ``first_byte``."""
        # views of the columns live only in this call (a column with a view of it
        # cannot grow): everything returned is a copy
        ticks = np.frombuffer(self._ticks, dtype=np.int64)[start:stop]
        flags = np.frombuffer(self._flags, dtype=np.uint8)[start:stop].copy()
        lengths = np.frombuffer(self._lengths, dtype=np.uint8)[start:stop].astype(np.int64)
        payload = np.frombuffer(self._data, dtype=np.uint8)[
            first_byte : first_byte + int(lengths.sum())
        ]
        width = int(lengths.max()) if lengths.size else 8
        if lengths.size and (lengths == width).all():
            data = payload.reshape(-1, width).copy()
        else:
            width = max(width, 8)
            data = np.zeros((lengths.size, width), dtype=np.uint8)
            data[np.arange(width)[None, :] < lengths[:, None]] = payload
        channels = None
        if self._channels is not None:
            channels = np.frombuffer(self._channels, dtype=np.uint8)[start:stop].astype(np.int64)
        return FrameTable(
            channel=channels,
            timestamp_s=self.origin_s + ticks / 1000.0,
            arbitration_id=np.frombuffer(self._ids, dtype=np.uint32)[start:stop].copy(),
            is_extended_id=(flags & _EXTENDED) != 0,
            is_remote_frame=(flags & _REMOTE) != 0,
            is_error_frame=(flags & _ERROR) != 0,
            is_fd=(flags & _FD) != 0,
            is_rx=(flags & _RX) != 0,
            dlc=np.frombuffer(self._dlc, dtype=np.uint8)[start:stop].astype(np.int64),
            length=lengths,
            data=data,
        )

    def _write_batch(self) -> None:
        """Hand the frames not yet written to the log writer."""
        writer = self._writer
        assert writer is not None
        table = self._table(self._written, self.frames, self._written_bytes)
        self._written = self.frames
        self._written_bytes = len(self._data)
        try:
            if isinstance(writer, TableBLFWriter):
                writer.write_table(table)
            else:
                for row in range(len(table)):
                    msg = table.message(row)
                    msg.channel = CONTROL_CHANNEL if table.channel is None else int(
                        table.channel[row])
                    writer.on_message_received(msg)
        except OSError as exc:  # a log with a hole would lie: the run stops
            self._abandon()
            raise OutputError(f"cannot write the log {self.path}: {exc.strerror or exc}") from None

    def close(self) -> None:
        """Write what is left, flush and close the log (idempotent)."""
        if self._lock is not None:
            with self._lock:
                self._close()
        else:
            self._close()

    def _close(self) -> None:
        if not self.closed:
            if self._writer is not None and self._written < self.frames:
                self._write_batch()
            self.closed = True
            if self._writer is not None:
                try:
                    self._writer.stop()
                except OSError as exc:
                    raise OutputError(
                        f"cannot write the log {self.path}: {exc.strerror or exc}"
                    ) from None

    def _abandon(self) -> None:
        """Close the writer after a failed write, without raising again."""
        self.closed = True
        if self._writer is not None:
            try:
                self._writer.stop()
            except OSError:
                pass


class ChannelTap:
    """Records a second bus (the DAQ channel) into ``recorder`` from a thread.

    In lockstep each frame is stamped with the tick of the last SIM_SYNC copy of the
    run's ``session`` heard on that bus (the plant sends one after each tick's DAQ
    frames there); one of another session is recorded, never obeyed. In realtime,
    the bench's wall-clock tick, as :meth:`align` last gave it (every bench step).
    The tap ends at the copy of the master's End or Abort, or at :meth:`stop`.

    :param channel: the channel number the frames are logged under.
    """

    def __init__(
        self,
        bus: can.BusABC,
        recorder: Recorder,
        contract: Contract,
        session: int,
        channel: int = DAQ_CHANNEL,
        realtime: bool = False,
    ) -> None:
        self.bus, self.recorder, self.channel, self.realtime = bus, recorder, channel, realtime
        self.sim = SimFrames(contract, MASTER_NODE, session)
        self.tick = -1  # ms: the DAQ channel's own lockstep tick
        self.frames = 0
        self.transport_errors = 0
        self.ended = threading.Event()  # the master's End or Abort copy heard
        self._stop = threading.Event()
        self._error: OutputError | None = None
        self._thread = threading.Thread(target=self._run, name="daq-tap", daemon=True)
        self._start: float | None = None  # monotonic s of the bench's tick 0 (realtime)

    def start(self) -> ChannelTap:
        self._thread.start()
        return self

    def align(self, tick_ms: int) -> None:
        """Realtime: the bench is at ``tick_ms`` now; stamp on its time base."""
        self._start = time.monotonic() - tick_ms / 1000.0

    def _run(self) -> None:
        sim, recv, record = self.sim, self.bus.recv, self.recorder.record_channel
        while not self._stop.is_set():
            try:
                msg = recv(0.05)
            except TRANSPORT_ERRORS:
                self.transport_errors += 1
                continue
            if msg is None:
                continue
            if self.realtime:  # the bench's time base (align), 0 before its first tick
                start = self._start
                now = -1 if start is None else round((time.monotonic() - start) * 1000)
            else:
                now = self.tick
            try:
                record(msg, now, self.channel)
            except OutputError as exc:
                self._error = exc
                return
            self.frames += 1
            if sim.is_sync(msg):
                try:
                    tick, state, session = sim.read_sync(msg)
                except ValueError:
                    continue
                if session != sim.session:
                    continue
                if state is SimState.RUN:
                    self.tick = tick
                else:
                    self.ended.set()

    def stop(self, timeout_s: float = 2.0) -> None:
        """Wait up to ``timeout_s`` for the End copy (lockstep), then stop the thread.

        :raises OutputError: the tap could not write the log.
        """
        if self._thread.is_alive() and not self.realtime:
            self.ended.wait(timeout_s)
        elif self._thread.is_alive():  # realtime: what is queued still comes in
            time.sleep(min(timeout_s, 0.1))
        self._stop.set()
        if self._thread.ident is not None:
            self._thread.join(timeout=1.0)
        if self._error is not None:
            raise self._error

    def close(self) -> None:
        """Stop the thread (without waiting for the End copy) and close the bus."""
        self._stop.set()
        if self._thread.ident is not None:
            self._thread.join(timeout=1.0)
        self.bus.shutdown()
