"""Every enumeration on the bus, checked against the DBC's value tables on import.

The DBC's ``VAL_`` tables are the one source of the meaning of a raw value (a
mode, a state, a phase, a fail reason). The classes below give them typed names
for the code; :func:`bus_enum` compares each class with the table(s) it mirrors
when this module is imported, so a member whose value or name differs from the
DBC stops every node at start-up with a :class:`~dbc.errors.ContractError`
instead of sending the wrong command. Member names are the table's labels in
UPPER_SNAKE_CASE (``ForceControl`` -> ``FORCE_CONTROL``).

Classes are written out (not generated from the table) so that the type checker
and a reader see the members; the check makes them a copy that cannot drift.
Every node imports its enums from here: :data:`BUS_ENUMS` lists them all.
"""

from __future__ import annotations

import re
from collections.abc import Callable
from enum import IntEnum
from typing import TypeVar

from dbc import database
from dbc.errors import ContractError

E = TypeVar("E", bound=type[IntEnum])

#: Every bus enum with the (message, signal) value tables it mirrors.
BUS_ENUMS: dict[type[IntEnum], tuple[tuple[str, str], ...]] = {}


def label_to_member(label: str) -> str:
    """A DBC value label as an enum member name: ``SpeedSync`` -> ``SPEED_SYNC``,
    ``ABSControl`` -> ``ABS_CONTROL``, ``E2eError`` -> ``E2E_ERROR``."""
    spaced = re.sub(r"(?<=[a-z0-9])(?=[A-Z])|(?<=[A-Z])(?=[A-Z][a-z])", "_", label)
    return spaced.upper()


def value_table(contract: database.Contract, message: str, signal: str) -> dict[int, str]:
    """The ``VAL_`` table of ``message.signal`` as {raw value: member name}.

    :raises ContractError: if the signal has no value table.
    """
    spec = contract.message(message)
    try:
        choices = spec.message.get_signal_by_name(signal).choices
    except KeyError:
        raise ContractError(f"{message} has no signal {signal}") from None
    if not choices:
        raise ContractError(f"{message}.{signal} has no value table")
    return {int(value): label_to_member(str(label)) for value, label in choices.items()}


def check_enum(
    enum_cls: type[IntEnum], tables: tuple[tuple[str, str], ...], contract: database.Contract
) -> None:
    """Compare ``enum_cls`` with each value table; the first difference is raised.

    :raises ContractError: naming the class, the signal and the differing members.
    """
    members = {m.value: m.name for m in enum_cls}
    for message, signal in tables:
        table = value_table(contract, message, signal)
        if members != table:
            missing = sorted(f"{v}={n}" for v, n in table.items() if members.get(v) != n)
            extra = sorted(f"{v}={n}" for v, n in members.items() if table.get(v) != n)
            raise ContractError(
                f"{enum_cls.__name__} differs from the DBC's {message}.{signal}: "
                f"DBC has {', '.join(missing) or '-'}; code has {', '.join(extra) or '-'}"
            )


def bus_enum(*tables: tuple[str, str]) -> Callable[[E], E]:
    """Class decorator: ``enum_cls`` mirrors the value tables ``(message, signal)``;
    checked against the project's DBC now and registered in :data:`BUS_ENUMS`."""

    def register(enum_cls: E) -> E:
        check_enum(enum_cls, tables, database.load())
        BUS_ENUMS[enum_cls] = tables
        return enum_cls

    return register


# --------------------------------------------------------------------- engine (TSC1, EEC1)
@bus_enum(("TSC1", "EngOverrideCtrlMode"))
class EngineOverrideMode(IntEnum):
    """J1939-71 TSC1 Engine Override Control Mode (SPN 695)."""

    NO_OVERRIDE = 0
    SPEED_CONTROL = 1
    TORQUE_CONTROL = 2
    SPEED_TORQUE_LIMIT_CONTROL = 3


@bus_enum(("TSC1", "EngRqedSpeedCtrlConditions"))
class SpeedControlCondition(IntEnum):
    """J1939-71 TSC1 Engine Requested Speed Control Conditions (SPN 696)."""

    TRANSIENT_DRIVELINE_DISENGAGED = 0
    STABLE_DRIVELINE_DISENGAGED = 1
    STABLE_DRIVELINE_ENGAGED1 = 2
    STABLE_DRIVELINE_ENGAGED2 = 3


@bus_enum(("TSC1", "OverrideCtrlModePriority"))
class OverridePriority(IntEnum):
    """J1939-71 TSC1 Override Control Mode Priority (SPN 897)."""

    HIGHEST = 0
    HIGH = 1
    MEDIUM = 2
    LOW = 3


@bus_enum(("TSC1", "TSC1TransRate"))
class Tsc1TransmissionRate(IntEnum):
    """J1939-71 TSC1 Transmission Rate (SPN 3349): how often the requester sends TSC1."""

    RATE1000MS = 0
    RATE750MS = 1
    RATE500MS = 2
    RATE250MS = 3
    RATE100MS = 4
    RATE50MS = 5
    RATE20MS = 6
    STANDARD_RATE10MS = 7


