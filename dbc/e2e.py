"""End-to-end protection: rolling counters and checksums of the bus contract.

Two profiles, chosen per message by the DBC attribute ``E2EProfile``:

``J1939_TSC1``
    The J1939-71 TSC1 scheme: 4-bit message counter (SPN 4206, byte 8 bits
    1-4) and 4-bit checksum (SPN 4207, byte 8 bits 5-8) computed over data
    bytes 1-7, the counter and the four bytes of the 29-bit identifier:
    ``s = sum(bytes 1..7) + counter + sum(id bytes)``,
    ``checksum = ((s >> 4) + s) & 0x0F``.

``CRC8_SAE_J1850``
    4-bit counter and CRC-8 SAE J1850 (polynomial 0x1D, initial value 0xFF,
    final XOR 0xFF; check value 0x4B for ``b"123456789"``) over a data ID (the
    PGN, three bytes little-endian) followed by every payload byte except the
    CRC byte, in the manner of AUTOSAR E2E profile 1. The data ID makes a frame
    copied onto another PGN fail its check.

Pure functions on bytes; the :mod:`dbc.codec` packer and parser apply them.
"""

from __future__ import annotations

CRC8_POLY = 0x1D  # SAE J1850
CRC8_INIT = 0xFF
CRC8_XOR_OUT = 0xFF
COUNTER_MODULO = 16  # 4-bit rolling counter


def _make_crc8_table(poly: int) -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_CRC8_TABLE = _make_crc8_table(CRC8_POLY)
#: the CRC-8 table, for callers that inline :func:`message_crc` on a hot path
CRC8_TABLE = _CRC8_TABLE


def crc8_sae_j1850(data: bytes | bytearray, init: int = CRC8_INIT) -> int:
    """CRC-8 SAE J1850 of ``data`` (poly 0x1D, init 0xFF, xor-out 0xFF).

    >>> hex(crc8_sae_j1850(b"123456789"))
    '0x4b'
    """
    crc = init
    table = _CRC8_TABLE
    for byte in data:
        crc = table[crc ^ byte]
    return crc ^ CRC8_XOR_OUT


def data_id_bytes(pgn: int) -> bytes:
    """The data ID prefixed to the CRC input: the PGN, 3 bytes little-endian."""
    return pgn.to_bytes(3, "little")


def crc_state(data: bytes | bytearray, state: int = CRC8_INIT) -> int:
    """The running CRC register after ``data`` (no final XOR): lets a constant
    prefix such as the data ID be computed once."""
    table = _CRC8_TABLE
    for byte in data:
        state = table[state ^ byte]
    return state


def message_crc(
    data_id: bytes, payload: bytes | bytearray, crc_byte: int, data_id_state: int | None = None
) -> int:
    """CRC of the data ID and ``payload`` with the CRC byte at ``crc_byte`` left out.

    :param data_id_state: ``crc_state(data_id)`` if the caller has it already.
    """
    crc = crc_state(data_id) if data_id_state is None else data_id_state
    table = _CRC8_TABLE
    for byte in payload[:crc_byte]:
        crc = table[crc ^ byte]
    for byte in payload[crc_byte + 1 :]:
        crc = table[crc ^ byte]
    return crc ^ CRC8_XOR_OUT


def j1939_tsc1_checksum(arbitration_id: int, payload: bytes | bytearray) -> int:
    """J1939-71 TSC1 message checksum (SPN 4207) of an 8-byte frame.

    The counter is the low nibble of byte 8; the checksum nibble itself is
    not part of the sum.
    """
    if len(payload) != 8:
        raise ValueError("the TSC1 checksum is defined on 8-byte frames")
    total = sum(payload[:7]) + (payload[7] & 0x0F)
    total += sum(arbitration_id.to_bytes(4, "little"))
    return ((total >> 4) + total) & 0x0F


def counter_step(previous: int, current: int) -> int:
    """Forward distance from ``previous`` to ``current`` on the 4-bit counter:
    1 for the next frame, 0 for a repeat, 2..15 when frames were skipped."""
    return (current - previous) % COUNTER_MODULO
