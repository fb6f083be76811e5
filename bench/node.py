"""The bench controller as a CAN node: drives a scenario, records the bus.

Sends BENCH_CTRL (run state, drive mode, pedal, driver torque demand), TC1
(requested gear) and LMC_CMD (vehicle mass, grade, extra load) at their DBC
cycle times, from the scenario's commands; reads ETC2, TCU_STAT, EMT_SENS2 and
LMC_STAT to steer the scenario; records every frame heard and sent.

An address conflict on a lockstep participant ends the run at once, as a scenario
ends it (BENCH_CTRL End at the bench's next step): a frame under the bench's own
address that it did not send, or a TCU_STAT whose TcuFltAddressConflict says the
TCU heard one. Such a run is invalid (bench.verdict); what follows the conflict
would only be two controllers fighting.
"""

from __future__ import annotations

import dataclasses

import can

from bench.recorder import Recorder
from bench.scenarios import BenchCommand, Observation, Scenario
from dbc.codec import Decoded, Reject
from dbc.database import CRC_SIGNAL, Contract, E2EProfile
from dbc.e2e import data_id_bytes, message_crc
from dbc.enums import (
    DisengageRequest,
    DriveMode,
    InhibitRequest,
    LoadMotorMode,
    LockupDisableRequest,
    RunState,
)
from dbc.runtime import CanNode

CONSUMES = ("ETC2", "TCU_STAT", "EMT_SENS2", "LMC_STAT")


def bench_ctrl_signals(
    run_state: RunState, mode: DriveMode, pedal_pct: float, demand_nm: float
) -> dict[str, float]:
    """BENCH_CTRL's physical signals: run state, drive mode, pedal, driver demand (Nm)."""
    return {
        "BenchRunState": run_state,
        "DriveModeReq": mode,
        "PedalPosition": pedal_pct,
        "DriverTorqueDemand": demand_nm,
    }


def tc1_signals(gear: int, disengage: bool) -> dict[str, float]:
    """TC1's physical signals: the requested gear, no shift inhibit, the driveline
    disengaged on request, the torque-converter and reverse requests "don't care"."""
    return {
        "TransGearShiftInhibitRequest": InhibitRequest.INHIBIT_DISABLED,
        "TransTorqueConverterLockupDisableReq": LockupDisableRequest.DONT_CARE,
        "DisengageDrivelineRequest": DisengageRequest.DISENGAGE
        if disengage
        else DisengageRequest.ALLOW_ENGAGEMENT,
        "TransReverseGearShiftInhibitRequest": InhibitRequest.DONT_CARE,
        "RequestedPercentClutchSlip": 0.0,
        "TransRequestedGear": gear,
    }