@bus_enum(("TSC1", "TSC1CtrlPurpose"))
class Tsc1ControlPurpose(IntEnum):
    """J1939-71 TSC1 Control Purpose (SPN 3350)."""

    ACCEL_PEDAL_OPERATOR_SELECTION = 0
    CRUISE_CONTROL = 1
    PTO_GOVERNOR = 2
    ROAD_SPEED_GOVERNOR = 3
    ENGINE_PROTECTION = 4
    TEMPORARY_POWER_TRAIN_CONTROL = 31


@bus_enum(("EEC1", "EngTorqueMode"))
class EngineTorqueMode(IntEnum):
    """J1939-71 EEC1 Engine/Retarder Torque Mode (SPN 899): who sets the torque."""

    LOW_IDLE_GOVERNOR_NO_REQUEST = 0
    ACCEL_PEDAL_OPERATOR_SELECTION = 1
    CRUISE_CONTROL = 2
    PTO_GOVERNOR = 3
    ROAD_SPEED_GOVERNOR = 4
    ASR_CONTROL = 5
    TRANSMISSION_CONTROL = 6
    ABS_CONTROL = 7
    TORQUE_LIMITING = 8
    HIGH_SPEED_GOVERNOR = 9
    BRAKING_SYSTEM = 10
    REMOTE_ACCELERATOR = 11
    SERVICE_PROCEDURE = 12
    NOT_DEFINED = 13
    OTHER = 14
    NOT_AVAILABLE = 15


@bus_enum(("EEC1", "EngStarterMode"))
class EngineStarterMode(IntEnum):
    """J1939-71 EEC1 Engine Starter Mode (SPN 1675)."""

    START_NOT_REQUESTED = 0
    STARTER_ACTIVE_GEAR_NOT_ENGAGED = 1
    STARTER_ACTIVE_GEAR_ENGAGED = 2
    START_FINISHED = 3
    STARTER_INHIBITED_ENGINE_RUNNING = 4
    STARTER_INHIBITED_ENGINE_NOT_READY = 5
    STARTER_INHIBITED_DRIVELINE_ENGAGED = 6
    STARTER_INHIBITED_REASON_UNKNOWN = 12
    ERROR = 14
    NOT_AVAILABLE = 15


# --------------------------------------------------------------------- EM inverter (MG1_*)
@bus_enum(("MG1_CMD", "Mg1Mode"))
class EmMode(IntEnum):
    """MG1_CMD Mg1Mode: inverter off, torque control or speed control."""

    OFF = 0
    TORQUE = 1
    SPEED = 2


@bus_enum(("MG1_STAT", "Mg1State"))
class EmState(IntEnum):
    """MG1_STAT Mg1State."""

    OFF = 0
    READY = 1
    ACTIVE = 2
    FAULT = 3


# --------------------------------------------------------------------- clutch (CLU_*)
@bus_enum(("CLU_CMD", "CluMode"))
class ClutchMode(IntEnum):
    """CLU_CMD CluMode: open, normal-force request, or kinetic-capacity request."""

    OPEN = 0
    FORCE_CONTROL = 1
    CAPACITY_CONTROL = 2


@bus_enum(("CLU_STAT", "CluState"))
class ClutchState(IntEnum):
    """CLU_STAT CluState."""

    OPEN = 0
    SLIPPING = 1
    LOCKED = 2


# --------------------------------------------------------------------- AMT (SAC_CMD, EMT_SENS2)
@bus_enum(("SAC_CMD", "SacEnable"))
class ActuatorEnable(IntEnum):
    """SAC_CMD SacEnable: shift motor driver enabled."""

    DISABLED = 0
    ENABLED = 1


@bus_enum(("SAC_CMD", "SacRailSelect"))
class Rail(IntEnum):
    """SAC_CMD SacRailSelect: the shift rail the motor drives (two gears per rail)."""

    RAIL1_2 = 0
    RAIL3_4 = 1
    RAIL5_6 = 2
    RAIL7_8 = 3


@bus_enum(("EMT_SENS2", "EngagedGear"))
class EngagedGear(IntEnum):
    """EMT_SENS2 EngagedGear: the gear the sleeves hold, or why none."""

    NEUTRAL = 0
    GEAR1 = 1
    GEAR2 = 2
    GEAR3 = 3
    GEAR4 = 4
    GEAR5 = 5
    GEAR6 = 6
    GEAR7 = 7
    GEAR8 = 8
    IN_TRANSIT = 9
    BUTTING = 10


# --------------------------------------------------------------------- TCU (ETC1, TC1, TCU_STAT)
@bus_enum(
    ("ETC1", "TransDrivelineEngaged"),
    ("ETC1", "TorqueConverterLockupEngaged"),
)
class J1939Engaged(IntEnum):
    """J1939-71 two-bit engaged status (ETC1 SPN 560, SPN 573)."""

    DISENGAGED = 0
    ENGAGED = 1
    ERROR = 2
    NOT_AVAILABLE = 3


