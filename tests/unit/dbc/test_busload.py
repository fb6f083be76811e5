"""Worst-case and measured bus load (dbc/busload.py)."""

from __future__ import annotations

from pathlib import Path

import can
import cantools
import pytest
from cantools.database.can import Database

from dbc.busload import (
    format_table,
    frame_bits_worst_case,
    measured_load,
    measured_load_from_log,
    worst_case_load,
)

DBC_FILE = Path(__file__).parents[3] / "dbc" / "hev_amt.dbc"


@pytest.fixture(scope="module")
def db() -> Database:
    loaded = cantools.database.load_file(DBC_FILE, strict=True)
    assert isinstance(loaded, Database)
    return loaded


# Davis et al. 2007: g + 8n + 13 + floor((g + 8n - 1) / 4), g = 34 (11-bit) or 54 (29-bit)
@pytest.mark.parametrize(("dlc", "extended", "bits"), [
    (0, True, 80),  # 54 + 0 + 13 + floor(53 / 4) = 67 + 13
    (8, True, 160),  # 54 + 64 + 13 + floor(117 / 4) = 131 + 29
    (0, False, 55),  # 34 + 0 + 13 + floor(33 / 4) = 47 + 8
    (8, False, 135),  # 34 + 64 + 13 + floor(97 / 4) = 111 + 24
    (1, False, 65),  # 34 + 8 + 13 + floor(41 / 4) = 55 + 10
    (4, True, 120),  # 54 + 32 + 13 + floor(85 / 4) = 99 + 21
    (5, True, 130),  # 54 + 40 + 13 + floor(93 / 4) = 107 + 23
    (6, True, 140),  # 54 + 48 + 13 + floor(101 / 4) = 115 + 25
])
def test_frame_bits_worst_case(dlc: int, extended: bool, bits: int) -> None:
    assert frame_bits_worst_case(dlc, extended) == bits


def test_frame_bits_default_is_extended() -> None:
    assert frame_bits_worst_case(8) == 160


@pytest.mark.parametrize("dlc", [-1, 9, 64])
def test_frame_bits_rejects_non_classic_lengths(dlc: int) -> None:
    with pytest.raises(ValueError, match=r"0\.\.8"):
        frame_bits_worst_case(dlc)


# ---------------------------------------------------------------------------
# worst case from the DBC


def test_control_load_of_the_contract_is_under_60_percent(db: Database) -> None:
    load = worst_case_load(db)
    assert load.total < 0.60
    assert load.bitrate == 1_000_000
    assert sorted(load.excluded) == ["DAQ", "SIM_ACK", "SIM_SYNC"]
    assert {r.name for r in load.rows} == {m.name for m in db.messages} - set(load.excluded)
    assert load.total == pytest.approx(sum(r.fraction for r in load.rows))


def test_rows_follow_cycle_and_dlc(db: Database) -> None:
    rows = {r.name: r for r in worst_case_load(db).rows}
    # EMT_SENS1: 8 bytes every 1 ms -> 160 bits per 1000 bit times
    assert (rows["EMT_SENS1"].cycle_ms, rows["EMT_SENS1"].dlc, rows["EMT_SENS1"].bits) == (1, 8,
                                                                                        160)
    assert rows["EMT_SENS1"].fraction == pytest.approx(0.16)
    # SAC_CMD: 4 bytes every 1 ms -> 120 bits
    assert rows["SAC_CMD"].fraction == pytest.approx(0.12)
    # ETC2: 8 bytes every 100 ms
    assert rows["ETC2"].fraction == pytest.approx(160 / 100_000)
    assert rows["TSC1"].frame_id == 0x0C000003


def test_everything_adds_the_daq_and_lockstep_traffic(db: Database) -> None:
    control = worst_case_load(db).total
    everything = worst_case_load(db, exclude=())
    # DAQ, SIM_SYNC and SIM_ACK 8 bytes each, each every 1 ms
    assert everything.total == pytest.approx(control + (160 + 160 + 160) / 1000)
    assert everything.total < 1.0
    assert everything.excluded == ()


