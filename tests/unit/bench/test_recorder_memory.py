"""The recorder's frames in memory against the BLF it writes: python-can's bytes,
the same frames read back, the same decoded log; the batch parser against the parser
frame by frame, on a bus with every kind of bad frame."""

from __future__ import annotations

import random
from pathlib import Path

import can
import numpy as np
import pytest

from bench.analysis import ANALYSIS_MESSAGES
from bench.blf import TableBLFWriter
from bench.logread import RunLog, read_frames, read_log
from bench.recorder import BATCH_FRAMES, Recorder
from dbc import database
from dbc.codec import Packer, Parser
from dbc.codec_batch import parse_table

CONTRACT = database.load()
ORIGIN_S = 1_766_000_000.0  # whole seconds, as the recorder takes them


def _values(name: str, rng: random.Random) -> dict[str, float]:
    """Random in-range physical values of every signal of ``name`` but the E2E ones."""
    out = {}
    for s in CONTRACT.message(name).message.signals:
        if s.name in ("Counter", "CRC", "Checksum"):
            continue
        low = s.minimum if s.minimum is not None else 0.0
        high = s.maximum if s.maximum is not None else 1.0
        out[s.name] = rng.uniform(low, high)
    return out


def _bus(n_ticks: int, seed: int, corrupt: bool) -> list[tuple[can.Message, int, bool]]:
    """Frames of a bench bus (plant, TCU and bench messages at their cycles), each with
    its tick and whether the bench sent it; with ``corrupt``, every kind of bad frame."""
    rng = random.Random(seed)
    packers = {node: Packer(CONTRACT, node) for node in CONTRACT.node_address}
    frames: list[tuple[can.Message, int, bool]] = []
    for tick in range(n_ticks):
        for name in CONTRACT.messages:
            spec = CONTRACT.message(name)
            if name.startswith("SIM_") or tick % spec.cycle_ms:
                continue
            sender = spec.senders[0]
            msg = packers[sender].pack(name, _values(name, rng))
            frames.append((msg, tick, sender == "BENCH"))
    if corrupt:
        stat = frames[40][0]
        for i in range(0, len(frames), 97):
            msg, tick, sent = frames[i]
            data = bytearray(msg.data)
            kind = i // 97 % 7
            if kind == 0:  # a flipped bit: bad CRC or checksum
                data[0] ^= 0x10
            elif kind == 1:  # one byte short: wrong DLC
                data = data[:-1]
            elif kind == 2:  # a replay: repeated counter
                data = bytearray(stat.data)
                msg = stat
            if kind in (0, 1, 2):
                frames[i] = (
                    can.Message(arbitration_id=msg.arbitration_id, data=data,
                                is_extended_id=True, dlc=len(data), check=False),
                    tick, sent,
                )
            elif kind == 3:  # unknown ID and a standard-ID frame
                frames.insert(i, (can.Message(arbitration_id=0x18FEEE42, data=b"\1" * 8), tick,
                                  False))
                frames.insert(i, (can.Message(arbitration_id=0x123, data=b"\2" * 8,
                                              is_extended_id=False), tick, False))
            elif kind == 4:  # an error frame and a remote frame
                frames.insert(i, (can.Message(is_error_frame=True, arbitration_id=0x20000080,
                                              data=b"\0" * 4), tick, False))
                frames.insert(i, (can.Message(arbitration_id=msg.arbitration_id,
                                              is_remote_frame=True, dlc=8), tick, False))
            elif kind == 5:  # a frame lost: the next counter skips one
                del frames[i]
    return frames


def _record(path: Path, frames: list[tuple[can.Message, int, bool]], keep_log: bool) -> Recorder:
    recorder = Recorder(path, CONTRACT, origin_s=ORIGIN_S, keep_log=keep_log)
    for msg, tick, sent in frames:
        recorder.record(msg, tick, sent=sent)
    recorder.close()
    return recorder


def _same_log(a: RunLog, b: RunLog) -> None:
    assert a.frames == b.frames and a.rejected == b.rejected
    assert list(a.series) == list(b.series)
    for name, series in a.series.items():
        other = b.series[name]
        assert series.t_s.tobytes() == other.t_s.tobytes(), name
        assert list(series.signals) == list(other.signals), name
        for signal, values in series.signals.items():
            assert values.tobytes() == other[signal].tobytes(), (name, signal)


def test_the_blf_is_python_cans_byte_for_byte(tmp_path: Path) -> None:
    frames = _bus(3000, seed=1, corrupt=False)  # several containers
    assert len(frames) > 3 * BATCH_FRAMES
    ours = _record(tmp_path / "ours.blf", frames, keep_log=True)
    theirs = can.BLFWriter(str(tmp_path / "theirs.blf"))
    table = ours.frame_table()
    for row in range(len(table)):
        msg = table.message(row)
        msg.channel = 0
        theirs.on_message_received(msg)
    theirs.stop()
    assert (tmp_path / "ours.blf").read_bytes() == (tmp_path / "theirs.blf").read_bytes()