@bus_enum(("ETC1", "TransShiftInProcess"))
class ShiftInProcess(IntEnum):
    """J1939-71 ETC1 Transmission Shift In Process (SPN 574)."""

    NOT_IN_PROCESS = 0
    IN_PROCESS = 1
    ERROR = 2
    NOT_AVAILABLE = 3


@bus_enum(
    ("TC1", "TransGearShiftInhibitRequest"),
    ("TC1", "TransReverseGearShiftInhibitRequest"),
)
class InhibitRequest(IntEnum):
    """J1939-71 TC1 shift inhibit requests (SPN 681, SPN 4242)."""

    INHIBIT_DISABLED = 0
    INHIBIT_ENABLED = 1
    RESERVED = 2
    DONT_CARE = 3


@bus_enum(("TC1", "DisengageDrivelineRequest"))
class DisengageRequest(IntEnum):
    """J1939-71 TC1 Disengage Driveline Request (SPN 682)."""

    ALLOW_ENGAGEMENT = 0
    DISENGAGE = 1
    RESERVED = 2
    DONT_CARE = 3


@bus_enum(("TC1", "TransTorqueConverterLockupDisableReq"))
class LockupDisableRequest(IntEnum):
    """J1939-71 TC1 Torque Converter Lockup Disable Request (SPN 683)."""

    LOCKUP_ALLOWED = 0
    LOCKUP_DISABLED = 1
    RESERVED = 2
    DONT_CARE = 3


@bus_enum(("TCU_STAT", "TcuPhase"))
class Phase(IntEnum):
    """TCU_STAT TcuPhase: idle, the five shift phases of the paper's Table 1, safe state."""

    IDLE = 0
    TORQUE_UNLOAD = 1
    PICKUP = 2
    SPEED_SYNC = 3
    ENGAGE = 4
    TORQUE_RECOVERY = 5
    SAFE_STATE = 6


@bus_enum(("TCU_STAT", "TcuStrategy"))
class StrategyId(IntEnum):
    """TCU_STAT TcuStrategy: the shift-control strategy the TCU runs."""

    NONE = 0
    PID = 1
    IMSR = 2


@bus_enum(("TCU_STAT", "TcuDriveMode"), ("BENCH_CTRL", "DriveModeReq"))
class DriveMode(IntEnum):
    """TCU_STAT TcuDriveMode / BENCH_CTRL DriveModeReq."""

    EV = 0
    HYBRID = 1
    ENGINE = 2


@bus_enum(("TCU_STAT", "TcuTargetGear"), ("TCU_STAT", "TcuSourceGear"))
class Gear(IntEnum):
    """TCU_STAT TcuTargetGear / TcuSourceGear: neutral or one of the eight gears."""

    NEUTRAL = 0
    GEAR1 = 1
    GEAR2 = 2
    GEAR3 = 3
    GEAR4 = 4
    GEAR5 = 5
    GEAR6 = 6
    GEAR7 = 7
    GEAR8 = 8


@bus_enum(("TCU_STAT", "TcuFailReason"))
class FailReason(IntEnum):
    """TCU_STAT TcuFailReason: why a shift was refused or aborted."""

    NONE = 0
    INVALID_GEAR = 1
    SAME_GEAR = 2
    SHIFT_INHIBITED = 3
    SHIFT_IN_PROGRESS = 4
    OVERSPEED_RISK = 5
    UNDERSPEED_RISK = 6
    FEEDBACK_LOST = 7
    PHASE_TIMEOUT = 8
    ENGAGE_FAILED = 9
    NOT_RUNNING = 10
    SAFE_STATE = 11
    E2E_ERROR = 12
    ADDRESS_CONFLICT = 13


# --------------------------------------------------------------------- bench (LMC_CMD, BENCH_CTRL)
@bus_enum(("LMC_CMD", "LmcMode"))
class LoadMotorMode(IntEnum):
    """LMC_CMD LmcMode: load motor off, road-load emulation, or speed hold."""

    OFF = 0
    ROAD_LOAD = 1
    SPEED_HOLD = 2


@bus_enum(("BENCH_CTRL", "BenchRunState"))
class RunState(IntEnum):
    """BENCH_CTRL BenchRunState."""

    STOP = 0
    RUN = 1
    END = 2


# --------------------------------------------------------------------- lockstep (SIM_*)
@bus_enum(("SIM_SYNC", "SimState"))
class SimState(IntEnum):
    """SIM_SYNC SimState: what the participants do after this tick."""

    RUN = 0
    END = 1  # the run is over: every frame of the last tick was acknowledged; exit
    ABORT = 2  # the master failed: exit with an error


@bus_enum(("TCU_VEH", "EstState"))
class MassEstimateState(IntEnum):
    """TCU_VEH EstState: which mass the TCU's jerk bound uses (tcu.mass_grade)."""

    NOMINAL = 0  # not converged: the nominal mass
    CONVERGED = 1  # the estimate
    LIGHTER = 2  # not converged, lighter than nominal with confidence: its upper bound


@bus_enum(("SIM_ACK", "SimAckKind"))
class AckKind(IntEnum):
    """SIM_ACK SimAckKind."""

    TICK_DONE = 0
    JOIN = 1
