"""J1939 conventions the nodes share beyond the DBC's scalings.

29-bit identifiers (:func:`frame_id`, and its fields: :func:`priority`,
:func:`pgn`, :func:`destination`, :func:`source_address`): the one place their
bit layout is written.

Engine torques travel as percent of the engine reference torque (SPN 544, the
DBC's ``EngReferenceTorque`` node attribute) in two signals: a 1 % part with
offset -125 % (SPN 518 in TSC1, SPN 513 in EEC1) and a 0.125 % part of 0 to
0.875 % that is always added (SPN 4191, SPN 4154).
"""

from __future__ import annotations


def percent_torque_nm(whole_pct: float, fraction_pct: float, reference_nm: float) -> float:
    """Torque, Nm, from its 1 % part and its 0.125 % part."""
    return (whole_pct + fraction_pct) * reference_nm / 100.0


def split_percent_torque(torque_nm: float, reference_nm: float) -> tuple[float, float]:
    """Torque as (1 % part, 0.125 % part): rounded to 0.125 %, the fraction 0..0.875 %
    (for a negative torque the whole part is floored: -0.4 % -> (-1, 0.625))."""
    eighths = round(torque_nm / reference_nm * 100.0 * 8.0)
    whole, frac = divmod(eighths, 8)
    return float(whole), frac / 8.0


# --------------------------------------------------------------------- 29-bit identifiers
#
# A J1939 identifier: priority (3 bits), extended data page and data page (1 bit
# each), PDU format (PF, 8), PDU specific (PS, 8), source address (8). With PF
# below 240 (PDU1) PS is the destination address and the PGN has PS = 0; from 240
# up (PDU2) PS is the group extension, part of the PGN. The PGN's 18 bits are
# EDP, DP, PF and PS.
#
# Written as arithmetic, not with cantools.j1939: cantools' frame_id_unpack and
# pgn_from_frame_id pack and unpack with bitstruct, 15-27 us a call here against
# well under 0.1 us, and the receive path of every frame asks for a source
# address or a PGN. tests/unit/dbc/test_j1939.py checks each function against
# cantools.j1939 for the IDs of every DBC message.

PDU2_MIN_FORMAT = 240  # PDU format from which PS is a group extension, not a destination
#: the PGN's bits in a frame ID shifted right by 8 (EDP, DP, PF, PS)
_PGN_BITS = 0x3FFFF
_PDU1_PGN_BITS = 0x3FF00  # a PDU1 PGN: PS is 0


def source_address(frame_id: int) -> int:
    """Source address of a 29-bit identifier (its low byte)."""
    return frame_id & 0xFF


def priority(frame_id: int) -> int:
    """Priority of a 29-bit identifier, 0 (highest) to 7."""
    return (frame_id >> 26) & 0x7


def pdu_format(frame_id: int) -> int:
    """PDU format (PF) of a 29-bit identifier."""
    return (frame_id >> 16) & 0xFF


def is_pdu1(pgn: int) -> bool:
    """True for a PDU1 PGN (PF below 240): sent to one destination address."""
    return (pgn >> 8) & 0xFF < PDU2_MIN_FORMAT


def pgn(frame_id: int) -> int:
    """PGN of a 29-bit identifier; for PDU1 the destination (PS) is not part of it
    (as ``cantools.j1939.pgn_from_frame_id``)."""
    bits = (frame_id >> 8) & _PGN_BITS
    return bits if (bits >> 8) & 0xFF >= PDU2_MIN_FORMAT else bits & _PDU1_PGN_BITS


def destination(frame_id: int) -> int | None:
    """Destination address of a PDU1 identifier (its PS byte); ``None`` for PDU2,
    a broadcast whose PS byte belongs to the PGN."""
    if pdu_format(frame_id) >= PDU2_MIN_FORMAT:
        return None
    return (frame_id >> 8) & 0xFF


def frame_id(priority: int, pgn: int, source_address: int, destination: int | None = None) -> int:
    """The 29-bit identifier of PGN ``pgn`` sent by ``source_address`` at ``priority``,
    to ``destination`` for a PDU1 PGN.

    :raises ValueError: a field out of its range, a PDU1 PGN without a
        destination (or with PS bits set), a PDU2 PGN with one.
    """
    if not 0 <= priority <= 7 or not 0 <= source_address <= 0xFF or not 0 <= pgn <= _PGN_BITS:
        raise ValueError(
            f"J1939 identifier out of range: priority {priority}, PGN {pgn:#x}, "
            f"source address {source_address:#x}"
        )
    if is_pdu1(pgn):
        if destination is None or not 0 <= destination <= 0xFF or pgn & 0xFF:
            raise ValueError(f"PDU1 PGN {pgn:#x} needs PS 0 and a destination 0..255")
        pgn |= destination
    elif destination is not None:
        raise ValueError(f"PDU2 PGN {pgn:#x} has no destination address")
    return (priority << 26) | (pgn << 8) | source_address
