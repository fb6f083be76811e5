"""E2E stream state (dbc.e2e_state): the pure functions table-style, the parser applying
them (lost frames accepted, repeats and jumps rejected, a burst of errors -> INVALID ->
the message not alive, recovery), and the DBC attributes that configure them."""

from __future__ import annotations

from pathlib import Path

import can
import pytest

from dbc.codec import Packer, Parser, Reject
from dbc.database import DBC_PATH, E2E_STREAM_DEFAULT, load
from dbc.e2e_state import (
    CLEAN,
    CounterCheck,
    StreamState,
    StreamStatus,
    counter_check,
    next_stream_status,
)
from dbc.errors import ContractError

CONTRACT = load()
V, BAD = StreamState.VALID, StreamState.INVALID


@pytest.mark.parametrize(
    ("previous", "counter", "max_delta", "expected"),
    [
        (None, 7, 3, (CounterCheck.OK, 0)),  # the stream's first frame
        (4, 5, 3, (CounterCheck.OK, 0)),
        (15, 0, 3, (CounterCheck.OK, 0)),  # wraps at 16
        (4, 4, 3, (CounterCheck.REPEATED, 0)),
        (4, 6, 3, (CounterCheck.LOST, 1)),
        (4, 7, 3, (CounterCheck.LOST, 2)),  # step 3 = max delta
        (14, 1, 3, (CounterCheck.LOST, 2)),  # across the wrap
        (4, 8, 3, (CounterCheck.JUMP, 0)),  # step 4 > max delta
        (4, 3, 3, (CounterCheck.JUMP, 0)),  # one behind: a stale frame (step 15)
        (4, 6, 1, (CounterCheck.JUMP, 0)),  # max delta 1: no loss accepted
        (4, 2, 14, (CounterCheck.LOST, 13)),  # max delta 14: step 14 still accepted
        (4, 3, 14, (CounterCheck.JUMP, 0)),
    ],
)
def test_counter_check(
    previous: int | None, counter: int, max_delta: int, expected: tuple[CounterCheck, int]
) -> None:
    assert counter_check(previous, counter, max_delta) == expected


# (status before, frame_ok, invalid_after_errors, valid_after_frames) -> status after
TRANSITIONS = [
    # a clean stream stays clean on good frames
    (CLEAN, True, 3, 4, CLEAN),
    # errors accumulate while VALID; the third makes it INVALID
    (CLEAN, False, 3, 4, StreamStatus(V, 1, 0)),
    (StreamStatus(V, 1, 0), False, 3, 4, StreamStatus(V, 2, 0)),
    (StreamStatus(V, 2, 0), False, 3, 4, StreamStatus(BAD, 3, 0)),
    # a good frame between errors does not clear them (a replay interleaved with the
    # live stream: every other frame good) ...
    (StreamStatus(V, 1, 0), True, 3, 4, StreamStatus(V, 1, 1)),
    (StreamStatus(V, 1, 1), False, 3, 4, StreamStatus(V, 2, 0)),
    # ... a run of valid_after_frames good frames does
    (StreamStatus(V, 2, 3), True, 3, 4, CLEAN),
    # INVALID: errors keep it there (bounded count), a good run brings it back
    (StreamStatus(BAD, 3, 0), False, 3, 4, StreamStatus(BAD, 3, 0)),
    (StreamStatus(BAD, 3, 2), False, 3, 4, StreamStatus(BAD, 3, 0)),
    (StreamStatus(BAD, 3, 0), True, 3, 4, StreamStatus(BAD, 3, 1)),
    (StreamStatus(BAD, 3, 3), True, 3, 4, CLEAN),
    # the edges of the configuration: one error invalidates, one good frame recovers
    (CLEAN, False, 1, 1, StreamStatus(BAD, 1, 0)),
    (StreamStatus(BAD, 1, 0), True, 1, 1, CLEAN),
    (StreamStatus(V, 1, 0), True, 3, 1, CLEAN),
]


@pytest.mark.parametrize(("before", "frame_ok", "errors", "frames", "after"), TRANSITIONS)
def test_next_stream_status(
    before: StreamStatus, frame_ok: bool, errors: int, frames: int, after: StreamStatus
) -> None:
    got = next_stream_status(
        before, frame_ok=frame_ok, invalid_after_errors=errors, valid_after_frames=frames
    )
    assert got == after
    if after == CLEAN:
        assert got is CLEAN  # the parser keeps no entry for a clean stream


def _run(frames_ok: list[bool], errors: int = 3, good: int = 4) -> list[StreamState]:
    status = CLEAN
    states = []
    for ok in frames_ok:
        status = next_stream_status(
            status, frame_ok=ok, invalid_after_errors=errors, valid_after_frames=good
        )
        states.append(status.state)
    return states


