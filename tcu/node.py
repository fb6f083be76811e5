"""The TCU as a CAN node: the core (:class:`tcu.core.TcuCore`) on the bus.

Consumes EEC1, MG1_STAT, CLU_STAT, EMT_SENS1, EMT_SENS2, LMC_STAT, BMS_STAT
(plant feedback), TC1 and BENCH_CTRL (the bench's requests, accepted only from
their configured source addresses: the DBC's senders unless told otherwise);
sends TSC1, MG1_CMD, CLU_CMD, SAC_CMD, ETC1, ETC2, TCU_STAT and TCU_VEH (the mass and
grade estimate) at their cycle times, TCU_STAT also at once on every phase change.

Each 1 ms tick: the latest accepted signals and the message health become
:class:`TcuInputs` (:func:`inputs_from_bus`, pure), the core computes the
commands, the builders below turn them into frames. A lost feedback group
clears its validity flag; the core then goes to its safe state. A frame under the
TCU's own source address that it did not send (an address conflict, J1939-81 without
the address claim) sets TcuFltAddressConflict for :data:`FAULT_HOLD_MS`; when it is one
of the TCU's own messages (a second controller) the core holds its safe state until
none has been heard for that long.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Collection, Mapping
from typing import Protocol

import can

from dbc.codec import Decoded, Reject
from dbc.database import Contract
from dbc.enums import (
    ActuatorEnable,
    ClutchState,
    DisengageRequest,
    DriveMode,
    InhibitRequest,
    J1939Engaged,
    MassEstimateState,
    OverridePriority,
    Phase,
    RunState,
    ShiftInProcess,
    SpeedControlCondition,
    Tsc1ControlPurpose,
    Tsc1TransmissionRate,
)
from dbc.j1939 import percent_torque_nm
from dbc.j1939 import split_percent_torque as split_percent
from dbc.runtime import BusReport, CanNode, StepTimes
from tcu.core import TcuCore, TcuOutputs
from tcu.imsr_params import ImsrParams, ShuffleDampingCalibration, TorqueMpcCalibration
from tcu.mass_grade import estimate_state
from tcu.params import TcuParams
from tcu.signals import TcuInputs
from tcu.strategies import imsr
from tcu.strategies.registry import STRATEGIES, STRATEGY_NAMES

CONSUMES = (
    "EEC1",
    "MG1_STAT",
    "CLU_STAT",
    "EMT_SENS1",
    "EMT_SENS2",
    "LMC_STAT",
    "BMS_STAT",
    "TC1",
    "BENCH_CTRL",
)
#: feedback groups -> the messages that must be alive for the group to be valid
GROUPS = {
    "engine_valid": ("EEC1",),
    "em_valid": ("MG1_STAT", "BMS_STAT"),
    "clutch_valid": ("CLU_STAT",),
    "actuator_valid": ("EMT_SENS1",),
    "gearbox_valid": ("EMT_SENS2",),
    "vehicle_valid": ("LMC_STAT",),
    "bench_valid": ("TC1", "BENCH_CTRL"),
}
FAULT_HOLD_MS = 1000  # a node-detected fault (E2E, foreign sender, conflict) is reported this long


def _gear(value: float) -> int:
    return round(value)


class _NeverSeen(dict[str, float]):
    """The signals of a message never received: 0.0 for every name."""

    def __missing__(self, key: str) -> float:
        return 0.0


_NONE: Mapping[str, float] = _NeverSeen()


def inputs_from_bus(
    latest: Mapping[str, Mapping[str, float]],
    alive: Mapping[str, bool],
    reference_torque_nm: float,
    e2e_error: bool = False,
    foreign_source: bool = False,
    address_conflict: bool = False,
    second_controller: bool = False,
) -> TcuInputs:
    """Decoded signals and message health -> :class:`TcuInputs` (pure).

    :param latest: the last accepted signals per message (missing: never seen).
    :param alive: message name -> alive now (message health).
    """

    # one look-up per message, not per signal (the hot path: every tick); a message
    # never seen gives 0.0 for each of its signals
    eec1 = latest.get("EEC1") or _NONE
    mg1 = latest.get("MG1_STAT") or _NONE
    clu = latest.get("CLU_STAT") or _NONE
    sens1 = latest.get("EMT_SENS1") or _NONE
    sens2 = latest.get("EMT_SENS2") or _NONE
    lmc = latest.get("LMC_STAT") or _NONE
    bms = latest.get("BMS_STAT") or _NONE
    tc1 = latest.get("TC1") or _NONE
    ctrl = latest.get("BENCH_CTRL") or _NONE
    get = alive.get
    valid = {flag: all(get(m, False) for m in messages) for flag, messages in GROUPS.items()}
    engine_torque = percent_torque_nm(
        float(eec1["ActualEngPercentTorque"]),
        float(eec1["ActlEngPrcntTorqueHighRes"]),
        reference_torque_nm,
    )
    return TcuInputs(
        engine_speed_rpm=float(eec1["EngSpeed"]),
        engine_torque_nm=engine_torque,
        em_speed_rpm=float(mg1["Mg1Speed"]),
        em_torque_nm=float(mg1["Mg1TorqueActual"]),
        clutch_force_n=float(clu["CluForceActual"]),
        clutch_capacity_nm=float(clu["CluCapacityActual"]),
        clutch_state=ClutchState(int(float(clu["CluState"]))),
        shift_motor_angle_rad=float(sens1["SacMotorAngle"]),
        shift_motor_speed_rad_s=float(sens1["SacMotorSpeed"]),
        shift_motor_current_a=float(sens1["SacMotorCurrent"]),
        input_shaft_speed_rpm=float(sens2["InputShaftSpeed"]),
        output_shaft_speed_rpm=float(sens2["OutputShaftSpeed"]),
        sleeve_position_mm=float(sens2["SleevePosition"]),
        gear_code=_gear(float(sens2["EngagedGear"])),
        vehicle_speed_kmh=float(lmc["VehicleSpeed"]),
        battery_soc_pct=float(bms["BatterySoc"]),
        battery_charge_limit_w=float(bms["BatteryChargePowerLimit"]) * 1e3,
        battery_discharge_limit_w=float(bms["BatteryDischargePowerLimit"]) * 1e3,
        requested_gear=_gear(float(tc1["TransRequestedGear"])),
        shift_inhibit=int(float(tc1["TransGearShiftInhibitRequest"]))
        == InhibitRequest.INHIBIT_ENABLED,
        disengage_request=int(float(tc1["DisengageDrivelineRequest"]))
        == DisengageRequest.DISENGAGE,
        drive_mode_request=DriveMode(int(float(ctrl["DriveModeReq"]))),
        driver_torque_demand_nm=float(ctrl["DriverTorqueDemand"]),
        run_state=RunState(int(float(ctrl["BenchRunState"]))),
        e2e_error=e2e_error,
        foreign_source=foreign_source,
        address_conflict=address_conflict,
        second_controller=second_controller,
        **valid,
    )


class Core(Protocol):
    """What the node runs each tick: :class:`tcu.core.TcuCore`, or the identification
    mode :class:`tcu.excitation.ExcitationCore`."""

    def update(self, inputs: TcuInputs, now_ms: int) -> TcuOutputs: ...


class TcuNode(CanNode):
    """The TCU node.

    :param strategy: one of :data:`tcu.strategies.registry.STRATEGY_NAMES`.
    :param command_sources: DBC nodes allowed to send TC1 and BENCH_CTRL (default:
        the DBC's senders, the bench).
    :param predictor: imsr only: the subspace predictor file (default: the shipped one).
    :param core: run this instead of the shift control (identification mode).
    :param gear_scheduled: imsr only: the operating points whose predictors are the
        driveline's gear's (``TorqueMpcCalibration.gear_scheduled``; empty: 5th's).
    :param shuffle_damping: imsr only: the damping ratio the EM adds to the driveline
        shuffle in unload and recovery (:mod:`tcu.imsr.shuffle_damper`; 0: off);
        ``None``: the calibration's (``ShuffleDampingCalibration``).
    :raises ValueError: for a strategy that is not available, a damping ratio below 0.
    """

    def __init__(
        self,
        contract: Contract,
        strategy: str,
        params: TcuParams | None = None,
        command_sources: Collection[str] | None = None,
        predictor: str | None = None,
        core: Core | None = None,
        gear_scheduled: tuple[str, ...] = (),
        shuffle_damping: float | None = None,
    ) -> None:
        if strategy not in STRATEGIES:
            raise ValueError(
                f"strategy {strategy!r} is not available; available: {', '.join(STRATEGY_NAMES)}"
            )
        allowed = None
        if command_sources is not None:
            allowed = {"TC1": list(command_sources), "BENCH_CTRL": list(command_sources)}
        super().__init__(contract, ["TCU"], CONSUMES, allowed_senders=allowed)
        self.strategy = strategy
        built = None
        if shuffle_damping is not None and strategy != "imsr":
            raise ValueError("shuffle damping is for the imsr strategy")
        if strategy == "imsr" and (
            predictor is not None or gear_scheduled or shuffle_damping is not None
        ):
            mpc_cal = dataclasses.replace(TorqueMpcCalibration(), gear_scheduled=gear_scheduled)
            damping = ShuffleDampingCalibration()
            if shuffle_damping is not None:
                damping = dataclasses.replace(
                    damping, enabled=shuffle_damping > 0.0, damping_ratio=shuffle_damping)
            built = imsr.build(params or TcuParams(),
                               ImsrParams(predictor_path=predictor, torque_mpc=mpc_cal,
                                          shuffle_damping=damping))
        self.core: Core = core if core is not None else TcuCore(params, strategy, strategy=built)
        self.reference_torque_nm = contract.reference_torque_nm()
        self._latest: dict[str, Mapping[str, float]] = {}
        self._last_rejected = 0
        self._last_foreign = 0
        self._e2e_fault_until = -1
        self._foreign_fault_until = -1
        self._last_conflicts = 0
        self._last_command_conflicts = 0
        self._conflict_fault_until = -1
        self._second_controller_until = -1
        #: the messages the TCU sends itself: the same under its address from someone
        #: else is a second controller
        self._own_messages = frozenset(self.schedule.names)
        self._last_phase_sent: int | None = None
        self.outputs = TcuOutputs()
        #: times the TCU went to its safe state (feedback lost, a phase timed out)
        self.safe_state_entries = 0
        self._end_requested = False
        self._tcu_address = contract.node_address["TCU"]
        #: since when (ms) BENCH_CTRL has said the run is running; ``None`` while not
        self._running_since_ms: int | None = None
        self._tc1_ms: int | None = None  # when the latest TC1 arrived
        #: CPU time of every step (the stats file's ``step_cpu_ms``, under every clock)
        self.step_cpu = StepTimes()

    def on_message(self, frame: Decoded, now_ms: int) -> None:
        self._latest[frame.name] = frame.signals
        if frame.name == "BENCH_CTRL":
            state = int(frame.signals["BenchRunState"])
            if state == RunState.END:
                self._end_requested = True
            if state != RunState.RUN:
                self._running_since_ms = None
            elif self._running_since_ms is None:
                self._running_since_ms = now_ms
        elif frame.name == "TC1":
            self._tc1_ms = now_ms

    def _requests_live(self) -> bool:
        """A TC1 counts only if it came while the run was running: a request sent
        before the scenario started (or while it is stopped) is no request."""
        return (
            self._running_since_ms is not None
            and self._tc1_ms is not None
            and self._tc1_ms >= self._running_since_ms
        )

    @property
    def finished(self) -> bool:
        """The bench ended the run (BENCH_CTRL End): a realtime TCU process exits."""
        return self._end_requested

    def _node_faults(self, now_ms: int) -> tuple[bool, bool]:
        rejections = self.parser.rejections
        foreign = sum(
            n for (name, reason), n in rejections.items() if reason is Reject.FOREIGN_SOURCE
        )
        e2e = sum(
            n
            for (name, reason), n in rejections.items()
            if reason
            in (
                Reject.BAD_CHECKSUM,
                Reject.COUNTER_REPEATED,
                Reject.COUNTER_SKIPPED,
                Reject.WRONG_DLC,
            )
        )
        if e2e > self._last_rejected:
            self._e2e_fault_until = now_ms + FAULT_HOLD_MS
        if foreign > self._last_foreign:
            self._foreign_fault_until = now_ms + FAULT_HOLD_MS
        self._last_rejected, self._last_foreign = e2e, foreign
        return now_ms <= self._e2e_fault_until, now_ms <= self._foreign_fault_until

    def _address_conflicts(self, now_ms: int) -> tuple[bool, bool]:
        """Frames under the TCU's address that it did not send (J1939-81 address
        conflict, no address claim): any (the fault bit) and those of its own messages
        (a second controller), each held :data:`FAULT_HOLD_MS` after the last one."""
        conflicts = commands = 0
        own = self._own_messages
        for (name, reason), n in self.parser.rejections.items():
            if reason is Reject.ADDRESS_CONFLICT:
                conflicts += n
                if name in own:
                    commands += n
        if conflicts > self._last_conflicts:
            self._conflict_fault_until = now_ms + FAULT_HOLD_MS
        if commands > self._last_command_conflicts:
            self._second_controller_until = now_ms + FAULT_HOLD_MS
        self._last_conflicts, self._last_command_conflicts = conflicts, commands
        return now_ms <= self._conflict_fault_until, now_ms <= self._second_controller_until

    def step(self, tick: int) -> list[can.Message]:
        """One tick of the TCU, its CPU time counted in :attr:`step_cpu`."""
        start = time.thread_time()
        frames = self._step(tick)
        self.step_cpu.add(time.thread_time() - start)
        return frames

    def _step(self, tick: int) -> list[can.Message]:
        health = self.parser.health
        alive = {name: health.alive(name, tick) for name in CONSUMES}
        health.check(tick)  # counts timeouts
        e2e, foreign = self._node_faults(tick)
        conflict, second_controller = self._address_conflicts(tick)
        inputs = inputs_from_bus(
            self._latest,
            alive,
            self.reference_torque_nm,
            e2e,
            foreign,
            address_conflict=conflict,
            second_controller=second_controller,
        )
        if not self._requests_live():  # no request yet: the present gear, as J1939-71 allows
            present = inputs.gear_code if 1 <= inputs.gear_code <= 8 else 0
            inputs = dataclasses.replace(inputs, requested_gear=present, disengage_request=False)
        out = self.core.update(inputs, tick)
        self.outputs = out
        if out.phase_changed and out.phase is Phase.SAFE_STATE:
            self.safe_state_entries += 1
        due = list(self.schedule.due(tick))
        if out.phase_changed and "TCU_STAT" not in due:
            due.append("TCU_STAT")  # on every phase change, at once
        return [self.pack(name, self._signals(name, out)) for name in due]

    def bus_report(self) -> BusReport:
        """The parser's account with the safe-state entries."""
        report = super().bus_report()
        return dataclasses.replace(report, safe_state_entries=self.safe_state_entries)

    # ------------------------------------------------------------ builders
    def _signals(self, name: str, o: TcuOutputs) -> dict[str, float]:
        c = o.commands
        if name == "TSC1":
            whole, frac = split_percent(c.engine_torque_request_nm, self.reference_torque_nm)
            return {
                "EngOverrideCtrlMode": int(c.engine_override_mode),
                "EngRqedSpeedCtrlConditions": int(
                    SpeedControlCondition.TRANSIENT_DRIVELINE_DISENGAGED
                ),
                # high: the transmission's override
                "OverrideCtrlModePriority": int(OverridePriority.HIGH),
                "EngRqedSpeed_SpeedLimit": max(0.0, c.engine_speed_request_rpm),
                "EngRqedTorque_TorqueLimit": whole,
                "TSC1TransRate": int(Tsc1TransmissionRate.STANDARD_RATE10MS),
                "TSC1CtrlPurpose": int(Tsc1ControlPurpose.TEMPORARY_POWER_TRAIN_CONTROL),
                "EngRqedTorqueFrac": frac,
            }
        if name == "MG1_CMD":
            return {
                "Mg1Mode": int(c.em_mode),
                "Mg1TorqueReq": c.em_torque_request_nm,
                "Mg1SpeedReq": c.em_speed_request_rpm,
            }
        if name == "CLU_CMD":
            return {
                "CluMode": int(c.clutch_mode),
                "CluForceReq": c.clutch_force_request_n,
                "CluCapacityReq": c.clutch_capacity_request_nm,
            }
        if name == "SAC_CMD":
            return {
                "SacMotorVoltage": c.shift_motor_voltage_v,
                "SacEnable": int(
                    ActuatorEnable.ENABLED if c.shift_motor_enable else ActuatorEnable.DISABLED
                ),
                "SacRailSelect": max(0, o.shift_rail - 1),
            }
        if name == "ETC1":
            slip = o.clutch_slip_pct if math.isfinite(o.clutch_slip_pct) else 0.0
            return {
                "TransDrivelineEngaged": int(
                    J1939Engaged.ENGAGED if o.driveline_engaged else J1939Engaged.DISENGAGED
                ),
                # no torque converter
                "TorqueConverterLockupEngaged": int(J1939Engaged.NOT_AVAILABLE),
                "TransShiftInProcess": int(
                    ShiftInProcess.IN_PROCESS
                    if o.shift_in_process
                    else ShiftInProcess.NOT_IN_PROCESS
                ),
                "TransOutputShaftSpeed": max(0.0, o.output_shaft_speed_rpm),
                "PercentClutchSlip": min(max(slip, 0.0), 100.0),
                "TransInputShaftSpeed": max(0.0, o.input_shaft_speed_rpm),
                "SrcAddrssOfCtrllngDvcForTransCtrl": self._tcu_address,
            }
        if name == "ETC2":
            return {
                "TransSelectedGear": o.selected_gear,
                "TransActualGearRatio": max(0.0, o.actual_ratio),
                "TransCurrentGear": o.current_gear,
                "TransRequestedRange": 0xFFFF,
                "TransCurrentRange": 0xFFFF,
            }
        if name == "TCU_STAT":
            f = o.faults
            return {
                "TcuPhase": int(o.phase),
                "TcuStrategy": int(o.strategy),
                "TcuDriveMode": int(o.drive_mode),
                "TcuShiftNumber": o.shift_number,
                "TcuTargetGear": o.target_gear,
                "TcuSourceGear": o.source_gear,
                "TcuFltFeedbackTimeout": int(f.feedback_timeout),
                "TcuFltBenchTimeout": int(f.bench_timeout),
                "TcuFltE2eError": int(f.e2e_error),
                "TcuFltShiftAborted": int(f.shift_aborted),
                "TcuFltAdmissionRefused": int(f.admission_refused),
                "TcuFltForeignSource": int(f.foreign_source),
                "TcuFltDeadlineMiss": int(f.deadline_miss),
                "TcuFltSafeState": int(f.safe_state),
                "TcuFailReason": int(o.fail_reason),
                "TcuFltAddressConflict": int(f.address_conflict),
            }
        if name == "TCU_VEH":
            v = o.vehicle
            if v is None:
                return {"EstVehicleMass": 0, "EstRoadGrade": 0.0, "EstMassStd": 40950,
                        "EstState": int(MassEstimateState.NOMINAL)}
            return {
                "EstVehicleMass": min(max(v.mass_kg, 0.0), 65535.0),
                "EstRoadGrade": min(max(v.grade_deg, -45.0), 45.0),
                "EstMassStd": min(v.mass_std_kg, 40950.0),
                "EstState": int(estimate_state(v)),
            }
        raise KeyError(f"the TCU does not send {name}")
