"""Vector BLF written from frame columns: python-can's own writer, fed a table at once.

:class:`can.BLFWriter` packs three structs and joins them for every frame; a run
records half a million. :class:`TableBLFWriter` is that writer (its file header, its
containers, its compression, its ``stop``) with one more entry point,
:meth:`~TableBLFWriter.write_table`, which builds the objects of a whole
:class:`~dbc.codec_batch.FrameTable` of classic frames with numpy: the bytes
``on_message_received`` would have added to the writer's buffer for each frame,
in order, then the same container flushes. A table holding an error or CAN FD frame
goes through ``on_message_received`` frame by frame. The tests compare the file with
python-can's, byte for byte (it relies on the writer's buffer attributes, which the
comparison would catch changing).
"""

from __future__ import annotations

import can
import numpy as np
from can.io import blf

from dbc.codec_batch import FrameTable

#: one CAN_MESSAGE object as BLFWriter._add_object lays it out: base header, V1
#: header, CAN_MSG_STRUCT (channel, flags, dlc, id, 8 data bytes); 48 bytes, no padding
_CAN_OBJECT = np.dtype(
    [
        ("signature", "S4"),
        ("header_size", "<u2"),
        ("header_version", "<u2"),
        ("object_size", "<u4"),
        ("object_type", "<u4"),
        ("time_flags", "<u4"),
        ("client_index", "<u2"),
        ("object_version", "<u2"),
        ("timestamp_ns", "<u8"),
        ("channel", "<u2"),
        ("flags", "u1"),
        ("dlc", "u1"),
        ("arbitration_id", "<u4"),
        ("data", "u1", (8,)),
    ]
)
_HEADER_SIZE = blf.OBJ_HEADER_BASE_STRUCT.size + blf.OBJ_HEADER_V1_STRUCT.size
assert _CAN_OBJECT.itemsize == _HEADER_SIZE + blf.CAN_MSG_STRUCT.size


class TableBLFWriter(can.BLFWriter):
    """python-can's BLF writer with :meth:`write_table`.

    :param channel: the frames' channel as python-can numbers it (0: the log's first,
        written as BLF channel 1).
    """

    def __init__(self, path: str, channel: int = 0) -> None:
        super().__init__(path)
        self.frame_channel = channel

    def write_table(self, table: FrameTable) -> None:
        """Add every frame of ``table``, in order, as ``on_message_received`` would."""
        n = len(table)
        if not n:
            return
        if (table.is_error_frame | table.is_fd).any():
            for row in range(n):
                msg = table.message(row)
                msg.channel = self.frame_channel if table.channel is None else int(
                    table.channel[row])
                self.on_message_received(msg)
            return
        stamps = table.timestamp_s
        if self.start_timestamp is None:  # _add_object: the first frame's ms
            self.start_timestamp = int(float(stamps[0]) * 1000) / 1000
        self.stop_timestamp = float(stamps[-1])
        # int((t - start) * 1e9), at least 0: astype truncates toward zero, as int()
        ns = np.maximum(((stamps - self.start_timestamp) * 1e9).astype(np.int64), 0)
        objects = np.zeros(n, dtype=_CAN_OBJECT)
        objects["signature"] = b"LOBJ"
        objects["header_size"] = _HEADER_SIZE
        objects["header_version"] = 1
        objects["object_size"] = _CAN_OBJECT.itemsize
        objects["object_type"] = blf.CAN_MESSAGE
        objects["time_flags"] = blf.TIME_ONE_NANS
        objects["timestamp_ns"] = ns
        # channel2int(channel) + 1: BLF numbers channels from 1
        objects["channel"] = (
            self.frame_channel + 1 if table.channel is None else table.channel + 1
        )
        objects["flags"] = np.where(table.is_remote_frame, blf.REMOTE_FLAG, 0) | np.where(
            table.is_rx, 0, blf.DIR
        )
        objects["dlc"] = table.dlc
        objects["arbitration_id"] = table.arbitration_id.astype(np.uint32) | np.where(
            table.is_extended_id, np.uint32(blf.CAN_MSG_EXT), np.uint32(0)
        )
        width = min(8, table.data.shape[1])  # "8s": zero-padded or cut to 8 bytes
        objects["data"][:, :width] = table.data[:, :width]
        self._buffer.append(objects.tobytes())
        self._buffer_size += objects.nbytes
        self.object_count += n
        # _add_object flushes each time the buffer reaches a container: the same cuts
        while self._buffer_size >= self.max_container_size and not self.file.closed:
            self._flush()