def test_alternating_errors_make_the_stream_invalid() -> None:
    # replay under the same sender: live and stale frames in turn, every other one good
    assert _run([False, True] * 3)[-2:] == [BAD, BAD]
    assert _run([False, True, True, True, True] * 3) == [V] * 15  # isolated errors
    assert _run([False] * 3 + [True] * 3 + [False] + [True] * 4)[-1] is V


# ------------------------------------------------------------------- the parser
def plant_parser() -> Parser:
    return Parser(CONTRACT, ["SAC_CMD"], own_nodes=["PLANT", "EMT"])


def sac_frames(n: int) -> list[can.Message]:
    packer = Packer(CONTRACT, "TCU")
    return [
        packer.pack("SAC_CMD", {"SacMotorVoltage": 1.0, "SacEnable": 1, "SacRailSelect": 0})
        for _ in range(n)
    ]


def test_a_single_dropped_frame_is_accepted_and_counted() -> None:
    parser = plant_parser()
    f = sac_frames(4)
    assert parser.parse(f[0], 0) is not None
    assert parser.parse(f[1], 1) is not None
    assert parser.parse(f[3], 3) is not None  # f[2] lost
    assert parser.frames_lost == {"SAC_CMD": 1}
    assert not parser.rejections and parser.accepted["SAC_CMD"] == 3
    assert parser.stream_status("SAC_CMD", 0x03) is CLEAN
    assert parser.valid(3)


def test_a_repeat_is_rejected() -> None:
    parser = plant_parser()
    f = sac_frames(2)
    assert parser.parse(f[0], 0) is not None
    assert parser.parse(f[0], 1) is None
    assert parser.rejections == {("SAC_CMD", Reject.COUNTER_REPEATED): 1}
    assert parser.stream_status("SAC_CMD", 0x03) == StreamStatus(V, 1, 0)
    assert parser.parse(f[1], 2) is not None and parser.valid(2)


def test_a_burst_of_errors_invalidates_the_stream_and_good_frames_bring_it_back() -> None:
    parser = plant_parser()
    f = sac_frames(12)
    assert parser.parse(f[0], 0) is not None
    corrupt = bytearray(f[1].data)
    corrupt[0] ^= 0x01
    bad = can.Message(arbitration_id=f[1].arbitration_id, data=corrupt)
    assert parser.parse(bad, 1) is None  # bad CRC
    assert parser.parse(f[0], 2) is None  # repeat (of the last accepted counter)
    assert parser.parse(f[9], 3) is None  # a jump (step 9)
    assert parser.streams_invalid == {"SAC_CMD": 1}
    assert parser.stream_status("SAC_CMD", 0x03).state is BAD
    # the message is not alive, as after a time-out, yet no time-out is counted
    health = parser.health
    assert not health.alive("SAC_CMD", 3) and health.check(3) == ("SAC_CMD",)
    assert not parser.valid(3) and not health.timeouts
    # good frames while INVALID are not acted on ...
    assert [parser.parse(f[k], 3 + k - 9) for k in (10, 11)] == [None, None]
    assert parser.untrusted == {"SAC_CMD": 2}
    assert not parser.valid(5)
    # ... until valid_after_frames (4) good frames in a row: the fourth is delivered
    g = sac_frames(16)  # a fresh packer: counters 0..15, after f[11] (counter 11)
    assert parser.parse(g[12], 6) is None
    assert parser.parse(g[13], 7) is not None
    assert parser.stream_status("SAC_CMD", 0x03) is CLEAN
    assert parser.valid(7) and health.alive("SAC_CMD", 7)
    assert parser.streams_invalid == {"SAC_CMD": 1} and not health.timeouts
    assert parser.rejections == {
        ("SAC_CMD", Reject.BAD_CHECKSUM): 1,
        ("SAC_CMD", Reject.COUNTER_REPEATED): 1,
        ("SAC_CMD", Reject.COUNTER_SKIPPED): 1,
    }


def test_a_replay_interleaved_with_the_live_stream_makes_it_invalid() -> None:
    """Every offset between the replayed and the live counters is caught within a
    few frames, the ones that look like lost frames or a next frame included."""
    for offset in range(16):
        parser = plant_parser()
        live = sac_frames(32)
        stale = live[offset:] + live[:offset]  # the same stream, counters shifted
        frames = [f for pair in zip(live[:8], stale[:8], strict=True) for f in pair]
        for tick, frame in enumerate(frames):
            parser.parse(frame, tick)
        assert parser.streams_invalid == {"SAC_CMD": 1}, offset
        assert not parser.valid(len(frames)), offset


def test_reset_forgets_the_stream_states() -> None:
    parser = plant_parser()
    f = sac_frames(1)
    for tick in range(4):
        parser.parse(f[0], tick)  # a repeat, three times
    assert parser.stream_status("SAC_CMD", 0x03).state is BAD
    parser.reset()
    assert parser.stream_status("SAC_CMD", 0x03) is CLEAN
    assert parser.parse(f[0], 10) is not None and parser.valid(10)


