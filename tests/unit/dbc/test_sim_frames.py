"""The lockstep SIM_SYNC/SIM_ACK frames: the shifted fast path gives the packer's bytes,
the run's session travels in both, and the drivers refuse (and count) a frame of
another session instead of acting on it."""

from __future__ import annotations

import collections
import time
from collections.abc import Iterator
from typing import ClassVar

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dbc import database
from dbc.codec import Decoded
from dbc.errors import LockstepError
from dbc.runtime import (
    FOREIGN_SESSION,
    SESSION_UNSET,
    AckKind,
    CanNode,
    LockstepMaster,
    LockstepParticipant,
    SimState,
    new_session,
    parse_session,
    session_from_env,
)
from dbc.runtime.sim_protocol import NO_CULPRIT, SimFrames, session_max

CONTRACT = database.load()
SESSION = 0xBEEF
OTHER = 0x1234


@settings(max_examples=200, deadline=None)
@given(
    st.integers(-5, 2**32 + 5),
    st.sampled_from(list(SimState)),
    st.sampled_from(list(AckKind)),
    st.integers(0, 0xFFFF),
)
@pytest.mark.parametrize("identity", ["PLANT", "TCU", "BENCH"])
def test_sim_frames_are_the_packers(
    identity: str, tick: int, state: SimState, kind: AckKind, session: int
) -> None:
    sim = SimFrames(CONTRACT, identity, session)
    assert sim._fast
    for fast, packed in (
        (sim.sync(tick, state), sim._pack_sync(tick, state)),
        (sim.ack(tick, kind), sim._pack_ack(tick, kind)),
    ):
        assert (fast.arbitration_id, bytes(fast.data), fast.dlc, fast.is_extended_id) == (
            packed.arbitration_id,
            bytes(packed.data),
            packed.dlc,
            packed.is_extended_id,
        )
    if 0 <= tick < 2**32:
        assert sim.read_sync(sim.sync(tick, state)) == (tick, state, session)
        assert sim.read_ack(sim.ack(tick, kind)) == (identity, tick, kind, session)
        assert sim.is_sync(sim.sync(tick, state)) and sim.is_ack(sim.ack(tick, kind))
        assert sim.culprit(sim.sync(tick, state)) is None


def test_the_session_and_culprit_bytes() -> None:
    plant = SimFrames(CONTRACT, "PLANT", SESSION)
    sync = plant.sync(0x01020304, SimState.RUN)
    # tick, state 0 with unused bits 34-39 as 1, session little-endian, no culprit
    assert bytes(sync.data).hex().upper() == "04030201FCEFBEFF"
    abort = plant.sync(7, SimState.ABORT, culprit="TCU")
    assert bytes(abort.data).hex().upper() == "07000000FEEFBE03"
    assert plant.read_sync(abort) == (7, SimState.ABORT, SESSION)
    assert plant.culprit(abort) == "TCU"
    ack = SimFrames(CONTRACT, "BENCH", SESSION).ack(50, AckKind.TICK_DONE)
    assert bytes(ack.data).hex().upper() == "32000000F9FCEFBE"
    assert SimFrames(CONTRACT, "PLANT").read_sync(sync)[2] == SESSION  # read whatever it is
    assert NO_CULPRIT == 0xFF


def test_session_values() -> None:
    assert session_max(CONTRACT) == 0xFFFF
    drawn = {new_session(CONTRACT) for _ in range(2000)}
    assert SESSION_UNSET not in drawn and max(drawn) <= 0xFFFF and len(drawn) > 1900
    assert parse_session("48879", CONTRACT) == parse_session("0xBEEF", CONTRACT) == SESSION
    for bad in ("0", "65536", "-1", "beef", ""):
        with pytest.raises(ValueError, match=r"allowed 1\.\.65535"):
            parse_session(bad, CONTRACT)
    with pytest.raises(ValueError):
        SimFrames(CONTRACT, "PLANT", 0x10000)


