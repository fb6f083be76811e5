"""The bus contract file dbc/hev_amt.dbc against the plan of docs/design.md section 3.

Every expected value here (IDs, cycle times, addresses, byte images) is written
down independently of the DBC, from J1939-71 and the project conventions, so
that a change of the file that breaks the contract fails a test.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path
from typing import Any

import cantools
import pytest
from cantools.database.can import Database, Message, Signal
from cantools.j1939 import frame_id_unpack, pgn_from_frame_id

DBC_FILE = Path(__file__).parents[3] / "dbc" / "hev_amt.dbc"


@pytest.fixture(scope="module")
def db() -> Database:
    loaded = cantools.database.load_file(DBC_FILE, strict=True)
    assert isinstance(loaded, Database)
    return loaded


# name: (PGN, priority, source address, destination or None, cycle ms, DLC,
#        E2E profile, senders)
MESSAGES: dict[str, tuple[int, int, int, int | None, int, int, str, tuple[str, ...]]] = {
    "TSC1": (0x0000, 3, 0x03, 0x00, 10, 8, "J1939_TSC1", ("TCU",)),
    "EEC1": (61444, 3, 0x00, None, 10, 8, "none", ("ENG",)),
    "MG1_CMD": (0xFF10, 3, 0x03, None, 5, 6, "CRC8_SAE_J1850", ("TCU",)),
    "MG1_STAT": (0xFF11, 4, 0x90, None, 5, 8, "CRC8_SAE_J1850", ("MG1",)),
    "CLU_CMD": (0xFF20, 3, 0x03, None, 5, 6, "CRC8_SAE_J1850", ("TCU",)),
    "CLU_STAT": (0xFF21, 4, 0x91, None, 5, 6, "CRC8_SAE_J1850", ("CLU",)),
    "SAC_CMD": (0xFF30, 2, 0x03, None, 1, 4, "CRC8_SAE_J1850", ("TCU",)),
    "EMT_SENS1": (0xFF31, 2, 0x92, None, 1, 8, "CRC8_SAE_J1850", ("EMT",)),
    "EMT_SENS2": (0xFF32, 3, 0x92, None, 5, 8, "CRC8_SAE_J1850", ("EMT",)),
    "ETC1": (61442, 3, 0x03, None, 10, 8, "none", ("TCU",)),
    "ETC2": (61445, 6, 0x03, None, 100, 8, "none", ("TCU",)),
    "TC1": (0x0100, 3, 0xF9, 0x03, 50, 8, "CRC8_SAE_J1850", ("BENCH",)),
    "TCU_STAT": (0xFF40, 5, 0x03, None, 10, 8, "CRC8_SAE_J1850", ("TCU",)),
    "TCU_VEH": (0xFF41, 6, 0x03, None, 100, 8, "CRC8_SAE_J1850", ("TCU",)),
    "LMC_CMD": (0xFF50, 3, 0xF9, None, 100, 8, "CRC8_SAE_J1850", ("BENCH",)),
    "LMC_STAT": (0xFF51, 4, 0x93, None, 10, 8, "CRC8_SAE_J1850", ("LMC",)),
    "BMS_STAT": (0xFF60, 6, 0x94, None, 100, 8, "CRC8_SAE_J1850", ("BMS",)),
    "BENCH_CTRL": (0xFF70, 3, 0xF9, None, 100, 6, "CRC8_SAE_J1850", ("BENCH",)),
    "DAQ": (0xFF80, 6, 0x96, None, 1, 8, "CRC8_SAE_J1850", ("PLANT",)),
    "SIM_SYNC": (0xFFF0, 6, 0x96, None, 1, 8, "none", ("PLANT",)),
    "SIM_ACK": (0xFFF1, 6, 0x03, None, 1, 8, "none", ("TCU", "BENCH")),
}

# The 29-bit IDs written out (priority << 26 | PGN << 8 | SA, DA in PS for PDU1).
FRAME_IDS = {
    "TSC1": 0x0C000003, "EEC1": 0x0CF00400, "MG1_CMD": 0x0CFF1003, "MG1_STAT": 0x10FF1190,
    "CLU_CMD": 0x0CFF2003, "CLU_STAT": 0x10FF2191, "SAC_CMD": 0x08FF3003,
    "EMT_SENS1": 0x08FF3192, "EMT_SENS2": 0x0CFF3292, "ETC1": 0x0CF00203,
    "ETC2": 0x18F00503, "TC1": 0x0C0103F9, "TCU_STAT": 0x14FF4003, "TCU_VEH": 0x18FF4103,
    "LMC_CMD": 0x0CFF50F9,
    "LMC_STAT": 0x10FF5193, "BMS_STAT": 0x18FF6094, "BENCH_CTRL": 0x0CFF70F9,
    "DAQ": 0x18FF8096, "SIM_SYNC": 0x18FFF096, "SIM_ACK": 0x18FFF103,
}

NODES = {
    "ENG": 0x00, "TCU": 0x03, "MG1": 0x90, "CLU": 0x91, "EMT": 0x92, "LMC": 0x93,
    "BMS": 0x94, "PLANT": 0x96, "BENCH": 0xF9,
}

# Commands: messages that make a node act. All carry a counter and a checksum.
COMMANDS = ("TSC1", "MG1_CMD", "CLU_CMD", "SAC_CMD", "TC1", "LMC_CMD", "BENCH_CTRL")
# Sent by TCU or BENCH without E2E: J1939-71 status broadcasts and the lockstep ACK.
UNPROTECTED_TCU_BENCH = {"ETC1", "ETC2", "SIM_ACK"}

TCU_CONSUMES = ("EEC1", "MG1_STAT", "CLU_STAT", "EMT_SENS1", "EMT_SENS2", "LMC_STAT",
                "BMS_STAT", "TC1", "BENCH_CTRL", "SIM_SYNC")
PLANT_CONSUMES = {
    "TSC1": ("ENG",), "MG1_CMD": ("MG1",), "CLU_CMD": ("CLU",), "SAC_CMD": ("EMT",),
    "LMC_CMD": ("LMC",), "BENCH_CTRL": ("ENG", "MG1", "CLU", "EMT", "LMC", "BMS"),
    "SIM_ACK": ("PLANT",),
}

E2E_SIGNALS = {"Counter", "Checksum", "CRC"}


def _attr(message: Message, name: str) -> Any:
    assert message.dbc is not None
    return message.dbc.attributes[name].value


def _enum_attr(db: Database, message: Message, name: str) -> str:
    """Value of an ENUM message attribute as its string (cantools keeps the index)."""
    assert db.dbc is not None
    choices = db.dbc.attribute_definitions[name].choices
    assert choices is not None
    return str(choices[int(_attr(message, name))])


def _decode(message: Message, data: bytes) -> dict[str, Any]:
    decoded = message.decode(data, decode_choices=False)
    assert isinstance(decoded, dict)
    return decoded


# ---------------------------------------------------------------------------
# the file


def test_strict_load_gives_exactly_the_planned_messages(db: Database) -> None:
    assert sorted(m.name for m in db.messages) == sorted(MESSAGES)
    assert sorted(n.name for n in db.nodes) == sorted(NODES)


def test_cantools_dump_exits_cleanly() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "cantools", "dump", str(DBC_FILE)],
        capture_output=True, text=True, timeout=120, check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    for name in MESSAGES:
        assert f"Name:           {name}\n" in proc.stdout


def test_database_attributes(db: Database) -> None:
    assert db.dbc is not None
    attrs = db.dbc.attributes
    assert attrs["ProtocolType"].value == "J1939"
    assert attrs["BusType"].value == "CAN"
    assert int(attrs["Baudrate"].value) == 1_000_000
    assert db.buses[0].baudrate == 1_000_000
    assert db.dbc.attribute_definitions["E2EProfile"].default_value == "none"
    assert db.dbc.attribute_definitions["VFrameFormat"].choices == [
        "StandardCAN", "ExtendedCAN", "reserved", "J1939PG"]


def test_file_has_no_trailing_junk() -> None:
    text = DBC_FILE.read_text(encoding="ascii")
    assert text.endswith(";\n")
    assert "\t\n" not in text and " \n" not in text and "\r" not in text


# ---------------------------------------------------------------------------
# nodes


@pytest.mark.parametrize(("node", "address"), sorted(NODES.items()))
def test_node_station_address(db: Database, node: str, address: int) -> None:
    (n,) = [x for x in db.nodes if x.name == node]
    assert int(n.dbc.attributes["NmStationAddress"].value) == address
    assert n.comment


def test_engine_reference_torque(db: Database) -> None:
    (eng,) = [x for x in db.nodes if x.name == "ENG"]
    assert float(eng.dbc.attributes["EngReferenceTorque"].value) == 2500.0
    others = [x for x in db.nodes if x.name != "ENG" and "EngReferenceTorque" in x.dbc.attributes]
    assert others == []


# ---------------------------------------------------------------------------
# identity, timing, protection


@pytest.mark.parametrize("name", sorted(MESSAGES))
def test_message_identity(db: Database, name: str) -> None:
    pgn, priority, sa, da, cycle, dlc, e2e, senders = MESSAGES[name]
    m = db.get_message_by_name(name)
    assert m.is_extended_frame
    assert m.protocol == "j1939"
    assert _enum_attr(db, m, "VFrameFormat") == "J1939PG"
    assert m.frame_id == FRAME_IDS[name]
    fid = frame_id_unpack(m.frame_id)
    assert fid.priority == priority
    assert fid.source_address == sa
    assert pgn_from_frame_id(m.frame_id) == pgn
    if da is None:
        assert fid.pdu_format >= 240  # PDU2 broadcast
    else:
        assert fid.pdu_format < 240 and fid.pdu_specific == da
    assert m.cycle_time == cycle
    assert int(_attr(m, "GenMsgCycleTime")) == cycle
    assert m.length == dlc
    assert tuple(m.senders) == senders
    assert _enum_attr(db, m, "E2EProfile") == e2e
    assert m.comment


def test_send_types(db: Database) -> None:
    types = {m.name: m.send_type for m in db.messages}
    assert types.pop("TCU_STAT") == "CyclicAndSpontaneous"
    assert types.pop("SIM_SYNC") == "CyclicIfActive"
    assert types.pop("SIM_ACK") == "CyclicIfActive"
    assert set(types.values()) == {"Cyclic"}


@pytest.mark.parametrize("name", sorted(MESSAGES))
def test_smallest_dlc(db: Database, name: str) -> None:
    """The last byte carries a signal bit: one byte less would not fit."""
    m = db.get_message_by_name(name)
    last_bit = max(s.start + s.length - 1 for s in m.signals)
    assert last_bit // 8 == m.length - 1


@pytest.mark.parametrize("name", sorted(MESSAGES))
def test_e2e_signals(db: Database, name: str) -> None:
    m = db.get_message_by_name(name)
    e2e = MESSAGES[name][6]
    present = {s.name for s in m.signals} & E2E_SIGNALS
    if e2e == "none":
        assert present == set()
        return
    counter = m.get_signal_by_name("Counter")
    assert (counter.length, counter.is_signed, counter.byte_order) == (4, False, "little_endian")
    assert (counter.scale, counter.offset) == (1, 0)
    if e2e == "J1939_TSC1":
        assert present == {"Counter", "Checksum"}
        checksum = m.get_signal_by_name("Checksum")
        assert (counter.start, checksum.start, checksum.length) == (56, 60, 4)
        assert checksum.byte_order == "little_endian" and not checksum.is_signed
    else:
        assert present == {"Counter", "CRC"}
        crc = m.get_signal_by_name("CRC")
        assert (crc.length, crc.is_signed, crc.byte_order) == (8, False, "little_endian")
        assert crc.start % 8 == 0
        # project convention: CRC in the last byte, Counter the nibble just below it
        assert crc.start == 8 * (m.length - 1)
        assert counter.start == crc.start - 4


@pytest.mark.parametrize("name", COMMANDS)
def test_commands_are_protected(db: Database, name: str) -> None:
    m = db.get_message_by_name(name)
    assert _enum_attr(db, m, "E2EProfile") != "none"


def test_every_tcu_and_bench_message_but_broadcasts_is_protected(db: Database) -> None:
    unprotected = {
        m.name for m in db.messages
        if {"TCU", "BENCH"} & set(m.senders) and _enum_attr(db, m, "E2EProfile") == "none"
    }
    assert unprotected == UNPROTECTED_TCU_BENCH


def test_tc1_e2e_in_spare_bytes_7_8(db: Database) -> None:
    m = db.get_message_by_name("TC1")
    assert m.get_signal_by_name("Counter").start // 8 == 6  # byte 7 (1-based)
    assert m.get_signal_by_name("CRC").start // 8 == 7  # byte 8
    # nothing of J1939-71 moved: the last standard signal ends in byte 3
    assert max(s.start + s.length for s in m.signals if s.name not in E2E_SIGNALS) == 24


# ---------------------------------------------------------------------------
# receivers


@pytest.mark.parametrize("name", TCU_CONSUMES)
def test_tcu_receives(db: Database, name: str) -> None:
    assert "TCU" in db.get_message_by_name(name).receivers


@pytest.mark.parametrize(("name", "nodes"), sorted(PLANT_CONSUMES.items()))
def test_plant_receives(db: Database, name: str, nodes: tuple[str, ...]) -> None:
    assert set(nodes) <= db.get_message_by_name(name).receivers


def test_bench_receives_all_it_does_not_send_alone(db: Database) -> None:
    missing = [m.name for m in db.messages
               if m.senders != ["BENCH"] and "BENCH" not in m.receivers]
    assert missing == []


def test_every_signal_of_a_message_has_the_same_receivers(db: Database) -> None:
    for m in db.messages:
        assert len({tuple(sorted(s.receivers)) for s in m.signals}) == 1, m.name
        assert not set(m.senders) & m.receivers - {"BENCH"}, m.name


# ---------------------------------------------------------------------------
# round trips: physical values -> bytes computed by hand (unused bits sent as 1,
# the J1939 "not available"), and back

ROUND_TRIPS: dict[str, tuple[dict[str, float], str]] = {
    # byte 0: mode 2 | priority 1 << 4 | unused bits 6-7; 1500 rpm = 12000 = 0x2EE0;
    # -20 % -> 105 = 0x69; byte 4: rate 4 | purpose 3 << 3; frac 0.375 -> 3; 5 | 0xA << 4
    "TSC1": ({"EngOverrideCtrlMode": 2, "EngRqedSpeedCtrlConditions": 0,
              "OverrideCtrlModePriority": 1, "EngRqedSpeed_SpeedLimit": 1500,
              "EngRqedTorque_TorqueLimit": -20, "TSC1TransRate": 4, "TSC1CtrlPurpose": 3,
              "EngRqedTorqueFrac": 0.375, "Counter": 5, "Checksum": 0xA},
             "D2E02E691CF3FFA5"),
    # mode 6 | hi-res 0.625 (5) << 4; 40 % -> 0xA5; -10 % -> 0x73; 1500 rpm at bytes 4-5;
    # SA 0x03; starter mode 3 + unused nibble; 35 % -> 0xA0
    "EEC1": ({"EngTorqueMode": 6, "ActlEngPrcntTorqueHighRes": 0.625,
              "DriversDemandEngPercentTorque": 40, "ActualEngPercentTorque": -10,
              "EngSpeed": 1500, "SrcAddrssOfCtrllngDvcForEngCtrl": 3, "EngStarterMode": 3,
              "EngDemandPercentTorque": 35},
             "56A573E02E03F3A0"),
    # -1234.5 Nm -> -12345 = 0xCFC7; -1500 rpm -> 500 / 0.125 = 4000 = 0x0FA0; 1 | 0xE << 4
    "MG1_CMD": ({"Mg1TorqueReq": -1234.5, "Mg1SpeedReq": -1500, "Mg1Mode": 1, "Counter": 14,
                 "CRC": 0x3B},
                "C7CFA00FE13B"),
    # 4500.125 rpm -> 52001 = 0xCB21; -250.3 Nm -> -2503 = 0xF639; 650 V -> 325 (9 bit),
    # -100 A -> -50 (9 bit) = 0x1CE, state 2, counter 7: bits 32.. = 0xA97B9D45
    "MG1_STAT": ({"Mg1Speed": 4500.125, "Mg1TorqueActual": -250.3, "Mg1DcVoltage": 650,
                  "Mg1DcCurrent": -100, "Mg1State": 2, "Counter": 7, "CRC": 0xA9},
                 "21CB39F6459D7BA9"),
    # 2500.7 Nm -> 25007 = 0x61AF; 123456 N = 0x1E240 (18 bit) | mode 1 << 18 | 3 << 20
    "CLU_CMD": ({"CluCapacityReq": 2500.7, "CluForceReq": 123456, "CluMode": 1, "Counter": 3,
                 "CRC": 0x77},
                "AF6140E23577"),
    # 4999.9 Nm -> 49999 = 0xC34F; 150000 N = 0x249F0 | state 1 << 18 | 0xF << 20
    "CLU_STAT": ({"CluCapacityActual": 4999.9, "CluForceActual": 150000, "CluState": 1,
                  "Counter": 15, "CRC": 0x01},
                 "4FC3F049F601"),
    # -24 V -> -2400 = 0xF6A0; enable 1 | rail 2 << 1 | unused bit 3 | 0xC << 4 = 0xCD
    "SAC_CMD": ({"SacMotorVoltage": -24.0, "SacEnable": 1, "SacRailSelect": 2, "Counter": 12,
                 "CRC": 0xD4},
                "A0F6CDD4"),
    # -10.5 rad -> -10500 (17 bit) = 0x1D6FC; 523.6 rad/s -> 52360 (18 bit) = 0xCC88;
    # -12.34 A -> -1234 (15 bit) = 0x7B2E; spare bits 50-51; counter 2
    "EMT_SENS1": ({"SacMotorAngle": -10.5, "SacMotorSpeed": 523.6, "SacMotorCurrent": -12.34,
                   "Counter": 2, "CRC": 0x99},
                  "FCD6119971D92F99"),
    # 1234.5 rpm -> 3234.5 / 0.125 = 25876 = 0x6514; -50.25 rpm -> 15598 = 0x3CEE;
    # -8.125 mm -> -8125 = 0xE043; gear 5 | 0xA << 4
    "EMT_SENS2": ({"InputShaftSpeed": 1234.5, "OutputShaftSpeed": -50.25,
                   "SleevePosition": -8.125, "EngagedGear": 5, "Counter": 10, "CRC": 0x12},
                  "1465EE3C43E0A512"),
    # 0b11 01 11 01: unused, shift in process 1, lockup 3, driveline 1; 1000 rpm = 0x1F40;
    # 10 % -> 25; byte 5 not used here; 1400.5 rpm = 11204 = 0x2BC4; SA 0x03
    "ETC1": ({"TransDrivelineEngaged": 1, "TorqueConverterLockupEngaged": 3,
              "TransShiftInProcess": 1, "TransOutputShaftSpeed": 1000, "PercentClutchSlip": 10,
              "TransInputShaftSpeed": 1400.5, "SrcAddrssOfCtrllngDvcForTransCtrl": 3},
             "DD401F19FFC42B03"),
    # gear 5 -> 130; ratio 1.953 -> 1953 = 0x07A1; gear 4 -> 129; ranges "D " and "N "
    "ETC2": ({"TransSelectedGear": 5, "TransActualGearRatio": 1.953, "TransCurrentGear": 4,
              "TransRequestedRange": 0x2044, "TransCurrentRange": 0x204E},
             "82A1078144204E20"),
    # 0b11 00 11 00; slip 0; gear 5 -> 130; bytes 4-6 unused; 0xF | counter 9 << 4; CRC
    "TC1": ({"TransGearShiftInhibitRequest": 0, "TransTorqueConverterLockupDisableReq": 3,
             "DisengageDrivelineRequest": 0, "TransReverseGearShiftInhibitRequest": 3,
             "RequestedPercentClutchSlip": 0, "TransRequestedGear": 5, "Counter": 9,
             "CRC": 0x5C},
            "CC0082FFFFFF9F5C"),
    # 3 | 2 << 4 | 1 << 6; 513 = 0x0201; 5 | 4 << 4; faults bits 0, 1, 2, 6; reason 8;
    # address conflict 0 in bit 48, unused bits 49-51, counter 6
    "TCU_STAT": ({"TcuPhase": 3, "TcuStrategy": 2, "TcuDriveMode": 1, "TcuShiftNumber": 513,
                  "TcuTargetGear": 5, "TcuSourceGear": 4, "TcuFltFeedbackTimeout": 1,
                  "TcuFltBenchTimeout": 1, "TcuFltE2eError": 1, "TcuFltShiftAborted": 0,
                  "TcuFltAdmissionRefused": 0, "TcuFltForeignSource": 0,
                  "TcuFltDeadlineMiss": 1, "TcuFltSafeState": 0, "TcuFailReason": 8,
                  "TcuFltAddressConflict": 0, "Counter": 6, "CRC": 0xEE},
                 "6301024547086EEE"),
    # 9213 kg = 0x23FD; -2.5 deg -> -250 = 0xFF06; 120 kg -> 12 (12 bit) = 0x00C;
    # converged 1 in bit 44, unused bits 46-51; counter 3
    "TCU_VEH": ({"EstVehicleMass": 9213, "EstRoadGrade": -2.5, "EstMassStd": 120,
                 "EstState": 1, "Counter": 3, "CRC": 0x5A},
                "FD2306FF0CD03F5A"),
    # 25000 kg = 0x61A8; -5 deg -> -500 = 0xFE0C; -1000.5 Nm -> -10005 (18 bit) = 0x3D8EB
    # | mode 1 << 18 | 4 << 20
    "LMC_CMD": ({"VehicleMass": 25000, "RoadGrade": -5.0, "ExtraLoadTorque": -1000.5,
                 "LmcMode": 1, "Counter": 4, "CRC": 0x5A},
                "A8610CFEEBD8475A"),
    # -100 rpm -> 15200 = 0x3B60; -3928.4 Nm -> -39284 (20 bit) = 0xF668C;
    # -3.21 km/h -> -321 = 0xFEBF; counter 1
    "LMC_STAT": ({"LoadMotorSpeed": -100, "LoadTorque": -3928.4, "VehicleSpeed": -3.21,
                  "Counter": 1, "CRC": 0xC3},
                 "603B8C66FFEB1FC3"),
    # 55.5 % -> 555 (10 bit); 650.5 V -> 1301 (11 bit); -120.5 A -> -241 (11 bit) = 0x70F;
    # 150.5 kW -> 301; 300 kW -> 600; counter 0
    "BMS_STAT": ({"BatterySoc": 55.5, "BatteryVoltage": 650.5, "BatteryCurrent": -120.5,
                  "BatteryChargePowerLimit": 150.5, "BatteryDischargePowerLimit": 300,
                  "Counter": 0, "CRC": 0x0F},
                 "2B56F4E12D61090F"),
    # 1 | 1 << 2 | unused 4-7; 45.6 % -> 456 (10 bit); -1500.5 Nm -> -15005 (17 bit) =
    # 0x1C563; spare bit 35; counter 0xB
    "BENCH_CTRL": ({"BenchRunState": 1, "DriveModeReq": 1, "PedalPosition": 45.6,
                    "DriverTorqueDemand": -1500.5, "Counter": 11, "CRC": 0x42},
                   "F5C88D15BF42"),
    # -1.234 m/s^2 -> -1234 = 0xFB2E; -3000.5 rpm -> -24004 (17 bit) = 0x1A23C;
    # 2000.3 Nm -> 20003 = 0x4E23 (17 bit); address conflict 0 in bit 50, spare bit 51;
    # counter 8
    "DAQ": ({"VehicleAccel": -1.234, "ClutchSlipSpeed": -3000.5, "ClutchTorque": 2000.3,
             "PlantFltAddressConflict": 0, "Counter": 8, "CRC": 0x6D},
            "2EFB3CA2479C886D"),
    # 123456789 = 0x075BCD15; state 1 in bits 32-33, bits 34-39 unused; session 0xBEEF;
    # culprit 0xFF (none named)
    "SIM_SYNC": ({"SimTick": 123456789, "SimState": 1, "SimSession": 0xBEEF, "SimCulprit": 0xFF},
                 "15CD5B07FDEFBEFF"),
    # 3000000 = 0x002DC6C0; node 0xF9; kind 1 in bits 40-41, bits 42-47 unused; session 0x1234
    "SIM_ACK": ({"SimTick": 3_000_000, "SimNode": 0xF9, "SimAckKind": 1, "SimSession": 0x1234},
                "C0C62D00F9FD3412"),
}


def test_round_trip_table_covers_every_message_and_signal(db: Database) -> None:
    assert sorted(ROUND_TRIPS) == sorted(MESSAGES)
    for name, (values, _) in ROUND_TRIPS.items():
        assert set(values) == {s.name for s in db.get_message_by_name(name).signals}, name


@pytest.mark.parametrize("name", sorted(ROUND_TRIPS))
def test_round_trip(db: Database, name: str) -> None:
    values, image = ROUND_TRIPS[name]
    m = db.get_message_by_name(name)
    data = m.encode(values, padding=True)
    assert data.hex().upper() == image
    decoded = _decode(m, bytes.fromhex(image))
    for signal in m.signals:
        assert decoded[signal.name] == pytest.approx(values[signal.name],
                                                     abs=signal.scale / 2), signal.name


@pytest.mark.parametrize("name", sorted(ROUND_TRIPS))
def test_negative_values_where_signed(db: Database, name: str) -> None:
    """A round trip with a signed signal puts a negative value into at least one."""
    values, _ = ROUND_TRIPS[name]
    m = db.get_message_by_name(name)
    signed = [s.name for s in m.signals if s.is_signed]
    if signed:
        assert min(values[n] for n in signed) < 0, signed


def _extremes(signal: Signal) -> tuple[float, float]:
    assert signal.minimum is not None and signal.maximum is not None, signal.name
    return float(signal.minimum), float(signal.maximum)


@pytest.mark.parametrize("name", sorted(MESSAGES))
def test_min_and_max_are_encodable(db: Database, name: str) -> None:
    """Every signal has a range, and both ends survive encode and decode."""
    m = db.get_message_by_name(name)
    for pick in (0, 1):
        values = {s.name: _extremes(s)[pick] for s in m.signals}
        decoded = _decode(m, m.encode(values))
        for s in m.signals:
            assert decoded[s.name] == pytest.approx(values[s.name], abs=s.scale / 2), s.name
    for s in m.signals:
        lo, hi = _extremes(s)
        assert lo < hi, s.name


@pytest.mark.parametrize("name", sorted(MESSAGES))
def test_enum_signals_have_value_tables(db: Database, name: str) -> None:
    m = db.get_message_by_name(name)
    for s in m.signals:
        if s.choices:
            assert s.maximum is not None and max(s.choices) <= s.maximum, s.name
            assert s.minimum == min(s.choices) == 0, s.name


@pytest.mark.parametrize(("message", "signal", "choices"), [
    ("TSC1", "EngOverrideCtrlMode",
     {0: "NoOverride", 1: "SpeedControl", 2: "TorqueControl", 3: "SpeedTorqueLimitControl"}),
    ("MG1_CMD", "Mg1Mode", {0: "Off", 1: "Torque", 2: "Speed"}),
    ("CLU_CMD", "CluMode", {0: "Open", 1: "ForceControl", 2: "CapacityControl"}),
    ("CLU_STAT", "CluState", {0: "Open", 1: "Slipping", 2: "Locked"}),
    ("TCU_STAT", "TcuPhase", {0: "Idle", 1: "TorqueUnload", 2: "Pickup", 3: "SpeedSync",
                              4: "Engage", 5: "TorqueRecovery", 6: "SafeState"}),
    ("TCU_STAT", "TcuStrategy", {0: "None", 1: "Pid", 2: "Imsr"}),
    ("BENCH_CTRL", "BenchRunState", {0: "Stop", 1: "Run", 2: "End"}),
    ("BENCH_CTRL", "DriveModeReq", {0: "EV", 1: "Hybrid", 2: "Engine"}),
    ("SIM_SYNC", "SimState", {0: "Run", 1: "End", 2: "Abort"}),
    ("SIM_ACK", "SimAckKind", {0: "TickDone", 1: "Join"}),
])
def test_value_tables(db: Database, message: str, signal: str, choices: dict[int, str]) -> None:
    s = db.get_message_by_name(message).get_signal_by_name(signal)
    assert s.choices is not None
    assert {int(k): str(v) for k, v in s.choices.items()} == choices


# ---------------------------------------------------------------------------
# J1939-71 positions and scalings of the standard messages:
# (message, signal, start bit, length, scale, offset, SPN)

J1939_LAYOUT = [
    ("TSC1", "EngOverrideCtrlMode", 0, 2, 1, 0, 695),
    ("TSC1", "EngRqedSpeedCtrlConditions", 2, 2, 1, 0, 696),
    ("TSC1", "OverrideCtrlModePriority", 4, 2, 1, 0, 897),
    ("TSC1", "EngRqedSpeed_SpeedLimit", 8, 16, 0.125, 0, 898),
    ("TSC1", "EngRqedTorque_TorqueLimit", 24, 8, 1, -125, 518),
    ("TSC1", "TSC1TransRate", 32, 3, 1, 0, 3349),
    ("TSC1", "TSC1CtrlPurpose", 35, 5, 1, 0, 3350),
    ("TSC1", "EngRqedTorqueFrac", 40, 4, 0.125, 0, 4191),
    ("TSC1", "Counter", 56, 4, 1, 0, 4206),
    ("TSC1", "Checksum", 60, 4, 1, 0, 4207),
    ("EEC1", "EngTorqueMode", 0, 4, 1, 0, 899),
    ("EEC1", "ActlEngPrcntTorqueHighRes", 4, 4, 0.125, 0, 4154),
    ("EEC1", "DriversDemandEngPercentTorque", 8, 8, 1, -125, 512),
    ("EEC1", "ActualEngPercentTorque", 16, 8, 1, -125, 513),
    ("EEC1", "EngSpeed", 24, 16, 0.125, 0, 190),
    ("EEC1", "SrcAddrssOfCtrllngDvcForEngCtrl", 40, 8, 1, 0, 1483),
    ("EEC1", "EngStarterMode", 48, 4, 1, 0, 1675),
    ("EEC1", "EngDemandPercentTorque", 56, 8, 1, -125, 2432),
    ("ETC1", "TransDrivelineEngaged", 0, 2, 1, 0, 560),
    ("ETC1", "TorqueConverterLockupEngaged", 2, 2, 1, 0, 573),
    ("ETC1", "TransShiftInProcess", 4, 2, 1, 0, 574),
    ("ETC1", "TransOutputShaftSpeed", 8, 16, 0.125, 0, 191),
    ("ETC1", "PercentClutchSlip", 24, 8, 0.4, 0, 522),
    ("ETC1", "TransInputShaftSpeed", 40, 16, 0.125, 0, 161),
    ("ETC1", "SrcAddrssOfCtrllngDvcForTransCtrl", 56, 8, 1, 0, 1482),
    ("ETC2", "TransSelectedGear", 0, 8, 1, -125, 524),
    ("ETC2", "TransActualGearRatio", 8, 16, 0.001, 0, 526),
    ("ETC2", "TransCurrentGear", 24, 8, 1, -125, 523),
    ("ETC2", "TransRequestedRange", 32, 16, 1, 0, 162),
    ("ETC2", "TransCurrentRange", 48, 16, 1, 0, 163),
    ("TC1", "TransGearShiftInhibitRequest", 0, 2, 1, 0, 681),
    ("TC1", "TransTorqueConverterLockupDisableReq", 2, 2, 1, 0, 682),
    ("TC1", "DisengageDrivelineRequest", 4, 2, 1, 0, 683),
    ("TC1", "TransReverseGearShiftInhibitRequest", 6, 2, 1, 0, 4242),
    ("TC1", "RequestedPercentClutchSlip", 8, 8, 0.4, 0, 684),
    ("TC1", "TransRequestedGear", 16, 8, 1, -125, 525),
]


@pytest.mark.parametrize(("message", "signal", "start", "length", "scale", "offset", "spn"),
                         J1939_LAYOUT)
def test_j1939_layout(db: Database, message: str, signal: str, start: int, length: int,
                      scale: float, offset: float, spn: int) -> None:
    s = db.get_message_by_name(message).get_signal_by_name(signal)
    assert (s.start, s.length, s.byte_order, s.is_signed) == (start, length, "little_endian",
                                                              False)
    assert s.scale == pytest.approx(scale) and s.offset == offset
    assert s.comment is not None and f"SPN {spn} " in s.comment


def test_j1939_messages_have_no_other_signals(db: Database) -> None:
    for name in ("TSC1", "EEC1", "ETC1", "ETC2"):
        expected = {sig for msg, sig, *_ in J1939_LAYOUT if msg == name}
        assert {s.name for s in db.get_message_by_name(name).signals} == expected, name


def test_all_signals_little_endian(db: Database) -> None:
    big = [(m.name, s.name) for m in db.messages for s in m.signals
           if s.byte_order != "little_endian"]
    assert big == []


# ---------------------------------------------------------------------------
# resolutions and ranges fine and wide enough for the 1 ms control loops:
# (message, signal, unit, coarsest scale, must cover lo, must cover hi)

RESOLUTIONS = [
    ("EMT_SENS1", "SacMotorAngle", "rad", 0.001, -30, 30),
    # speed and current ranges: no-load speed 24 V / K_emf 0.04 Vs/rad = 600 rad/s;
    # stall current 30 V / R_m 0.33 ohm = 91 A (Table 2)
    ("EMT_SENS1", "SacMotorSpeed", "rad/s", 0.01, -600, 600),
    ("EMT_SENS1", "SacMotorCurrent", "A", 0.01, -91, 91),
    ("SAC_CMD", "SacMotorVoltage", "V", 0.01, -30, 30),
    ("EMT_SENS2", "SleevePosition", "mm", 0.001, -20, 20),
    ("EMT_SENS2", "InputShaftSpeed", "rpm", 0.125, -2000, 6000),
    ("EMT_SENS2", "OutputShaftSpeed", "rpm", 0.125, -2000, 6000),
    ("MG1_CMD", "Mg1TorqueReq", "Nm", 0.1, -3000, 3000),
    ("MG1_CMD", "Mg1SpeedReq", "rpm", 0.125, -2000, 6000),
    ("MG1_STAT", "Mg1TorqueActual", "Nm", 0.1, -3000, 3000),
    ("MG1_STAT", "Mg1Speed", "rpm", 0.125, -2000, 6000),
    ("CLU_CMD", "CluCapacityReq", "Nm", 0.1, 0, 5000),
    ("CLU_STAT", "CluCapacityActual", "Nm", 0.1, 0, 5000),
    ("CLU_CMD", "CluForceReq", "N", 1, 0, 150_000),
    ("CLU_STAT", "CluForceActual", "N", 1, 0, 150_000),
    ("DAQ", "ClutchTorque", "Nm", 0.1, -5000, 5000),
    ("DAQ", "VehicleAccel", "m/s^2", 0.001, -30, 30),
    # slip = engine - EM speed: EM at 6000 rpm with the engine stopped, up to engine
    # 2500 rpm against EM -2000 rpm
    ("DAQ", "ClutchSlipSpeed", "rpm", 0.125, -6000, 4500),
    # gearbox output torque: about 3000 Nm x first-gear ratio 7.5
    ("LMC_STAT", "LoadTorque", "Nm", 0.1, -22_500, 22_500),
    ("LMC_STAT", "LoadMotorSpeed", "rpm", 0.125, -2000, 6000),
    ("LMC_STAT", "VehicleSpeed", "km/h", 0.01, -50, 150),
    ("LMC_CMD", "ExtraLoadTorque", "Nm", 0.1, -10_000, 10_000),
    ("LMC_CMD", "VehicleMass", "kg", 1, 0, 60_000),
    ("TCU_VEH", "EstVehicleMass", "kg", 1, 0, 60_000),
    ("TCU_VEH", "EstRoadGrade", "deg", 0.01, -30, 30),
    ("LMC_CMD", "RoadGrade", "deg", 0.01, -30, 30),
    ("EEC1", "EngSpeed", "rpm", 0.125, 0, 3000),
    ("BMS_STAT", "BatterySoc", "%", 0.1, 0, 100),
    # Deviation from the brief's 0.1 V / 0.1 A / 0.1 kW: SOC, voltage, current and two
    # power limits have 52 bits beside the E2E fields; at 0.1 per bit the ranges would
    # be useless (e.g. 25.5 kW limits). 0.5 per bit keeps 1000 V, +-512 A, 511 kW.
    ("BMS_STAT", "BatteryVoltage", "V", 0.5, 0, 1000),
    ("BMS_STAT", "BatteryCurrent", "A", 0.5, -500, 500),
    ("BMS_STAT", "BatteryChargePowerLimit", "kW", 0.5, 0, 500),
    ("BMS_STAT", "BatteryDischargePowerLimit", "kW", 0.5, 0, 500),
    ("BENCH_CTRL", "DriverTorqueDemand", "Nm", 0.1, -5000, 5000),
    ("BENCH_CTRL", "PedalPosition", "%", 0.1, 0, 100),
]


@pytest.mark.parametrize(("message", "signal", "unit", "scale", "lo", "hi"), RESOLUTIONS)
def test_resolution_and_range(db: Database, message: str, signal: str, unit: str,
                              scale: float, lo: float, hi: float) -> None:
    s = db.get_message_by_name(message).get_signal_by_name(signal)
    assert s.unit == unit
    assert s.scale <= scale * (1 + 1e-9)
    smin, smax = _extremes(s)
    assert smin <= lo and smax >= hi
    # the raw field really holds the range (the DBC min/max are not wishful)
    raw_lo = -(1 << (s.length - 1)) if s.is_signed else 0
    raw_hi = (1 << (s.length - 1)) - 1 if s.is_signed else (1 << s.length) - 1
    assert raw_lo * s.scale + s.offset <= lo + 1e-9
    assert raw_hi * s.scale + s.offset >= hi - 1e-9


@pytest.mark.parametrize("name", sorted(MESSAGES))
def test_physical_signals_have_units_and_comments(db: Database, name: str) -> None:
    """A scaled signal has a unit (gear numbers and the gear ratio are pure numbers)
    and every signal but the E2E ones and 1-bit flags is commented."""
    dimensionless = {"TransSelectedGear", "TransCurrentGear", "TransRequestedGear",
                     "TransActualGearRatio"}
    m = db.get_message_by_name(name)
    for s in m.signals:
        if (s.scale != 1 or s.offset != 0) and s.name not in dimensionless:
            assert s.unit, s.name
        if s.name not in E2E_SIGNALS:
            assert s.comment, s.name
