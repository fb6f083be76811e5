"""E2E primitives against published check values and hand computations."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from dbc.e2e import counter_step, crc8_sae_j1850, j1939_tsc1_checksum, message_crc

# AUTOSAR SWS CRC Library, CRC8 (SAE J1850) check values: an independent oracle.
AUTOSAR_CRC8_VECTORS = [
    ("00000000", 0x59),
    ("F20183", 0x37),
    ("0FAA0055", 0x79),
    ("00FF5511", 0xB8),
    ("332255AABBCCDDEEFF", 0xCB),
    ("926B55", 0x8C),
    ("FFFFFFFF", 0x74),
]


@pytest.mark.parametrize(("data", "expected"), AUTOSAR_CRC8_VECTORS)
def test_crc8_sae_j1850_autosar_vectors(data: str, expected: int) -> None:
    assert crc8_sae_j1850(bytes.fromhex(data)) == expected


def test_crc8_check_value() -> None:
    assert crc8_sae_j1850(b"123456789") == 0x4B  # the catalogued "check" of CRC-8/SAE-J1850


@given(st.binary(min_size=1, max_size=8), st.data())
def test_crc_detects_every_single_bit_error(payload: bytes, data: st.DataObject) -> None:
    bit = data.draw(st.integers(0, 8 * len(payload) - 1))
    flipped = bytearray(payload)
    flipped[bit // 8] ^= 1 << (bit % 8)
    assert crc8_sae_j1850(flipped) != crc8_sae_j1850(payload)


def test_message_crc_skips_its_own_byte_and_covers_the_data_id() -> None:
    payload = bytearray.fromhex("1122334455667700")
    crc = message_crc(b"\x10\xff\x00", payload, crc_byte=7)
    assert crc == crc8_sae_j1850(bytes.fromhex("10FF00") + payload[:7])
    payload[7] = 0xAB  # the CRC byte's old content does not matter
    assert message_crc(b"\x10\xff\x00", payload, crc_byte=7) == crc
    assert message_crc(b"\x11\xff\x00", payload, crc_byte=7) != crc  # other PGN, other CRC


def test_j1939_tsc1_checksum_by_hand() -> None:
    # TSC1 from the TCU (ID 0x0C000003): torque byte 0x7D, counter 5 in byte 8.
    # sum = 0x7D + 5 + (0x03 + 0x00 + 0x00 + 0x0C) = 145 = 0x91
    # checksum = ((0x91 >> 4) + 0x91) & 0x0F = (9 + 145) & 15 = 10
    data = bytes.fromhex("0000007D00000005")
    assert j1939_tsc1_checksum(0x0C000003, data) == 10
    # the checksum nibble itself (high nibble of byte 8) is not summed
    assert j1939_tsc1_checksum(0x0C000003, bytes.fromhex("0000007D000000A5")) == 10


def test_j1939_checksum_needs_eight_bytes() -> None:
    with pytest.raises(ValueError, match="8-byte"):
        j1939_tsc1_checksum(0x0C000003, b"\x00" * 7)


@pytest.mark.parametrize(
    ("previous", "current", "step"),
    [(0, 1, 1), (14, 15, 1), (15, 0, 1), (3, 3, 0), (3, 5, 2), (15, 2, 3), (4, 3, 15)],
)
def test_counter_step_wraps_at_16(previous: int, current: int, step: int) -> None:
    assert counter_step(previous, current) == step
