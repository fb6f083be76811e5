"""Packer and parser: E2E filling, every rejection case, health, robustness."""

from __future__ import annotations

import can
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dbc import codec_fast, database
from dbc.codec import BitLayout, Packer, Parser, Reject, _E2ELayout
from dbc.database import E2EProfile
from dbc.e2e import crc8_sae_j1850, data_id_bytes, j1939_tsc1_checksum, message_crc
from dbc.errors import EncodeError

CONTRACT = database.load()

SAC = {"SacMotorVoltage": -12.5, "SacEnable": 1, "SacRailSelect": 2}


def sac_signals(voltage: float = -12.5) -> dict[str, float]:
    names = [
        s.name
        for s in CONTRACT.message("SAC_CMD").message.signals
        if s.name not in ("Counter", "CRC")
    ]
    values = dict.fromkeys(names, 0.0)
    values.update({k: v for k, v in SAC.items() if k in values})
    values["SacMotorVoltage"] = voltage
    return values


def tcu_parser(**kwargs: object) -> Parser:
    return Parser(CONTRACT, ["SAC_CMD", "TC1", "TSC1"], own_nodes=["EMT"], **kwargs)  # type: ignore[arg-type]


def zero_signals(name: str) -> dict[str, float]:
    out = {}
    for s in CONTRACT.message(name).message.signals:
        if s.name in ("Counter", "CRC", "Checksum"):
            continue
        low = float(s.minimum) if s.minimum is not None else 0.0
        high = float(s.maximum) if s.maximum is not None else 0.0
        out[s.name] = min(max(0.0, low), high)
    return out


def test_source_address_and_counter_filled() -> None:
    packer = Packer(CONTRACT, "TCU")
    frames = [packer.pack("SAC_CMD", sac_signals()) for _ in range(18)]
    layout = CONTRACT.message("SAC_CMD").message
    counters = [int(layout.decode(f.data)["Counter"]) for f in frames]
    assert counters == [*range(16), 0, 1]
    assert all(f.arbitration_id & 0xFF == 0x03 for f in frames)
    assert all(f.is_extended_id and f.dlc == len(f.data) for f in frames)


def test_crc_byte_is_crc8_of_pgn_and_payload() -> None:
    frame = Packer(CONTRACT, "TCU").pack("SAC_CMD", sac_signals())
    spec = CONTRACT.message("SAC_CMD")
    crc_byte = spec.message.get_signal_by_name("CRC").start // 8
    covered = spec.pgn.to_bytes(3, "little") + bytes(
        b for i, b in enumerate(frame.data) if i != crc_byte
    )
    assert frame.data[crc_byte] == crc8_sae_j1850(covered)


def test_tsc1_checksum_nibble() -> None:
    frame = Packer(CONTRACT, "TCU").pack("TSC1", zero_signals("TSC1"))
    assert frame.data[7] >> 4 == j1939_tsc1_checksum(frame.arbitration_id, frame.data)


def test_round_trip_through_parser() -> None:
    frame = Packer(CONTRACT, "TCU").pack("SAC_CMD", sac_signals(-12.5))
    decoded = tcu_parser().parse(frame, now_ms=0)
    assert decoded is not None
    assert decoded.name == "SAC_CMD" and decoded.source == 0x03
    assert decoded.signals["SacMotorVoltage"] == pytest.approx(-12.5, abs=0.005)


def test_same_pgn_from_another_sender_is_found_by_pgn() -> None:
    # SIM_ACK is defined with the TCU's address; the bench sends it with its own
    frame = Packer(CONTRACT, "BENCH").pack(
        "SIM_ACK", {"SimTick": 7, "SimNode": 0xF9, "SimAckKind": 0, "SimSession": 1}
    )
    assert frame.arbitration_id & 0xFF == 0xF9
    assert CONTRACT.lookup(frame.arbitration_id) is CONTRACT.message("SIM_ACK")


