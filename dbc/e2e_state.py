"""E2E state of one received stream, after AUTOSAR E2E's state machine (pure functions).

A *stream* is one consumed message from one sender (the key the parser keeps its
rolling counters under). Each frame that reaches the E2E check gives one of:

* its counter delta to the stream's previous frame (:func:`counter_check`), checked
  against the message's **max delta counter** (AUTOSAR's MaxDeltaCounter, DBC
  attribute ``E2EMaxDeltaCounter``): delta 1 is the next frame; 2..max_delta means
  ``delta - 1`` frames were lost on the way, the frame itself is good (a lost frame
  is not an attack: the message time-out covers a gap that matters); delta 0 is a
  repeat and anything above max_delta a jump, both errors;
* a bad checksum or CRC: an error.

The stream's state then follows :func:`next_stream_status`:

* VALID -> INVALID: ``invalid_after_errors`` errors with fewer than
  ``valid_after_frames`` good frames between any two of them;
* INVALID -> VALID: ``valid_after_frames`` good frames in a row.

Errors count as consecutive unless a run of ``valid_after_frames`` good frames
separates them (that run clears them, in either state). Strictly consecutive errors
would let a replay through: stale frames interleaved with the live ones make every
other frame good (the live frame after a repeat, the frame after a resynchronising
jump), and the error count would restart at each of them.

An INVALID stream is treated like a time-out: its message is not alive
(:class:`dbc.health.MessageHealth`), its frames are not acted on. The parser
(:class:`dbc.codec.Parser`) applies these functions; nothing here keeps state.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from dbc.e2e import COUNTER_MODULO


class StreamState(enum.Enum):
    """Whether a received stream is trusted."""

    VALID = "valid"
    INVALID = "invalid"


class CounterCheck(enum.Enum):
    """What a frame's counter says about the frames before it."""

    OK = "ok"  # the next frame (delta 1), or the stream's first
    LOST = "lost"  # delta 2..max_delta: frames lost on the way, this one is good
    REPEATED = "repeated"  # delta 0: an error
    JUMP = "jump"  # delta beyond max_delta (a stale or replayed frame): an error


@dataclass(frozen=True, slots=True)
class StreamConfig:
    """One message's E2E state parameters (DBC message attributes, dbc.database).

    :param max_delta: largest counter delta still accepted (``E2EMaxDeltaCounter``).
    :param invalid_after_errors: errors that make the stream INVALID
        (``E2EInvalidAfterErrors``).
    :param valid_after_frames: good frames in a row that clear the errors and make
        an INVALID stream VALID again (``E2EValidAfterFrames``).
    """

    max_delta: int
    invalid_after_errors: int
    valid_after_frames: int


@dataclass(frozen=True, slots=True)
class StreamStatus:
    """A stream's state: ``StreamStatus()`` is a clean VALID stream.

    :param errors: errors since the last run of ``valid_after_frames`` good frames.
    :param good: good frames in a row, counted only while there is something to
        clear (errors, or the INVALID state).
    """

    state: StreamState = StreamState.VALID
    errors: int = 0
    good: int = 0


#: the state of a stream without errors (the parser keeps no entry for it)
CLEAN = StreamStatus()


def counter_check(previous: int | None, counter: int, max_delta: int) -> tuple[CounterCheck, int]:
    """The frame's counter against the stream's previous one (4-bit, wrapping).

    :returns: the check and the number of frames lost before this one.
    """
    if previous is None:
        return CounterCheck.OK, 0
    delta = (counter - previous) % COUNTER_MODULO
    if delta == 1:
        return CounterCheck.OK, 0
    if delta == 0:
        return CounterCheck.REPEATED, 0
    if delta <= max_delta:
        return CounterCheck.LOST, delta - 1
    return CounterCheck.JUMP, 0


def next_stream_status(
    status: StreamStatus,
    *,
    frame_ok: bool,
    invalid_after_errors: int,
    valid_after_frames: int,
) -> StreamStatus:
    """The stream's status after one more frame (pure).

    :param frame_ok: the frame passed its E2E check (checksum, counter within max
        delta); ``False`` for a bad checksum, a repeat or a jump.
    """
    if frame_ok:
        if status is CLEAN or (status.state is StreamState.VALID and status.errors == 0):
            return CLEAN
        good = status.good + 1
        if good >= valid_after_frames:
            return CLEAN  # the errors are cleared; an INVALID stream is VALID again
        return StreamStatus(status.state, status.errors, good)
    errors = min(status.errors + 1, invalid_after_errors)
    if errors >= invalid_after_errors:
        return StreamStatus(StreamState.INVALID, errors, 0)
    return StreamStatus(status.state, errors, 0)
