"""dbc/hev_amt.dbc in the tools of other CAN engineers: canmatrix (and so asammdf,
which loads DBCs with it) reads it without a warning, cantools in strict mode; signal
names fit Vector's 32 characters, the longer J1939 names travel as
``SystemSignalLongSymbol``; every signal has a ``GenSigStartValue`` a receiver accepts."""

from __future__ import annotations

import logging
import re

import cantools
import pytest
from cantools.database.can import Database

from dbc.database import DBC_PATH

DBC_TEXT = DBC_PATH.read_text()

#: DBC (short) name -> the J1939 long name every tool shows
LONG_NAMES = {
    "SrcAddrssOfCtrllngDvcFrTrnsCtrl": "SrcAddrssOfCtrllngDvcForTransCtrl",
    "TransTrqConvLockupDisableReq": "TransTorqueConverterLockupDisableReq",
    "TransReverseGearShiftInhibitReq": "TransReverseGearShiftInhibitRequest",
}


@pytest.fixture(scope="module")
def db() -> Database:
    loaded = cantools.database.load_file(DBC_PATH, strict=True)
    assert isinstance(loaded, Database)
    return loaded


def test_canmatrix_loads_without_warnings(caplog: pytest.LogCaptureFixture) -> None:
    canmatrix_formats = pytest.importorskip("canmatrix.formats")
    with caplog.at_level(logging.WARNING):
        matrices = canmatrix_formats.loadp(str(DBC_PATH))
    assert [r.getMessage() for r in caplog.records if r.levelno >= logging.WARNING] == []
    (matrix,) = matrices.values()
    assert len(matrix.frames) == 21
    tc1 = matrix.frame_by_name("TC1")
    assert tc1.signal_by_name("TransReverseGearShiftInhibitRequest") is not None


def test_cantools_strict_load(db: Database) -> None:
    assert len(db.messages) == 21


def test_dbc_signal_names_fit_32_characters() -> None:
    names = re.findall(r"^ SG_ (\w+) ", DBC_TEXT, flags=re.MULTILINE)
    assert len(names) > 100
    assert [n for n in names if len(n) > 32] == []
    assert set(LONG_NAMES) <= set(names)


def test_long_symbols_are_defined_and_used(db: Database) -> None:
    assert 'BA_DEF_ SG_  "SystemSignalLongSymbol" STRING ;' in DBC_TEXT
    long_symbols = dict(
        re.findall(r'^BA_ "SystemSignalLongSymbol" SG_ \d+ (\w+) "(\w+)";', DBC_TEXT, re.MULTILINE)
    )
    assert long_symbols == LONG_NAMES
    names = {s.name for m in db.messages for s in m.signals}
    assert set(LONG_NAMES.values()) <= names  # the tools show the long name
    assert not set(LONG_NAMES) & names


def test_every_signal_has_a_start_value_within_its_range(db: Database) -> None:
    """A node built from the DBC (CANoe, a restbus) starts from values our receivers
    accept: inside the DBC range, never raw 0 where that is out of range or unsafe."""
    explicit = re.findall(r'^BA_ "GenSigStartValue" SG_ (\d+) (\w+) (-?\d+);', DBC_TEXT, re.M)
    assert len(explicit) == sum(len(m.signals) for m in db.messages)
    for message in db.messages:
        for signal in message.signals:
            assert signal.raw_initial is not None, (message.name, signal.name)
            raw = int(signal.raw_initial)
            assert signal.minimum is not None and signal.maximum is not None
            low = round((signal.minimum - signal.offset) / signal.scale)
            high = round((signal.maximum - signal.offset) / signal.scale)
            assert low <= raw <= high, (message.name, signal.name, raw, low, high)
            if signal.choices:
                assert raw in signal.choices, (message.name, signal.name, raw)


def _start(db: Database, message: str, signal: str) -> int:
    return int(db.get_message_by_name(message).get_signal_by_name(signal).raw_initial or 0)


@pytest.mark.parametrize(
    ("message", "signal", "raw"),
    [
        ("TC1", "TransRequestedGear", 125),  # 0 = neutral: no request while Stop, not -125
        ("TC1", "TransGearShiftInhibitRequest", 3),  # DontCare: take no action
        ("TC1", "DisengageDrivelineRequest", 3),
        ("BENCH_CTRL", "BenchRunState", 0),  # Stop
        ("TSC1", "EngOverrideCtrlMode", 0),  # NoOverride
        ("TSC1", "EngRqedTorque_TorqueLimit", 125),  # 0 %
        ("EEC1", "EngTorqueMode", 15),  # not available
        ("ETC1", "TransShiftInProcess", 3),  # not available
        ("ETC1", "SrcAddrssOfCtrllngDvcForTransCtrl", 255),  # not available
        ("ETC2", "TransCurrentGear", 125),  # neutral (all ones is outside the range)
        ("MG1_CMD", "Mg1SpeedReq", 16000),  # 0 rpm
        ("MG1_CMD", "Mg1Mode", 0),  # Off
        ("SAC_CMD", "SacEnable", 0),  # Disabled
        ("CLU_CMD", "CluMode", 0),  # Open
        ("LMC_CMD", "LmcMode", 0),  # Off
        ("LMC_CMD", "VehicleMass", 25000),  # never a massless vehicle
    ],
)
def test_safe_start_values(db: Database, message: str, signal: str, raw: int) -> None:
    assert _start(db, message, signal) == raw


def test_start_values_pack(db: Database) -> None:
    """A frame of start values is a frame cantools encodes within range (strict)."""
    for message in db.messages:
        values = {s.name: s.initial for s in message.signals}
        assert len(message.encode(values, strict=True)) == message.length