def test_out_of_range_is_saturated_and_counted() -> None:
    packer = Packer(CONTRACT, "TCU")
    high = float(CONTRACT.message("SAC_CMD").message.get_signal_by_name("SacMotorVoltage").maximum)
    frame = packer.pack("SAC_CMD", sac_signals(high + 100.0))
    decoded = tcu_parser().parse(frame, 0)
    assert decoded is not None and decoded.signals["SacMotorVoltage"] == pytest.approx(high)
    assert packer.saturations[("SAC_CMD", "SacMotorVoltage")] == 1


@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
def test_non_finite_values_refused(bad: float) -> None:
    with pytest.raises(EncodeError, match="not finite"):
        Packer(CONTRACT, "TCU").pack("SAC_CMD", sac_signals(bad))


def test_missing_signal_and_unknown_message_refused() -> None:
    packer = Packer(CONTRACT, "TCU")
    with pytest.raises(EncodeError, match="missing signal"):
        packer.pack("SAC_CMD", {"SacMotorVoltage": 1.0})
    with pytest.raises(EncodeError, match="unknown message"):
        packer.pack("NOPE", {})


# ------------------------------------------------------------------ rejections


def _frame(packer: Packer) -> can.Message:
    return packer.pack("SAC_CMD", sac_signals())


def test_unknown_id() -> None:
    parser = tcu_parser()
    assert parser.parse(can.Message(arbitration_id=0x18FEEE00, data=bytes(8)), 0) is None
    assert parser.rejections[("0x18FEEE00", Reject.UNKNOWN_ID)] == 1


def test_standard_and_remote_frames() -> None:
    parser = tcu_parser()
    std = can.Message(arbitration_id=0x123, is_extended_id=False, data=bytes(8))
    remote = can.Message(arbitration_id=0x08FF3003, is_remote_frame=True, dlc=4)
    assert parser.parse(std, 0) is None and parser.parse(remote, 0) is None
    assert sum(n for (_, r), n in parser.rejections.items() if r is Reject.NOT_DATA_FRAME) == 2


def test_a_frame_under_our_own_address_is_an_address_conflict() -> None:
    parser = Parser(CONTRACT, ["SAC_CMD"], own_nodes=["TCU"])
    assert parser.parse(_frame(Packer(CONTRACT, "TCU")), 0) is None
    assert parser.rejections[("SAC_CMD", Reject.ADDRESS_CONFLICT)] == 1
    # a message we do not consume, under our address, is a conflict all the same
    tcu_stat = CONTRACT.message("TCU_STAT")
    other = can.Message(arbitration_id=tcu_stat.frame_id(CONTRACT.node_address["TCU"]),
                        data=bytes(tcu_stat.dlc))
    assert parser.parse(other, 0) is None
    assert parser.rejections[("TCU_STAT", Reject.ADDRESS_CONFLICT)] == 1


def test_foreign_source_address() -> None:
    parser = tcu_parser()
    frame = Packer(CONTRACT, "BENCH").pack("SAC_CMD", sac_signals())  # only the TCU may
    assert parser.parse(frame, 0) is None
    assert parser.rejections[("SAC_CMD", Reject.FOREIGN_SOURCE)] == 1
    allowed = tcu_parser(allowed_senders={"SAC_CMD": ["TCU", "BENCH"]})
    assert allowed.parse(frame, 0) is not None


def test_wrong_dlc() -> None:
    parser = tcu_parser()
    good = _frame(Packer(CONTRACT, "TCU"))
    short = can.Message(arbitration_id=good.arbitration_id, data=good.data[:-1])
    assert parser.parse(short, 0) is None
    assert parser.rejections[("SAC_CMD", Reject.WRONG_DLC)] == 1