def test_session_from_the_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("HEVAMT_SESSION", raising=False)
    assert session_from_env(CONTRACT) is None
    monkeypatch.setenv("HEVAMT_SESSION", "0x2A")
    assert session_from_env(CONTRACT) == 42
    monkeypatch.setenv("HEVAMT_SESSION", "zero")
    with pytest.raises(ValueError, match="HEVAMT_SESSION=zero"):
        session_from_env(CONTRACT)


def test_unknown_state_and_kind_are_value_errors() -> None:
    sim = SimFrames(CONTRACT, "TCU")
    sync = sim.sync(7, SimState.RUN)
    sync.data[4] |= 0x03  # SimState 3: not defined
    with pytest.raises(ValueError):
        sim.read_sync(sync)
    ack = sim.ack(7, AckKind.JOIN)
    ack.data[5] |= 0x03
    with pytest.raises(ValueError):
        sim.read_ack(ack)
    other = can.Message(arbitration_id=sync.arbitration_id, data=bytes(5))
    assert not sim.is_sync(other)  # wrong DLC (the layout before the session)


# ---------------------------------------------------------------------------
# the drivers with a scripted bus


class ScriptedBus(can.BusABC):
    """Hands out the frames queued in ``inbox`` (``None`` when empty, after a short
    wait) and keeps what the driver sends."""

    #: every bus made in the running test, shut down after it (python-can warns at
    #: exit about a bus that never was)
    made: ClassVar[list[ScriptedBus]] = []

    def __init__(self, frames: list[can.Message]) -> None:
        self.inbox = collections.deque(frames)
        self.sent: list[can.Message] = []
        super().__init__(channel="scripted")
        ScriptedBus.made.append(self)

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        if self.inbox:
            return self.inbox.popleft(), False
        time.sleep(min(timeout or 0.0, 0.005))
        return None, False

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        self.sent.append(msg)


@pytest.fixture(autouse=True)
def _shut_scripted_buses() -> Iterator[None]:
    yield
    while ScriptedBus.made:
        ScriptedBus.made.pop().shutdown()


class Listener(CanNode):
    """Hears everything (as the bench records), consumes nothing, sends nothing."""

    def __init__(self, identity: str, finish_after: int | None = None) -> None:
        super().__init__(CONTRACT, [identity], [])
        self.heard: list[can.Message] = []
        self.finish_after = finish_after
        self.steps = 0

    def receive(self, msg: can.Message, now_ms: int) -> None:
        self.heard.append(msg)

    def on_message(self, frame: Decoded, now_ms: int) -> None:
        del frame, now_ms

    def step(self, tick: int) -> list[can.Message]:
        self.steps += 1
        return []

    @property
    def finished(self) -> bool:
        return self.finish_after is not None and self.steps >= self.finish_after


def test_a_participant_never_obeys_a_sync_of_another_session() -> None:
    master, forger = SimFrames(CONTRACT, "PLANT", SESSION), SimFrames(CONTRACT, "PLANT", OTHER)
    forged = forger.sync(0, SimState.ABORT)
    bus = ScriptedBus(
        [forged, master.sync(0, SimState.RUN), forger.sync(1, SimState.RUN),
         master.sync(1, SimState.END)]
    )
    node = Listener("TCU")
    stats = LockstepParticipant(CONTRACT, bus, node, 1, timeout_s=1.0, session=SESSION).run()
    assert stats.end_state == "finished" and stats.steps == 1  # stepped 0 only, not the forged 1
    assert stats.sim_refused == {FOREIGN_SESSION: 2}
    assert node.bus_report().sim_refused == {FOREIGN_SESSION: 2}
    assert forged in node.heard  # heard (the bench records it), not acted on
    acks = [SimFrames(CONTRACT, "TCU").read_ack(m) for m in bus.sent]
    assert ("TCU", 0, AckKind.TICK_DONE, SESSION) in acks
    assert all(session == SESSION for *_, session in acks)