def test_load_scales_with_bitrate(db: Database) -> None:
    assert worst_case_load(db, bitrate=500_000).total == pytest.approx(
        2 * worst_case_load(db).total)


def test_unknown_excluded_name_is_an_error(db: Database) -> None:
    with pytest.raises(ValueError, match="NOPE"):
        worst_case_load(db, exclude=("DAQ", "NOPE"))


def test_bad_bitrate_is_an_error(db: Database) -> None:
    with pytest.raises(ValueError):
        worst_case_load(db, bitrate=0)


_NO_CYCLE_DBC = """VERSION ""

NS_ :

BS_:

BU_: A

BO_ 2566914048 PERIODIC: 8 A
 SG_ X : 0|8@1+ (1,0) [0|255] "" Vector__XXX

BO_ 2566914304 EVENT: 2 A
 SG_ Y : 0|8@1+ (1,0) [0|255] "" Vector__XXX

BA_DEF_ BO_ "GenMsgCycleTime" INT 0 65535;
BA_DEF_DEF_ "GenMsgCycleTime" 0;
BA_ "GenMsgCycleTime" BO_ 2566914048 20;
"""


def test_message_without_cycle_time_is_unbounded() -> None:
    small = cantools.database.load_string(_NO_CYCLE_DBC, database_format="dbc")
    assert isinstance(small, Database)
    with pytest.raises(ValueError, match="EVENT"):
        worst_case_load(small)
    only_periodic = worst_case_load(small, exclude=("EVENT",))
    assert only_periodic.total == pytest.approx(160 / 20_000)


# ---------------------------------------------------------------------------
# measured load


def test_measured_steady_stream() -> None:
    frames = [(k / 1000, 0x18FF8096, 8) for k in range(1000)]
    load = measured_load(frames)
    assert load.frames == 1000
    assert load.total_bits == 1000 * 160
    assert load.duration_s == pytest.approx(1.0)
    assert load.mean == pytest.approx(1000 * 160 / 1e6)
    assert load.peak == pytest.approx(load.mean)
    assert dict(load.frame_counts) == {0x18FF8096: 1000}


def test_measured_standard_frames() -> None:
    frames = [(k / 1000, 0x123, 8) for k in range(1000)]
    assert measured_load(frames, extended=False).mean == pytest.approx(1000 * 135 / 1e6)


def test_measured_burst_peak() -> None:
    # one 80-bit frame at t = 0, then 20 frames of 160 bits inside the second window
    frames = [(0.0, 0x100, 0)] + [(0.0151 + k * 1e-4, 0x200 + k % 2, 8) for k in range(20)]
    load = measured_load(frames)
    assert load.peak == pytest.approx(20 * 160 / 10_000)  # 0.32
    assert load.peak_start_s == pytest.approx(0.010)
    assert load.duration_s == pytest.approx(0.020)
    assert load.mean == pytest.approx((80 + 20 * 160) / 20_000)  # 0.164
    assert dict(load.frame_counts) == {0x100: 1, 0x200: 10, 0x201: 10}


def test_measured_order_and_offset_do_not_matter() -> None:
    frames = [(1e4 + 0.0151 + k * 1e-4, 0x200, 8) for k in range(20)] + [(1e4, 0x100, 0)]
    load = measured_load(reversed(frames))
    assert load.peak == pytest.approx(0.32)
    assert load.mean == pytest.approx(0.164)
    assert load.peak_start_s == pytest.approx(1e4 + 0.010)


def test_frame_on_a_window_boundary_belongs_to_the_later_window() -> None:
    load = measured_load([(0.0, 1, 8), (0.01, 1, 8), (0.02, 1, 8), (0.03, 1, 8)])
    assert load.duration_s == pytest.approx(0.04)
    assert load.peak == pytest.approx(160 / 10_000)


