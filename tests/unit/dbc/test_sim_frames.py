"""The lockstep SIM_SYNC/SIM_ACK frames: the shifted fast path gives the packer's bytes."""

from __future__ import annotations

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dbc import database
from dbc.runtime import AckKind, SimState
from dbc.runtime.sim_protocol import SimFrames

CONTRACT = database.load()


@settings(max_examples=200, deadline=None)
@given(st.integers(-5, 2**32 + 5), st.sampled_from(list(SimState)), st.sampled_from(list(AckKind)))
@pytest.mark.parametrize("identity", ["PLANT", "TCU", "BENCH"])
def test_sim_frames_are_the_packers(
    identity: str, tick: int, state: SimState, kind: AckKind
) -> None:
    sim = SimFrames(CONTRACT, identity)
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
        assert sim.read_sync(sim.sync(tick, state)) == (tick, state)
        assert sim.read_ack(sim.ack(tick, kind)) == (identity, tick, kind)
        assert sim.is_sync(sim.sync(tick, state)) and sim.is_ack(sim.ack(tick, kind))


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
    other = can.Message(arbitration_id=sync.arbitration_id, data=bytes(4))
    assert not sim.is_sync(other)  # wrong DLC