@pytest.mark.parametrize("bit", range(0, 32, 3))
def test_bad_checksum_on_any_flipped_bit(bit: int) -> None:
    parser = tcu_parser()
    good = _frame(Packer(CONTRACT, "TCU"))
    data = bytearray(good.data)
    data[bit // 8] ^= 1 << (bit % 8)
    assert parser.parse(can.Message(arbitration_id=good.arbitration_id, data=data), 0) is None
    assert parser.rejections[("SAC_CMD", Reject.BAD_CHECKSUM)] == 1


def test_tsc1_bad_checksum() -> None:
    parser = tcu_parser()
    good = Packer(CONTRACT, "TCU").pack("TSC1", zero_signals("TSC1"))
    data = bytearray(good.data)
    data[3] ^= 0x01
    assert parser.parse(can.Message(arbitration_id=good.arbitration_id, data=data), 0) is None
    assert parser.rejections[("TSC1", Reject.BAD_CHECKSUM)] == 1


def test_repeated_counter_rejected_lost_frames_accepted_and_jumps_rejected() -> None:
    parser = tcu_parser()
    packer = Packer(CONTRACT, "TCU")
    frames = [_frame(packer) for _ in range(12)]
    assert parser.parse(frames[0], 0) is not None
    assert parser.parse(frames[0], 1) is None  # repeated
    assert parser.parse(frames[1], 2) is not None
    assert parser.parse(frames[3], 3) is not None  # frames[2] lost: step 2, accepted
    assert parser.frames_lost["SAC_CMD"] == 1
    assert parser.parse(frames[6], 4) is not None  # two lost: step 3 = max delta
    assert parser.frames_lost["SAC_CMD"] == 3
    assert parser.parse(frames[10], 5) is None  # step 4 > max delta: rejected, resynced
    assert parser.parse(frames[11], 6) is not None
    assert parser.rejections[("SAC_CMD", Reject.COUNTER_REPEATED)] == 1
    assert parser.rejections[("SAC_CMD", Reject.COUNTER_SKIPPED)] == 1
    assert parser.accepted["SAC_CMD"] == 5
    assert not parser.streams_invalid  # two errors, fewer than the three that invalidate


def test_out_of_range_raw_value_rejected() -> None:
    spec = CONTRACT.message("TC1")
    gear = spec.message.get_signal_by_name("TransRequestedGear")
    values = zero_signals("TC1")
    values["TransRequestedGear"] = float(gear.maximum) + 5 * gear.scale  # beyond the DBC range
    values["Counter"] = 0
    values["CRC"] = 0
    data = bytearray(spec.message.encode(values, strict=False))
    crc_byte = spec.message.get_signal_by_name("CRC").start // 8
    covered = spec.pgn.to_bytes(3, "little") + bytes(b for i, b in enumerate(data) if i != crc_byte)
    data[crc_byte] = crc8_sae_j1850(covered)
    parser = tcu_parser()
    assert parser.parse(can.Message(arbitration_id=spec.message.frame_id, data=data), 0) is None
    assert parser.rejections[("TC1", Reject.OUT_OF_RANGE)] == 1


def test_ignored_messages_are_not_rejections() -> None:
    parser = tcu_parser()
    frame = Packer(CONTRACT, "TCU").pack("ETC2", zero_signals("ETC2"))
    assert parser.parse(frame, 0) is None
    assert parser.ignored == 1 and parser.rejected_total == 0


def test_health_follows_accepted_frames_only() -> None:
    parser = tcu_parser()
    packer = Packer(CONTRACT, "TCU")
    assert not parser.valid(0, ["SAC_CMD"])
    parser.parse(_frame(packer), 10)
    assert parser.valid(16, ["SAC_CMD"]) and not parser.valid(17, ["SAC_CMD"])
    bad = _frame(packer)
    bad.data[0] ^= 0xFF
    parser.parse(bad, 20)  # rejected: does not refresh health
    assert not parser.valid(20, ["SAC_CMD"])


@settings(max_examples=300, deadline=None)
@given(
    st.sampled_from(sorted(CONTRACT.messages)),
    st.binary(min_size=0, max_size=8),
    st.integers(0, 255),
)
def test_garbage_never_raises(name: str, data: bytes, source: int) -> None:
    parser = Parser(CONTRACT, list(CONTRACT.messages), own_nodes=["TCU"])
    frame_id = CONTRACT.message(name).frame_id(source)
    result = parser.parse(can.Message(arbitration_id=frame_id, data=data), 0)
    assert result is None or result.name == name


@settings(max_examples=40, deadline=None)
@given(data=st.data())
@pytest.mark.parametrize("name", sorted(CONTRACT.messages))
def test_bit_layout_matches_cantools(name: str, data: st.DataObject) -> None:
    """The reference bit placement and the generated decode give cantools' bytes and
    values for every message."""
    message = CONTRACT.message(name).message
    assert BitLayout.supports(message)
    raw = {
        s.name: data.draw(
            st.integers(-(1 << (s.length - 1)), (1 << (s.length - 1)) - 1)
            if s.is_signed
            else st.integers(0, (1 << s.length) - 1)
        )
        for s in message.signals
    }
    expected = message.encode(raw, scaling=False, strict=False, padding=True)
    physical = message.decode(expected, decode_choices=False)
    layout = BitLayout(message)
    assert bytes(layout.encode(physical)) == expected
    assert layout.decode(expected) == physical
    fast_decode = codec_fast.decode_function(layout.fields)
    assert fast_decode is not None  # the generated decoder is in use
    for decoded in (layout.decode(expected), fast_decode(expected)):
        assert decoded == physical
        # the same numbers of the same types (an int stays an int, a float a float)
        assert {k: type(v) for k, v in decoded.items()} == {
            k: type(v) for k, v in physical.items()
        }


def _drawn_values(spec: database.MessageSpec, data: st.DataObject) -> dict[str, float]:
    """Values of every signal but the E2E ones: in range, out of range, at the ends."""
    values = {}
    for s in spec.message.signals:
        if s.name in ("Counter", "CRC", "Checksum"):
            continue
        low, high = float(s.minimum), float(s.maximum)
        span = max(high - low, 1.0)
        values[s.name] = data.draw(
            st.one_of(
                st.floats(low, high),
                st.floats(low - span, high + span),
                st.sampled_from([low, high]),
                st.integers(int(low), int(high)) if high - low >= 1 else st.just(low),
            )
        )
    return values


@settings(max_examples=30, deadline=None)
@given(data=st.data())
@pytest.mark.parametrize("name", sorted(CONTRACT.messages))
def test_fast_pack_matches_the_reference(name: str, data: st.DataObject) -> None:
    """Same bytes, counters and saturation counts, in and out of range, frame after frame."""
    spec = CONTRACT.message(name)
    node = spec.senders[0]
    fast, reference = Packer(CONTRACT, node), Packer(CONTRACT, node, fast=False)
    assert fast._tx[name].fast_pack is not None and reference._tx[name].fast_pack is None
    for _ in range(3):
        values = _drawn_values(spec, data)
        a, b = fast.pack(name, values), reference.pack(name, values)
        assert (a.arbitration_id, bytes(a.data), a.dlc) == (b.arbitration_id, bytes(b.data), b.dlc)
        assert a.is_extended_id and not a.is_remote_frame and not a.is_error_frame
    assert fast.saturations == reference.saturations
    assert fast._counters == reference._counters


@settings(max_examples=30, deadline=None)
@given(data=st.data())
@pytest.mark.parametrize("name", sorted(CONTRACT.messages))
def test_reference_pack_matches_cantools(name: str, data: st.DataObject) -> None:
    """The reference frame is cantools' encoding of the clipped values, with the
    counter and the checksum or CRC of dbc.e2e."""
    spec = CONTRACT.message(name)
    values = _drawn_values(spec, data)
    frame = Packer(CONTRACT, spec.senders[0], fast=False).pack(name, values)
    clipped = {
        s.name: min(max(values[s.name], float(s.minimum)), float(s.maximum))
        for s in spec.message.signals
        if s.name in values
    }
    e2e = {s.name for s in spec.message.signals} - set(values)
    clipped.update(dict.fromkeys(e2e, 0))  # counter 0: the packer's first frame
    expected = bytearray(spec.message.encode(clipped, padding=True, strict=False))
    if spec.e2e is E2EProfile.CRC8_SAE_J1850:
        crc_byte = spec.message.get_signal_by_name("CRC").start // 8
        expected[crc_byte] = message_crc(data_id_bytes(spec.pgn), expected, crc_byte)
    elif spec.e2e is E2EProfile.J1939_TSC1:
        expected[7] |= j1939_tsc1_checksum(frame.arbitration_id, expected) << 4
    assert bytes(frame.data) == bytes(expected)


def test_fast_pack_saturates_without_the_reference_walk(monkeypatch: pytest.MonkeyPatch) -> None:
    packer = Packer(CONTRACT, "TCU")

    def no_walk(*args: object) -> None:
        raise AssertionError("the reference walk was taken")

    monkeypatch.setattr(packer, "_pack_checked", no_walk)
    high = CONTRACT.message("SAC_CMD").message.get_signal_by_name("SacMotorVoltage").maximum
    frame = packer.pack("SAC_CMD", sac_signals(high + 100.0))
    assert packer.saturations == {("SAC_CMD", "SacMotorVoltage"): 1}
    reference = Packer(CONTRACT, "TCU", fast=False).pack("SAC_CMD", sac_signals(high + 100.0))
    assert bytes(frame.data) == bytes(reference.data)


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), float("-inf")])
def test_fast_pack_refuses_like_the_reference(bad: float) -> None:
    for packer in (Packer(CONTRACT, "TCU"), Packer(CONTRACT, "TCU", fast=False)):
        with pytest.raises(EncodeError, match="SacMotorVoltage is not finite"):
            packer.pack("SAC_CMD", sac_signals(bad))
        values = sac_signals()
        del values["SacEnable"]
        with pytest.raises(EncodeError, match="missing signal SacEnable"):
            packer.pack("SAC_CMD", values)
        assert packer._counters == {}  # a refused frame uses no counter value


