"""The plant emulator as a CAN node: the ECUs of the bench hardware on one bus.

One process sends as seven DBC nodes: the engine ECU (ENG: EEC1), the EM
inverter (MG1: MG1_STAT), the clutch actuator (CLU: CLU_STAT), the shift
actuator and gearbox sensors (EMT: EMT_SENS1/2), the load motor (LMC:
LMC_STAT), the battery (BMS: BMS_STAT) and the emulator's own channel (PLANT:
DAQ, and SIM_SYNC as lockstep time master). It consumes TSC1, MG1_CMD,
CLU_CMD, SAC_CMD (from the TCU), LMC_CMD and BENCH_CTRL (from the bench).

Each tick ``k`` (ms): integrate from ``t_{k-1}`` to ``t_k`` with the latest
valid commands (:class:`plant_node.plant.Plant`), then send what is due at
``k``. The mapping between CAN signals and physical commands is the pure
function :func:`commands_from_bus`; a command message that times out falls
back as a real ECU would (docs/design.md section 10):

* TSC1 lost: no override, the engine follows its own driver demand (pedal);
* MG1_CMD lost: inverter off (zero torque), MG1_STAT reports ``Fault``;
* CLU_CMD lost: the (normally open) clutch is released;
* SAC_CMD lost: shift motor bridge disabled, 0 V.

Each loss is counted per message (:attr:`PlantNode.command_losses`) and
logged once when it starts.

A frame under one of the plant's own source addresses that it did not send (an
address conflict, J1939-81 without the address claim: counted in its
:class:`~dbc.runtime.BusReport`) sets DAQ's PlantFltAddressConflict for
:data:`FAULT_HOLD_MS` after the last one: the emulator's own channel to the bench.
"""

from __future__ import annotations

import dataclasses
import logging
import math
from collections.abc import Mapping
from dataclasses import dataclass

import can

from dbc.codec import Decoded, Reject
from dbc.database import Contract
from dbc.enums import (
    ClutchMode,
    EmMode,
    EmState,
    EngagedGear,
    EngineOverrideMode,
    EngineStarterMode,
    EngineTorqueMode,
    LoadMotorMode,
    RunState,
)
from dbc.j1939 import percent_torque_nm
from dbc.j1939 import split_percent_torque as split_percent
from dbc.runtime import BusReport, CanNode
from plant_node.config import PlantConfig
from plant_node.gearbox import GearState
from plant_node.params import PlantParams
from plant_node.plant import Plant, PlantCommands, PlantMeasurements

log = logging.getLogger(__name__)

IDENTITIES = ("PLANT", "ENG", "MG1", "CLU", "EMT", "LMC", "BMS")
CONSUMES = ("TSC1", "MG1_CMD", "CLU_CMD", "SAC_CMD", "LMC_CMD", "BENCH_CTRL")
TICK_S = 0.001
_NO_CONTROLLER = 0xFF  # SPN 1483: no device controls the engine
FAULT_HOLD_MS = 1000  # an address conflict is reported in DAQ this long after the last one
RPM_PER_RAD_S = 30.0 / math.pi


@dataclass(frozen=True)
class BusInputs:
    """The latest accepted command signals, ``None`` for a lost or unseen message."""

    tsc1: Mapping[str, float] | None
    mg1_cmd: Mapping[str, float] | None
    clu_cmd: Mapping[str, float] | None
    sac_cmd: Mapping[str, float] | None
    bench_ctrl: Mapping[str, float] | None


