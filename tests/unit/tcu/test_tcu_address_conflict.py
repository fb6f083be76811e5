"""The TCU node on an address conflict (J1939-81, without the address claim): frames
under its own source address 0x03 that it did not send set TcuFltAddressConflict, held
like the other fault bits; when they are the TCU's own messages (a second controller)
the TCU goes to its safe state and stays there while they go on."""

from __future__ import annotations

import can
import pytest

from dbc import database
from dbc.codec import Parser, Reject
from dbc.enums import FailReason, Phase
from tcu.node import FAULT_HOLD_MS, TcuNode

CONTRACT = database.load()
TCU_SENDS = ("TSC1", "MG1_CMD", "CLU_CMD", "SAC_CMD", "ETC1", "ETC2", "TCU_STAT", "TCU_VEH")


def _second_tcu_frames() -> dict[str, can.Message]:
    """One frame of every message a second TCU sends (under 0x03, of course)."""
    other = TcuNode(CONTRACT, "none")
    frames = {}
    for tick in range(100):  # ETC2's cycle: every message at least once
        for msg in other.step(tick):
            spec = CONTRACT.lookup(msg.arbitration_id)
            assert spec is not None
            frames.setdefault(spec.name, msg)
    assert set(frames) == set(TCU_SENDS)
    return frames


SECOND = _second_tcu_frames()


def _status(frames: list[can.Message]) -> dict[str, float] | None:
    """The TCU_STAT among ``frames``, decoded (as the bench reads it)."""
    parser = Parser(CONTRACT, ["TCU_STAT"], own_nodes=["BENCH"])
    for msg in frames:
        decoded = parser.parse(msg, 0)
        if decoded is not None:
            return dict(decoded.signals)
    return None


def test_the_node_sends_exactly_the_messages_it_treats_as_its_own() -> None:
    tcu = TcuNode(CONTRACT, "none")
    assert set(tcu.schedule.names) == set(TCU_SENDS)


@pytest.mark.parametrize("name", TCU_SENDS)
def test_an_own_message_from_someone_else_idle_is_a_fault_and_the_safe_state(name: str) -> None:
    tcu = TcuNode(CONTRACT, "none")
    for tick in range(5):
        tcu.step(tick)
    assert tcu.outputs.phase is Phase.IDLE and not tcu.outputs.faults.address_conflict
    tcu.receive(SECOND[name], 5)
    frames = tcu.step(5)
    assert tcu.parser.rejections[(name, Reject.ADDRESS_CONFLICT)] == 1
    out = tcu.outputs
    assert out.phase is Phase.SAFE_STATE and out.phase_changed
    assert out.faults.address_conflict and out.faults.safe_state
    assert out.fail_reason is FailReason.ADDRESS_CONFLICT
    assert not out.faults.shift_aborted  # no shift was running
    status = _status(frames)  # sent at once, on the phase change
    assert status is not None
    assert status["TcuFltAddressConflict"] == 1 and status["TcuPhase"] == Phase.SAFE_STATE
    assert status["TcuFailReason"] == FailReason.ADDRESS_CONFLICT
    assert tcu.bus_report().address_conflicts == 1
    assert tcu.bus_report().safe_state_entries == 1


def test_the_fault_bit_is_held_for_the_hold_time_after_the_last_conflict() -> None:
    tcu = TcuNode(CONTRACT, "none")
    tcu.step(0)
    tcu.receive(SECOND["TSC1"], 0)
    tcu.step(1)
    assert tcu.outputs.faults.address_conflict
    tcu.step(1 + FAULT_HOLD_MS - 1)
    assert tcu.outputs.faults.address_conflict
    assert tcu.outputs.phase is Phase.SAFE_STATE
    tcu.step(1 + FAULT_HOLD_MS + 1)
    assert not tcu.outputs.faults.address_conflict
    # no plant feedback here: the safe state is left only as always (feedback valid)
    assert tcu.outputs.phase is Phase.SAFE_STATE


def test_a_conflict_on_a_message_the_tcu_does_not_control_is_reported_only() -> None:
    """A frame under 0x03 of a message the TCU does not send (here EEC1, a consumed
    one): an address conflict in TCU_STAT, but no second controller of the actuators."""
    tcu = TcuNode(CONTRACT, "none")
    tcu.step(0)
    eec1 = CONTRACT.message("EEC1").frame_id(CONTRACT.node_address["TCU"])
    tcu.receive(can.Message(arbitration_id=eec1, is_extended_id=True, data=bytes(8)), 0)
    frames = tcu.step(10)
    assert tcu.parser.rejections[("EEC1", Reject.ADDRESS_CONFLICT)] == 1
    assert tcu.outputs.faults.address_conflict
    assert tcu.outputs.phase is Phase.IDLE
    assert tcu.outputs.fail_reason is FailReason.NONE
    status = _status(frames)
    assert status is not None and status["TcuFltAddressConflict"] == 1
    assert status["TcuPhase"] == Phase.IDLE


def test_a_clean_bus_reports_no_conflict() -> None:
    tcu = TcuNode(CONTRACT, "none")
    frames = tcu.step(0)
    status = _status(frames)
    assert status is not None and status["TcuFltAddressConflict"] == 0