class BenchNode(CanNode):
    """Drives ``scenario`` and records to ``recorder``.

    :param period_ms: the bench's tick (the gcd of its messages' cycle times).
    """

    def __init__(
        self,
        contract: Contract,
        scenario: Scenario,
        recorder: Recorder | None,
        wait_for_nodes: bool = False,
    ) -> None:
        super().__init__(contract, ["BENCH"], CONSUMES)
        self.scenario = scenario
        self.recorder = recorder
        self.period_ms = contract.period_ms(self.identities)
        self._obs: dict[str, float | None] = {}
        self.command = scenario.initial_command()
        self._finished = False
        self._end_sent = False
        self.last_tick = -1
        #: realtime: the scenario's clock starts once the TCU and the plant are heard
        #: (processes start at different times on the wall clock)
        self.wait_for_nodes = wait_for_nodes
        self.origin_ms: int | None = None if wait_for_nodes else 0
        #: the lockstep participant whose address conflict ended the run (``BENCH``,
        #: ``TCU``), ``None`` while there is none
        self.conflict: str | None = None
        self._tcu_reports_conflict = False
        stat = contract.message("TCU_STAT")
        if stat.e2e is not E2EProfile.CRC8_SAE_J1850:  # what _conflict_in_dropped reads
            raise ValueError("TCU_STAT must carry a CRC-8 (E2EProfile CRC8_SAE_J1850)")
        self._tcu_stat = stat
        self._tcu_stat_id = stat.frame_id(contract.node_address["TCU"])
        self._tcu_stat_data_id = data_id_bytes(stat.pgn)
        self._tcu_stat_crc_byte = stat.message.get_signal_by_name(CRC_SIGNAL).start // 8

    def receive(self, msg: can.Message, now_ms: int) -> None:
        if self.recorder is not None:
            self.recorder.record(msg, now_ms)
        decoded = self.parser.parse(msg, now_ms)
        if decoded is not None:
            self.on_message(decoded, now_ms)
        elif msg.arbitration_id == self._tcu_stat_id and not self._tcu_reports_conflict:
            self._conflict_in_dropped(msg)

    def _conflict_in_dropped(self, msg: can.Message) -> None:
        """A TCU_STAT the parser dropped for its counter or stream state (two TCUs under
        one address interleave their counters, so few of their frames pass) still says,
        if its CRC is intact, that the TCU heard an address conflict. Read for that bit
        only: ending the run is never the unsafe direction, and nothing else of the
        frame is used."""
        data = bytes(msg.data)
        crc_byte = self._tcu_stat_crc_byte
        if len(data) != self._tcu_stat.dlc or msg.is_error_frame or msg.is_remote_frame:
            return
        if message_crc(self._tcu_stat_data_id, data, crc_byte) != data[crc_byte]:
            return
        try:
            signals = self._tcu_stat.message.decode(data, decode_choices=False)
        except Exception:  # garbage is never acted on
            return
        if isinstance(signals, dict) and signals.get("TcuFltAddressConflict"):
            self._tcu_reports_conflict = True

    def _address_conflict(self) -> str | None:
        """The lockstep participant with an address conflict: the bench (its parser saw
        a frame under its address that it did not send) or the TCU (TCU_STAT said so)."""
        for (_, reason), n in self.parser.rejections.items():
            if reason is Reject.ADDRESS_CONFLICT and n:
                return "BENCH"
        return "TCU" if self._tcu_reports_conflict else None

    def on_message(self, frame: Decoded, now_ms: int) -> None:
        s = frame.signals
        if frame.name == "ETC2":
            self._obs["current_gear"] = s["TransCurrentGear"]
        elif frame.name == "TCU_STAT":
            self._obs["tcu_phase"] = s["TcuPhase"]
            self._obs["shift_number"] = s["TcuShiftNumber"]
            self._obs["fail_reason"] = s["TcuFailReason"]
            if s["TcuFltAddressConflict"]:
                self._tcu_reports_conflict = True
        elif frame.name == "EMT_SENS2":
            self._obs["input_speed_rpm"] = s["InputShaftSpeed"]
        elif frame.name == "LMC_STAT":
            self._obs["vehicle_speed_kmh"] = s["VehicleSpeed"]

    def observation(self, now_ms: int) -> Observation:
        o = self._obs

        def opt_int(key: str) -> int | None:
            value = o.get(key)
            return None if value is None else int(value)

        return Observation(
            t_ms=now_ms,
            current_gear=opt_int("current_gear"),
            tcu_phase=opt_int("tcu_phase"),
            shift_number=opt_int("shift_number") or 0,
            fail_reason=opt_int("fail_reason") or 0,
            input_speed_rpm=o.get("input_speed_rpm"),
            vehicle_speed_kmh=o.get("vehicle_speed_kmh"),
        )

    def step(self, tick: int) -> list[can.Message]:
        self.last_tick = tick
        self.parser.health.check(tick)  # counts what the bench stopped hearing
        if self.origin_ms is None and all(k in self._obs for k in ("tcu_phase", "input_speed_rpm")):
            self.origin_ms = tick
        if self.conflict is None:
            self.conflict = self._address_conflict()
        if self.conflict is not None:  # ends the run at once, as a scenario does
            self.command = dataclasses.replace(self.command, run_state=RunState.END)
        elif not self._end_sent and self.origin_ms is not None:
            self.command = self.scenario.update(self.observation(tick - self.origin_ms))
        c = self.command
        out: list[can.Message] = []
        if c.run_state == RunState.END and not self._end_sent:
            out.append(self._frame("BENCH_CTRL", c))  # at once, not at the next cycle
            self._end_sent = self._finished = True
        elif not self._end_sent:
            out = [self._frame(name, c) for name in self.schedule.due(tick)]
        if self.recorder is not None:
            for msg in out:
                self.recorder.record(msg, tick, sent=True)
        return out

    def _frame(self, name: str, c: BenchCommand) -> can.Message:
        if name == "BENCH_CTRL":
            return self.pack(
                name, bench_ctrl_signals(c.run_state, c.drive_mode, c.pedal_pct, c.driver_torque_nm)
            )
        if name == "TC1":
            return self.pack(name, tc1_signals(c.requested_gear, c.disengage))
        if name == "LMC_CMD":
            return self.pack(
                name,
                {
                    "LmcMode": LoadMotorMode.ROAD_LOAD,
                    "VehicleMass": c.mass_kg,
                    "RoadGrade": c.grade_deg,
                    "ExtraLoadTorque": c.extra_load_nm,
                },
            )
        raise KeyError(f"the bench does not send {name}")

    @property
    def finished(self) -> bool:
        return self._finished

    def close(self) -> None:
        if self.recorder is not None:
            self.recorder.close()