def commands_from_bus(inputs: BusInputs, reference_torque_nm: float) -> PlantCommands:
    """Physical commands from the latest command messages (pure; no I/O).

    A ``None`` message is a lost one and gets its ECU's fallback.
    """
    pedal = inputs.bench_ctrl["PedalPosition"] if inputs.bench_ctrl is not None else 0.0
    driver_demand_nm = pedal / 100.0 * reference_torque_nm  # the engine's own pedal map
    override = EngineOverrideMode.NO_OVERRIDE
    torque_request = speed_request = 0.0
    if inputs.tsc1 is not None:
        override = EngineOverrideMode(int(inputs.tsc1["EngOverrideCtrlMode"]))
        torque_request = percent_torque_nm(
            inputs.tsc1["EngRqedTorque_TorqueLimit"],
            inputs.tsc1["EngRqedTorqueFrac"],
            reference_torque_nm,
        )
        speed_request = inputs.tsc1["EngRqedSpeed_SpeedLimit"]
    em_mode, em_torque, em_speed = EmMode.OFF, 0.0, 0.0
    if inputs.mg1_cmd is not None:
        em_mode = EmMode(int(inputs.mg1_cmd["Mg1Mode"]))
        em_torque = inputs.mg1_cmd["Mg1TorqueReq"]
        em_speed = inputs.mg1_cmd["Mg1SpeedReq"]
    clutch_mode, clutch_force, clutch_capacity = ClutchMode.OPEN, 0.0, 0.0
    if inputs.clu_cmd is not None:
        mode = int(inputs.clu_cmd["CluMode"])
        if mode == ClutchMode.FORCE_CONTROL:
            clutch_mode = ClutchMode.FORCE_CONTROL
            clutch_force = inputs.clu_cmd["CluForceReq"]
        elif mode == ClutchMode.CAPACITY_CONTROL:
            clutch_mode = ClutchMode.CAPACITY_CONTROL
            clutch_capacity = inputs.clu_cmd["CluCapacityReq"]
    voltage, enable, rail = 0.0, False, 0
    if inputs.sac_cmd is not None:
        enable = bool(inputs.sac_cmd["SacEnable"])
        voltage = inputs.sac_cmd["SacMotorVoltage"] if enable else 0.0
        rail = int(inputs.sac_cmd["SacRailSelect"]) + 1  # DBC 0..3 = rails 1..4
    return PlantCommands(
        engine_override_mode=override,
        engine_torque_request_nm=torque_request,
        engine_speed_request_rpm=speed_request,
        driver_demand_torque_nm=driver_demand_nm,
        engine_fuel_enable=True,
        em_mode=em_mode,
        em_torque_request_nm=em_torque,
        em_speed_request_rpm=em_speed,
        clutch_mode=clutch_mode,
        clutch_force_request_n=clutch_force,
        clutch_capacity_request_nm=clutch_capacity,
        shift_motor_voltage_v=voltage,
        shift_actuator_enable=enable,
        shift_rail=rail,
    )


