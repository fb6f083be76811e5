"""The J1939 identifier helpers of dbc.j1939 against cantools.j1939, for the IDs of
every DBC message (from every node, to several destinations, at several priorities,
on both data pages, with and without the reserved bit)."""

from __future__ import annotations

import itertools

import pytest
from cantools import j1939 as reference

from dbc import database, j1939

CONTRACT = database.load()
SOURCES = sorted({0x00, 0xFF, *CONTRACT.node_address.values()})
DESTINATIONS = (0x00, 0x03, 0x96, 0xFF)


def _variants(frame_id: int) -> list[int]:
    """``frame_id`` at priorities 0, 3, 6 and 7, on both data pages, with and without
    the reserved bit, (for a PDU1 ID) to other destinations, from every DBC node and
    from 0x00 and 0xFF."""
    fields = reference.frame_id_unpack(frame_id)
    pdu_specifics = (
        DESTINATIONS if reference.is_pdu_format_1(fields.pdu_format) else (fields.pdu_specific,)
    )
    return [
        reference.frame_id_pack(prio, reserved, page, fields.pdu_format, ps, source)
        for prio, reserved, page, ps, source in itertools.product(
            (0, 3, 6, 7), (0, 1), (0, 1), pdu_specifics, SOURCES
        )
    ]


IDS = {name: _variants(spec.message.frame_id) for name, spec in CONTRACT.messages.items()}


def test_the_table_covers_both_pdu_formats() -> None:
    formats = {reference.frame_id_unpack(i[0]).pdu_format < 240 for i in IDS.values()}
    assert formats == {True, False}
    assert sum(len(ids) for ids in IDS.values()) > 1000


@pytest.mark.parametrize("name", sorted(IDS))
def test_fields_equal_cantools(name: str) -> None:
    for frame_id in IDS[name]:
        fields = reference.frame_id_unpack(frame_id)
        pdu1 = reference.is_pdu_format_1(fields.pdu_format)
        assert j1939.source_address(frame_id) == fields.source_address
        assert j1939.priority(frame_id) == fields.priority
        assert j1939.pdu_format(frame_id) == fields.pdu_format
        assert j1939.pgn(frame_id) == reference.pgn_from_frame_id(frame_id)
        assert j1939.destination(frame_id) == (fields.pdu_specific if pdu1 else None)
        assert j1939.is_pdu1(j1939.pgn(frame_id)) is pdu1
        # and back: the ID from its priority, PGN, source and destination
        rebuilt = j1939.frame_id(
            j1939.priority(frame_id),
            j1939.pgn(frame_id),
            j1939.source_address(frame_id),
            j1939.destination(frame_id),
        )
        assert rebuilt == frame_id, f"{frame_id:08X}"


@pytest.mark.parametrize("name", sorted(CONTRACT.messages))
def test_message_specs_equal_cantools(name: str) -> None:
    spec = CONTRACT.message(name)
    frame_id = spec.message.frame_id
    fields = reference.frame_id_unpack(frame_id)
    assert spec.priority == fields.priority
    assert spec.pgn == reference.pgn_from_frame_id(frame_id)
    assert spec.default_source == fields.source_address
    pdu1 = reference.is_pdu_format_1(fields.pdu_format)
    assert spec.destination == (fields.pdu_specific if pdu1 else None)
    for source in SOURCES:
        sent = spec.frame_id(source)
        assert sent == reference.frame_id_pack(*fields[:5], source)
        assert CONTRACT.lookup(sent) is spec  # found by PGN, whatever the sender
    if pdu1:  # another destination is another message (or none)
        other = (frame_id & ~0xFF00) | (((fields.pdu_specific + 1) & 0xFF) << 8)
        assert CONTRACT.lookup(other) is not spec


@pytest.mark.parametrize(
    ("priority", "pgn", "source", "destination"),
    [
        (8, 0xFF10, 0x03, None),  # priority 0..7
        (3, 0xFF10, 0x100, None),  # source address 0..255
        (3, 0x40000, 0x03, None),  # PGN 18 bits
    ],
)
def test_fields_out_of_range_are_refused_as_by_cantools(
    priority: int, pgn: int, source: int, destination: int | None
) -> None:
    with pytest.raises(ValueError, match="out of range"):
        j1939.frame_id(priority, pgn, source, destination)
    with pytest.raises(reference.Error):
        reference.frame_id_pack(priority, *reference.pgn_unpack(pgn), source)


@pytest.mark.parametrize(
    ("pgn", "destination"),
    [
        (0xFF10, 0x00),  # PDU2: no destination
        (0x0000, None),  # PDU1 (TSC1): a destination is needed
        (0x0000, 0x100),
        (0x0012, 0x00),  # a PDU1 PGN has PS 0 (cantools.j1939.pgn_pack refuses it too)
    ],
)
def test_destination_only_and_always_for_pdu1(pgn: int, destination: int | None) -> None:
    with pytest.raises(ValueError, match="PDU"):
        j1939.frame_id(3, pgn, 0x03, destination)
    if pgn & 0xFF and pgn >> 8 < 240:
        with pytest.raises(reference.Error):
            reference.pgn_pack(0, 0, pgn >> 8, pgn & 0xFF)