@settings(max_examples=50, deadline=None)
@given(payload=st.binary(min_size=8, max_size=8))
def test_layout_crc8_equals_the_reference_message_crc(payload: bytes) -> None:
    crc_specs = [s for s in CONTRACT.messages.values() if s.e2e is E2EProfile.CRC8_SAE_J1850]
    assert crc_specs
    for spec in crc_specs:
        data = payload[: spec.message.length]
        for fast in (True, False):
            layout = _E2ELayout(spec, fast)
            assert layout.crc8 is not None
            assert layout.crc8(data) == message_crc(layout.data_id, data, layout.crc_byte)


@settings(max_examples=200, deadline=None)
@given(
    st.sampled_from(sorted(CONTRACT.messages)),
    st.binary(min_size=0, max_size=8),
    st.integers(0, 255),
    st.booleans(),
)
def test_fast_parse_matches_the_reference(name: str, data: bytes, source: int, seal: bool) -> None:
    """The same verdicts, names, senders and values (of the same types) from the
    generated decode and CRC as from the reference, on garbage and on sealed frames."""
    frame_id = CONTRACT.message(name).frame_id(source)
    spec = CONTRACT.message(name)
    payload = bytearray(data)
    if seal and len(payload) == spec.dlc:  # a valid checksum, whatever the content
        _E2ELayout(spec, fast=False).seal(frame_id, payload)
    results = []
    for fast in (True, False):
        parser = Parser(CONTRACT, list(CONTRACT.messages), own_nodes=["TCU"], fast=fast)
        got = parser.parse(can.Message(arbitration_id=frame_id, data=payload), 0)
        signals = None if got is None else {k: (v, type(v)) for k, v in got.signals.items()}
        results.append((got is None or got[:2], signals, parser.rejections))
    assert results[0] == results[1]