def test_a_table_with_error_frames_goes_through_python_can_frame_by_frame(tmp_path: Path) -> None:
    frames = _bus(200, seed=2, corrupt=True)
    table = _record(tmp_path / "r.blf", frames, keep_log=False).frame_table()
    assert table.is_error_frame.any()
    ours = TableBLFWriter(str(tmp_path / "ours.blf"))
    ours.write_table(table)
    ours.stop()
    theirs = can.BLFWriter(str(tmp_path / "theirs.blf"))
    for row in range(len(table)):
        msg = table.message(row)
        msg.channel = 0
        theirs.on_message_received(msg)
    theirs.stop()
    assert (tmp_path / "ours.blf").read_bytes() == (tmp_path / "theirs.blf").read_bytes()


@pytest.mark.parametrize("corrupt", [False, True])
def test_the_frames_in_memory_are_the_frames_of_the_log(tmp_path: Path, corrupt: bool) -> None:
    frames = _bus(1500, seed=3, corrupt=corrupt)
    memory = _record(tmp_path / "run.blf", frames, keep_log=True).frame_table()
    disk = read_frames(tmp_path / "run.blf")
    assert len(memory) == len(disk) == len(frames)
    for column in ("arbitration_id", "is_extended_id", "is_remote_frame", "is_error_frame",
                   "is_fd", "is_rx", "dlc", "length"):
        assert np.array_equal(getattr(memory, column), getattr(disk, column)), column
    assert np.array_equal(memory.data, disk.data)
    # the BLF keeps nanoseconds (cut): the same times to the microsecond
    assert np.array_equal(np.round((memory.timestamp_s - ORIGIN_S) * 1e6),
                          np.round((disk.timestamp_s - ORIGIN_S) * 1e6))
    messages = list(CONTRACT.messages)
    _same_log(read_log(memory, CONTRACT, messages), read_log(tmp_path / "run.blf", CONTRACT,
                                                              messages))


def test_without_the_log_nothing_is_written_and_the_frames_are_the_same(tmp_path: Path) -> None:
    frames = _bus(500, seed=4, corrupt=True)
    kept = _record(tmp_path / "kept.blf", frames, keep_log=True).frame_table()
    skipped = _record(tmp_path / "logs" / "skipped.blf", frames, keep_log=False).frame_table()
    assert not (tmp_path / "logs").exists()
    _same_log(read_log(kept, CONTRACT, ANALYSIS_MESSAGES),
              read_log(skipped, CONTRACT, ANALYSIS_MESSAGES))


@pytest.mark.parametrize("seed", [5, 6])
def test_the_batch_parser_gives_the_parsers_verdicts_frame_by_frame(
    tmp_path: Path, seed: int
) -> None:
    frames = _bus(2000, seed=seed, corrupt=True)
    table = _record(tmp_path / "r.blf", frames, keep_log=False).frame_table()
    now_ms = np.round((table.timestamp_s - ORIGIN_S) * 1000).astype(np.int64)
    allowed = {name: list(CONTRACT.node_address) for name in CONTRACT.messages}
    batch = Parser(CONTRACT, CONTRACT.messages, allowed_senders=allowed)
    # the parser frame by frame, by hand: the reference
    single = Parser(CONTRACT, CONTRACT.messages, allowed_senders=allowed)
    rows: dict[str, list[int]] = {}
    values: dict[str, list[dict[str, float]]] = {}
    for row in range(len(table)):
        decoded = single.parse(table.message(row), int(now_ms[row]))
        if decoded is not None:
            rows.setdefault(decoded.name, []).append(row)
            values.setdefault(decoded.name, []).append(decoded.signals)
    accepted = parse_table(batch, table, now_ms)
    for name, result in accepted.items():
        assert result.rows.tolist() == rows.get(name, []), name
        for signal, column in result.signals.items():
            expected = [float(v[signal]) for v in values.get(name, [])]
            assert column.tobytes() == np.asarray(expected, dtype=np.float64).tobytes()
    assert batch.rejections == single.rejections and sum(single.rejections.values()) > 20
    reasons = {reason.value for _, reason in single.rejections}
    assert reasons >= {"bad_checksum", "wrong_dlc", "unknown_id", "not_data_frame"}, reasons
    assert reasons & {"counter_repeated", "counter_skipped"}, reasons
    assert batch.accepted == single.accepted and batch.ignored == single.ignored
    assert batch.frames_lost == single.frames_lost and sum(single.frames_lost.values())
    assert batch.streams_invalid == single.streams_invalid
    assert batch.untrusted == single.untrusted
    assert batch._last_counter == single._last_counter
    assert batch._streams == single._streams
    assert batch.health._last == single.health._last


def test_a_run_that_recorded_nothing_reads_as_an_empty_log(tmp_path: Path) -> None:
    recorder = _record(tmp_path / "empty.blf", [], keep_log=True)
    memory = read_log(recorder.frame_table(), CONTRACT, ANALYSIS_MESSAGES)
    _same_log(memory, read_log(tmp_path / "empty.blf", CONTRACT, ANALYSIS_MESSAGES))
    assert memory.frames == 0 and all(len(s) == 0 for s in memory.series.values())
