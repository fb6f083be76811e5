"""docs/e2e.md's worked examples are the project's bytes: the document cannot drift
from the Packer, the DBC or dbc/e2e.py."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from dbc import database
from dbc.codec import Packer
from dbc.e2e import CRC8_TABLE, crc8_sae_j1850, data_id_bytes, j1939_tsc1_checksum

DOC = (Path(__file__).resolve().parents[3] / "docs" / "e2e.md").read_text()


def _hex(text: str) -> bytes:
    return bytes.fromhex(text.replace(" ", ""))


def _packed(node: str, name: str, signals: dict[str, float], counter: int) -> tuple[int, bytes]:
    packer = Packer(database.load(), node)
    for _ in range(counter + 1):  # the counter starts at 0
        msg = packer.pack(name, signals)
    return msg.arbitration_id, bytes(msg.data)


TC1_GEAR_5 = {  # what bench send and the bench send (bench/send.py, bench/node.py)
    "TransGearShiftInhibitRequest": 0,
    "TransTorqueConverterLockupDisableReq": 3,
    "DisengageDrivelineRequest": 0,
    "TransReverseGearShiftInhibitRequest": 3,
    "RequestedPercentClutchSlip": 0.0,
    "TransRequestedGear": 5,
}


def test_the_tc1_example_is_the_packers_frame() -> None:
    frame_id, data = _packed("BENCH", "TC1", TC1_GEAR_5, counter=3)
    line = re.search(r"^0x([0-9A-F]{8})  \[8\]  ((?:[0-9A-F]{2} ?){8})$", DOC, re.M)
    assert line is not None
    assert int(line.group(1), 16) == frame_id == 0x0C0103F9
    assert _hex(line.group(2)) == data
    assert f"`{frame_id:08X}#{data.hex().upper()}`" in DOC  # the candump form
    assert f"**`{data[:7].hex(' ').upper()}`**" in DOC  # bytes 0-6


def test_the_crc_steps_are_the_table_driven_crc() -> None:
    contract = database.load()
    _, data = _packed("BENCH", "TC1", TC1_GEAR_5, counter=3)
    rows = re.findall(
        r"^\| (\d+) \| ([0-9A-F]{2})[^|]*\| ([0-9A-F]{2}) \| ([0-9A-F]{2}) \| ([0-9A-F]{2}) \|$",
        DOC,
        re.M,
    )
    crc_input = data_id_bytes(contract.message("TC1").pgn) + data[:7]
    assert len(rows) == len(crc_input) == 10
    register = 0xFF
    for (_, byte, before, xored, after), expected in zip(rows, crc_input, strict=True):
        assert int(byte, 16) == expected
        assert int(before, 16) == register
        assert int(xored, 16) == register ^ expected
        register = CRC8_TABLE[register ^ expected]
        assert int(after, 16) == register
    assert register ^ 0xFF == data[7] == crc8_sae_j1850(crc_input)
    assert f"0x{register:02X} ^ 0xFF = **0x{data[7]:02X}**" in DOC
    assert f"`{crc_input.hex(' ').upper()}`" in DOC


def test_the_bench_ctrl_example_is_the_packers_frame() -> None:
    signals = {"BenchRunState": 1, "DriveModeReq": 1, "PedalPosition": 0.0,
               "DriverTorqueDemand": 800.0}
    frame_id, data = _packed("BENCH", "BENCH_CTRL", signals, counter=3)
    assert f"`0x{frame_id:08X}`" in DOC
    assert f"**`{data.hex(' ').upper()}`**" in DOC
    covered = data_id_bytes(database.load().message("BENCH_CTRL").pgn) + data[:-1]
    assert f"(CRC over `{covered.hex(' ').upper()}`)" in DOC


def test_the_tsc1_example_is_the_packers_frame() -> None:
    signals = {"EngOverrideCtrlMode": 2, "EngRqedSpeedCtrlConditions": 0,
               "OverrideCtrlModePriority": 0, "EngRqedSpeed_SpeedLimit": 0.0,
               "EngRqedTorque_TorqueLimit": 20.0, "TSC1TransRate": 7, "TSC1CtrlPurpose": 31,
               "EngRqedTorqueFrac": 0.0}
    frame_id, data = _packed("TCU", "TSC1", signals, counter=7)
    assert f"`0x{frame_id:08X}`, counter 7, bytes 0-6\n`{data[:7].hex(' ').upper()}`" in DOC
    assert f"byte 7 = **0x{data[7]:02X}**" in DOC
    assert data[7] >> 4 == j1939_tsc1_checksum(frame_id, data) == 0xC


@pytest.mark.parametrize(
    ("name", "attribute", "value"),
    [
        ("max_delta", "E2EMaxDeltaCounter", 3),
        ("invalid_after_errors", "E2EInvalidAfterErrors", 3),
        ("valid_after_frames", "E2EValidAfterFrames", 4),
    ],
)
def test_the_receiver_defaults_are_the_dbcs(name: str, attribute: str, value: int) -> None:
    contract = database.load()
    for message in ("TC1", "BENCH_CTRL"):
        assert getattr(contract.message(message).e2e_stream, name) == value
    assert re.search(rf"`{attribute}`[^*`]{{0,20}}default \*\*{value}\*\*", DOC), attribute


def test_the_documented_cycle_times_and_time_outs() -> None:
    contract = database.load()
    assert contract.message("TC1").cycle_ms == 50 and contract.message("BENCH_CTRL").cycle_ms == 100
    assert "TC1 150 ms, BENCH_CTRL 300 ms" in DOC