class PlantNode(CanNode):
    """The plant emulator node.

    :param contract: the bus contract.
    :param params: plant parameters (the truth the TCU does not know exactly).
    :param config: initial state and scenario settings.
    :param max_ticks: finish after this many ticks (``None``: when the bench ends the run).
    """

    def __init__(
        self,
        contract: Contract,
        params: PlantParams | None = None,
        config: PlantConfig | None = None,
        max_ticks: int | None = None,
    ) -> None:
        super().__init__(contract, IDENTITIES, CONSUMES)
        self.plant = Plant(params or PlantParams(), config or PlantConfig())
        self.reference_torque_nm = contract.reference_torque_nm()
        self.max_ticks = max_ticks
        self._latest: dict[str, Mapping[str, float]] = {}
        self._lost: set[str] = set()
        #: message -> number of times its loss started (command timeouts).
        self.command_losses: dict[str, int] = dict.fromkeys(CONSUMES, 0)
        self._tick = -1
        self._commands = PlantCommands()
        self._end_requested = False
        self._controller_sa = contract.node_address["TCU"]
        self._last_conflicts = 0
        self._conflict_until = -1

    # ----------------------------------------------------------------- receive
    def on_message(self, frame: Decoded, now_ms: int) -> None:
        self._latest[frame.name] = frame.signals
        if frame.name == "LMC_CMD" and int(frame.signals["LmcMode"]) == LoadMotorMode.ROAD_LOAD:
            s = frame.signals
            try:
                self.plant.set_load(s["VehicleMass"], s["RoadGrade"], s["ExtraLoadTorque"])
            except ValueError as exc:  # inside the DBC's range, outside the model's
                # a bad command never crashes the node: dropped (the load is kept) and
                # counted as the parser counts a signal out of range
                self.parser.rejections[("LMC_CMD", Reject.OUT_OF_RANGE)] += 1
                log.warning("plant: LMC_CMD dropped at %d ms: %s", now_ms, exc)
        elif (
            frame.name == "BENCH_CTRL"
            and int(frame.signals["BenchRunState"]) == RunState.END
        ):
            self._end_requested = True

    def _valid(self, name: str, now_ms: int) -> Mapping[str, float] | None:
        alive = self.parser.health.alive(name, now_ms)
        if not alive and name in self._latest and name not in self._lost:
            self._lost.add(name)
            self.command_losses[name] += 1
            log.warning("plant: %s timed out at %d ms: fallback of its ECU", name, now_ms)
        elif alive and name in self._lost:
            self._lost.discard(name)
            log.warning("plant: %s back at %d ms", name, now_ms)
        return self._latest.get(name) if alive else None

    def bus_inputs(self, now_ms: int) -> BusInputs:
        """The command messages valid at ``now_ms`` (lost ones as ``None``)."""
        return BusInputs(
            tsc1=self._valid("TSC1", now_ms),
            mg1_cmd=self._valid("MG1_CMD", now_ms),
            clu_cmd=self._valid("CLU_CMD", now_ms),
            sac_cmd=self._valid("SAC_CMD", now_ms),
            bench_ctrl=self._valid("BENCH_CTRL", now_ms),
        )

    def bus_report(self) -> BusReport:
        """The parser's rejections; as time-outs, the commands whose loss made the
        plant's ECUs fall back (a command never received is not counted)."""
        report = super().bus_report()
        return dataclasses.replace(report, timeouts=dict(self.command_losses))

    # -------------------------------------------------------------------- step
    def step(self, tick: int) -> list[can.Message]:
        if tick > 0:
            self._commands = commands_from_bus(self.bus_inputs(tick), self.reference_torque_nm)
            for _ in range(max(1, tick - self._tick)):
                self.plant.advance(self._commands, TICK_S)
        self._tick = tick
        self._track_conflicts(tick)
        m = self.plant.measurements()
        return [self.pack(name, self._signals(name, m)) for name in self.schedule.due(tick)]

    def _track_conflicts(self, now_ms: int) -> None:
        """Hold the address-conflict flag :data:`FAULT_HOLD_MS` after the last conflict."""
        rejections = self.parser.rejections
        if not rejections:  # a clean bus: nothing to add up
            return
        conflicts = sum(
            n for (_, reason), n in rejections.items() if reason is Reject.ADDRESS_CONFLICT
        )
        if conflicts > self._last_conflicts:
            self._conflict_until = now_ms + FAULT_HOLD_MS
        self._last_conflicts = conflicts

    @property
    def address_conflict(self) -> bool:
        """A frame under the plant's addresses that it did not send was heard within
        :data:`FAULT_HOLD_MS` (DAQ PlantFltAddressConflict)."""
        return self._tick <= self._conflict_until

    @property
    def finished(self) -> bool:
        if self._end_requested:
            return True
        return self.max_ticks is not None and self._tick + 1 >= self.max_ticks

    # ---------------------------------------------------------------- frames
    def _signals(self, name: str, m: PlantMeasurements) -> dict[str, float]:
        builder = _BUILDERS[name]
        return builder(self, m)

    def _eec1(self, m: PlantMeasurements) -> dict[str, float]:
        ref = self.reference_torque_nm
        actual, actual_frac = split_percent(m.engine_torque_nm, ref)
        tsc1_active = "TSC1" not in self._lost and "TSC1" in self._latest
        c = self._commands
        demand = c.engine_torque_request_nm if tsc1_active else c.driver_demand_torque_nm
        return {
            "EngTorqueMode": int(
                EngineTorqueMode.TRANSMISSION_CONTROL
                if tsc1_active
                else EngineTorqueMode.ACCEL_PEDAL_OPERATOR_SELECTION
            ),
            "ActlEngPrcntTorqueHighRes": actual_frac,
            "DriversDemandEngPercentTorque": round(m.engine_driver_demand_torque_nm / ref * 100),
            "ActualEngPercentTorque": actual,
            "EngSpeed": max(m.engine_speed_rpm, 0.0),
            "SrcAddrssOfCtrllngDvcForEngCtrl": self._controller_sa
            if tsc1_active
            else _NO_CONTROLLER,
            "EngStarterMode": int(EngineStarterMode.START_NOT_REQUESTED),
            "EngDemandPercentTorque": round(demand / ref * 100),
        }

    def _mg1_stat(self, m: PlantMeasurements) -> dict[str, float]:
        if "MG1_CMD" in self._lost:
            state = EmState.FAULT
        elif self._commands.em_mode is EmMode.OFF:
            state = EmState.READY
        else:
            state = EmState.ACTIVE
        return {
            "Mg1Speed": m.em_speed_rpm,
            "Mg1TorqueActual": m.em_torque_nm,
            "Mg1DcVoltage": m.em_dc_voltage_v,
            "Mg1DcCurrent": m.em_dc_current_a,
            "Mg1State": int(state),
        }

    @staticmethod
    def _clu_stat(m: PlantMeasurements) -> dict[str, float]:
        return {
            "CluCapacityActual": m.clutch_torque_capacity_nm,
            "CluForceActual": m.clutch_normal_force_n,
            "CluState": int(m.clutch_state),
        }

    @staticmethod
    def _emt_sens1(m: PlantMeasurements) -> dict[str, float]:
        return {
            "SacMotorAngle": m.shift_motor_angle_rad,
            "SacMotorSpeed": m.shift_motor_speed_rad_s,
            "SacMotorCurrent": m.shift_motor_current_a,
        }

    @staticmethod
    def _emt_sens2(m: PlantMeasurements) -> dict[str, float]:
        if m.gear_state is GearState.BUTTING:
            gear = int(EngagedGear.BUTTING)
        elif m.gear_state is GearState.ENGAGED:
            gear = m.engaged_gear
        elif m.selected_rail == 0:
            gear = int(EngagedGear.IN_TRANSIT)  # the shift finger is changing rail
        else:
            gear = int(EngagedGear.NEUTRAL)
        return {
            "InputShaftSpeed": m.gearbox_input_speed_rpm,
            "OutputShaftSpeed": m.gearbox_output_speed_rpm,
            "SleevePosition": m.sleeve_position_mm,
            "EngagedGear": gear,
        }

    @staticmethod
    def _lmc_stat(m: PlantMeasurements) -> dict[str, float]:
        return {
            "LoadMotorSpeed": m.load_motor_speed_rpm,
            "LoadTorque": m.load_torque_nm,
            "VehicleSpeed": m.vehicle_speed_m_s * 3.6,
        }

    @staticmethod
    def _bms_stat(m: PlantMeasurements) -> dict[str, float]:
        return {
            "BatterySoc": m.battery_soc * 100.0,
            "BatteryVoltage": m.battery_voltage_v,
            "BatteryCurrent": m.battery_current_a,
            "BatteryChargePowerLimit": m.battery_charge_limit_w / 1e3,
            "BatteryDischargePowerLimit": m.battery_discharge_limit_w / 1e3,
        }

    def _daq(self, m: PlantMeasurements) -> dict[str, float]:
        return {
            "VehicleAccel": m.vehicle_acceleration_m_s2,
            "ClutchSlipSpeed": m.clutch_slip_speed_rpm,
            "ClutchTorque": m.clutch_torque_nm,
            "PlantFltAddressConflict": int(self.address_conflict),
        }


_BUILDERS = {
    "EEC1": PlantNode._eec1,
    "MG1_STAT": PlantNode._mg1_stat,
    "CLU_STAT": lambda node, m: PlantNode._clu_stat(m),
    "EMT_SENS1": lambda node, m: PlantNode._emt_sens1(m),
    "EMT_SENS2": lambda node, m: PlantNode._emt_sens2(m),
    "LMC_STAT": lambda node, m: PlantNode._lmc_stat(m),
    "BMS_STAT": lambda node, m: PlantNode._bms_stat(m),
    "DAQ": PlantNode._daq,
}

__all__ = [
    "CONSUMES",
    "IDENTITIES",
    "BusInputs",
    "PlantNode",
    "commands_from_bus",
    "percent_torque_nm",
    "split_percent",
]