def test_custom_window_and_bitrate() -> None:
    frames = [(k * 0.002, 7, 8) for k in range(50)]  # 160 bits every 2 ms
    load = measured_load(frames, bitrate=500_000, window_s=0.001)
    assert load.window_s == pytest.approx(0.001)
    assert load.peak == pytest.approx(160 / 500)  # one frame per 1 ms window
    assert load.mean == pytest.approx(50 * 160 / (0.099 * 500_000))


def test_measured_empty() -> None:
    load = measured_load([])
    assert (load.frames, load.total_bits, load.mean, load.peak) == (0, 0, 0.0, 0.0)
    assert dict(load.frame_counts) == {}


@pytest.mark.parametrize(("bitrate", "window_s"), [(0, 0.01), (-1, 0.01), (1_000_000, 0.0),
                                                   (1_000_000, 1e-7)])
def test_measured_bad_arguments(bitrate: int, window_s: float) -> None:
    with pytest.raises(ValueError):
        measured_load([(0.0, 1, 8)], bitrate=bitrate, window_s=window_s)


def test_measured_bad_dlc() -> None:
    with pytest.raises(ValueError):
        measured_load([(0.0, 1, 12)])


@pytest.mark.parametrize("suffix", [".blf", ".asc"])
def test_measured_from_log(tmp_path: Path, suffix: str) -> None:
    path = tmp_path / f"run{suffix}"
    with can.Logger(str(path)) as logger:
        for k in range(100):
            logger(can.Message(timestamp=100.0 + k / 1000, arbitration_id=0x08FF3192,
                               is_extended_id=True, data=bytes(8)))
        logger(can.Message(timestamp=100.05, arbitration_id=0x0CFF70F9, is_extended_id=True,
                           is_remote_frame=True, dlc=6))
        logger(can.Message(timestamp=100.06, arbitration_id=0x123, is_extended_id=False,
                           data=bytes(2)))
        logger(can.Message(timestamp=100.07, is_error_frame=True))
    load = measured_load_from_log(path)
    assert dict(load.frame_counts) == {0x123: 1, 0x08FF3192: 100, 0x0CFF70F9: 1}
    # 100 x 160 (extended, 8 bytes) + 80 (extended remote) + 75 (standard, 2 bytes)
    assert load.total_bits == 100 * 160 + 80 + 75
    assert load.duration_s == pytest.approx(0.1)
    assert load.mean == pytest.approx((100 * 160 + 80 + 75) / 100_000)


def test_measured_from_missing_log(tmp_path: Path) -> None:
    with pytest.raises(OSError):
        measured_load_from_log(tmp_path / "missing.blf")


# ---------------------------------------------------------------------------
# table


def test_table_lists_rows_and_total(db: Database) -> None:
    load = worst_case_load(db)
    text = format_table(load)
    lines = text.splitlines()
    for row in load.rows:
        assert any(line.startswith(row.name + " ") for line in lines), row.name
    (total,) = [line for line in lines if line.startswith("total")]
    assert total.split()[-1] == f"{100 * load.total:.2f}"
    assert "DAQ, SIM_SYNC, SIM_ACK" in text
    assert not text.endswith("\n")


def test_table_names_measured_ids_by_pgn(db: Database) -> None:
    # SIM_ACK sent by BENCH (SA 0xF9) instead of the DBC's TCU (0x03), and an unknown ID
    measured = measured_load([(0.0, 0x18FFF1F9, 6), (0.001, 0x18FFF103, 6), (0.002, 0x1FFFFF00, 1)])
    text = format_table(measured=measured, db=db)
    lines = text.splitlines()
    assert any(line.startswith("0x18fff1f9 SIM_ACK") for line in lines)
    assert any(line.startswith("0x18fff103 SIM_ACK") for line in lines)
    assert any(line.startswith("0x1fffff00 ?") for line in lines)
    assert "3 frames" in lines[0]


def test_table_needs_something() -> None:
    with pytest.raises(ValueError):
        format_table()