def test_streams_are_kept_per_sender() -> None:
    """A second sender's frames (allowed for the message) do not disturb the first's
    stream: the state is per message and source address, as the counters."""
    parser = Parser(CONTRACT, ["TC1"], allowed_senders={"TC1": ["BENCH", "PLANT"]})
    bench, plant = Packer(CONTRACT, "BENCH"), Packer(CONTRACT, "PLANT")
    values = {
        s.name: min(max(0.0, float(s.minimum or 0)), float(s.maximum or 0))
        for s in CONTRACT.message("TC1").message.signals
    }
    for tick in range(10):
        assert parser.parse(bench.pack("TC1", values), 2 * tick) is not None
        assert parser.parse(plant.pack("TC1", values), 2 * tick + 1) is not None
    assert not parser.rejections and not parser.frames_lost


# ---------------------------------------------------------------- the attributes
def test_the_shipped_dbc_gives_every_message_the_defaults() -> None:
    assert E2E_STREAM_DEFAULT.max_delta == 3
    for spec in CONTRACT.messages.values():
        assert spec.e2e_stream == E2E_STREAM_DEFAULT, spec.name


def _dbc(tmp_path: Path, *replace: tuple[str, str], extra: str = "") -> str:
    text = DBC_PATH.read_text()
    for old, new in replace:
        assert old in text
        text = text.replace(old, new)
    if extra:
        text = text.replace('VAL_ ', extra + "\nVAL_ ", 1)
    path = tmp_path / "contract.dbc"
    path.write_text(text)
    return str(path)


SAC_ID = 2298425347


def test_a_message_sets_its_own_values(tmp_path: Path) -> None:
    extra = (
        f'BA_ "E2EMaxDeltaCounter" BO_ {SAC_ID} 6;\n'
        f'BA_ "E2EInvalidAfterErrors" BO_ {SAC_ID} 2;\n'
        f'BA_ "E2EValidAfterFrames" BO_ {SAC_ID} 10;'
    )
    contract = load(_dbc(tmp_path, extra=extra))
    sac = contract.message("SAC_CMD").e2e_stream
    assert (sac.max_delta, sac.invalid_after_errors, sac.valid_after_frames) == (6, 2, 10)
    assert contract.message("TSC1").e2e_stream == E2E_STREAM_DEFAULT
    # the parser takes them: a step of 6 is accepted (5 frames lost)
    parser = Parser(contract, ["SAC_CMD"])
    packer = Packer(contract, "TCU")
    frames = [
        packer.pack("SAC_CMD", {"SacMotorVoltage": 0, "SacEnable": 0, "SacRailSelect": 0})
        for _ in range(7)
    ]
    assert parser.parse(frames[0], 0) is not None and parser.parse(frames[6], 1) is not None
    assert parser.frames_lost == {"SAC_CMD": 5}


def test_the_defaults_come_from_ba_def_def(tmp_path: Path) -> None:
    default = 'BA_DEF_DEF_  "E2EValidAfterFrames" '
    path = _dbc(tmp_path, (default + "4;", default + "7;"))
    assert load(path).message("TC1").e2e_stream.valid_after_frames == 7


@pytest.mark.parametrize(
    ("replace", "extra", "message"),
    [
        # the DBC's own range allows it, the contract does not (max delta 15 = stale)
        (('"E2EMaxDeltaCounter" INT 1 14', '"E2EMaxDeltaCounter" INT 0 100'),
         f'BA_ "E2EMaxDeltaCounter" BO_ {SAC_ID} 15;', "SAC_CMD: E2EMaxDeltaCounter"),
        (('"E2EInvalidAfterErrors" INT 1 255', '"E2EInvalidAfterErrors" INT 0 255'),
         f'BA_ "E2EInvalidAfterErrors" BO_ {SAC_ID} 0;', "SAC_CMD: E2EInvalidAfterErrors"),
        (('BA_DEF_DEF_  "E2EMaxDeltaCounter" 3;', 'BA_DEF_DEF_  "E2EMaxDeltaCounter" 0;'),
         "", "BA_DEF_DEF_ E2EMaxDeltaCounter"),
        (('"E2EValidAfterFrames" INT 1 255', '"E2EValidAfterFrames" FLOAT 0 255'),
         f'BA_ "E2EValidAfterFrames" BO_ {SAC_ID} 2.5;', "E2EValidAfterFrames"),
    ],
)
def test_bad_values_are_refused(
    tmp_path: Path, replace: tuple[str, str], extra: str, message: str
) -> None:
    with pytest.raises(ContractError, match=message):
        load(_dbc(tmp_path, replace, extra=extra))