def test_a_participant_with_only_foreign_syncs_says_so_when_it_gives_up() -> None:
    forger = SimFrames(CONTRACT, "PLANT", OTHER)
    bus = ScriptedBus([forger.sync(0, SimState.RUN), forger.sync(1, SimState.RUN)])
    participant = LockstepParticipant(
        CONTRACT, bus, Listener("BENCH"), 50, join_timeout_s=0.3, session=SESSION
    )
    with pytest.raises(LockstepError) as caught:
        participant.run()
    assert str(caught.value) == (
        "lockstep: no SIM_SYNC from PLANT within 0.3 s of joining "
        f"(refused 2 SIM_SYNCs from PLANT of session {OTHER}, not this run's {SESSION})"
    )


def test_an_abort_names_the_culprit() -> None:
    master = SimFrames(CONTRACT, "PLANT", SESSION)
    bus = ScriptedBus([master.sync(0, SimState.RUN), master.sync(0, SimState.ABORT, "TCU")])
    with pytest.raises(LockstepError) as caught:
        LockstepParticipant(CONTRACT, bus, Listener("BENCH"), 50, session=SESSION).run()
    assert str(caught.value) == (
        "lockstep: no SIM_ACK from TCU in time: PLANT ended the run at tick 0"
    )
    assert caught.value.silent_nodes == ("TCU",)


def test_the_master_does_not_count_acks_of_another_session() -> None:
    tcu, other = SimFrames(CONTRACT, "TCU", SESSION), SimFrames(CONTRACT, "TCU", OTHER)
    bus = ScriptedBus(
        [other.ack(0, AckKind.JOIN), tcu.ack(0, AckKind.JOIN),
         other.ack(0, AckKind.TICK_DONE), tcu.ack(0, AckKind.TICK_DONE)]
    )
    node = Listener("PLANT")
    stats = LockstepMaster(CONTRACT, bus, node, {"TCU": 1}, session=SESSION).run(max_ticks=1)
    assert stats.ticks == 1 and stats.sim_refused == {FOREIGN_SESSION: 2}
    assert node.bus_report().sim_refused == {FOREIGN_SESSION: 2}
    reader = SimFrames(CONTRACT, "TCU")
    assert [reader.read_sync(m) for m in bus.sent] == [
        (0, SimState.RUN, SESSION), (1, SimState.END, SESSION)
    ]


def test_a_master_given_only_foreign_acks_aborts_naming_the_node() -> None:
    tcu, other = SimFrames(CONTRACT, "TCU", SESSION), SimFrames(CONTRACT, "TCU", OTHER)
    bus = ScriptedBus(
        [tcu.ack(0, AckKind.JOIN), other.ack(0, AckKind.TICK_DONE),
         other.ack(0, AckKind.TICK_DONE)]
    )
    master = LockstepMaster(
        CONTRACT, bus, Listener("PLANT"), {"TCU": 1}, timeout_s=0.3, session=SESSION
    )
    with pytest.raises(LockstepError) as caught:
        master.run(max_ticks=5)
    assert str(caught.value) == (
        "lockstep: no SIM_ACK(0) from TCU within 0.3 s: node silent or dead "
        f"(refused 2 SIM_ACKs from TCU of session {OTHER}, not this run's {SESSION})"
    )
    abort = bus.sent[-1]
    reader = SimFrames(CONTRACT, "TCU")
    assert reader.read_sync(abort) == (0, SimState.ABORT, SESSION)
    assert reader.culprit(abort) == "TCU"


def test_a_peer_ack_of_another_session_does_not_release_its_frames() -> None:
    """The bench holds the TCU's frames of a tick until the TCU's SIM_ACK: one of
    another session is refused and does not end the batch."""
    master = SimFrames(CONTRACT, "PLANT", SESSION)
    tcu, other = SimFrames(CONTRACT, "TCU", SESSION), SimFrames(CONTRACT, "TCU", OTHER)
    foreign_ack = other.ack(0, AckKind.TICK_DONE)
    bus = ScriptedBus(
        [master.sync(0, SimState.RUN), foreign_ack, tcu.ack(0, AckKind.TICK_DONE),
         master.sync(1, SimState.END)]
    )
    node = Listener("BENCH")
    stats = LockstepParticipant(CONTRACT, bus, node, 50, session=SESSION).run()
    assert stats.sim_refused == {FOREIGN_SESSION: 1}
    assert foreign_ack in node.heard
