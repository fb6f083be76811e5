"""The bench controller as a CAN node: drives a scenario, records the bus.

Sends BENCH_CTRL (run state, drive mode, pedal, driver torque demand), TC1
(requested gear) and LMC_CMD (vehicle mass, grade, extra load) at their DBC
cycle times, from the scenario's commands; reads ETC2, TCU_STAT, EMT_SENS2 and
LMC_STAT to steer the scenario; records every frame heard and sent.
"""

from __future__ import annotations

import can

from bench.recorder import Recorder
from bench.scenarios import BenchCommand, Observation, Scenario
from dbc.codec import Decoded
from dbc.database import Contract
from dbc.enums import (
    DisengageRequest,
    InhibitRequest,
    LoadMotorMode,
    LockupDisableRequest,
    RunState,
)
from dbc.runtime import CanNode

CONSUMES = ("ETC2", "TCU_STAT", "EMT_SENS2", "LMC_STAT")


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

    def receive(self, msg: can.Message, now_ms: int) -> None:
        if self.recorder is not None:
            self.recorder.record(msg, now_ms)
        super().receive(msg, now_ms)

    def on_message(self, frame: Decoded, now_ms: int) -> None:
        s = frame.signals
        if frame.name == "ETC2":
            self._obs["current_gear"] = s["TransCurrentGear"]
        elif frame.name == "TCU_STAT":
            self._obs["tcu_phase"] = s["TcuPhase"]
            self._obs["shift_number"] = s["TcuShiftNumber"]
            self._obs["fail_reason"] = s["TcuFailReason"]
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
        if not self._end_sent and self.origin_ms is not None:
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
                name,
                {
                    "BenchRunState": c.run_state,
                    "DriveModeReq": c.drive_mode,
                    "PedalPosition": c.pedal_pct,
                    "DriverTorqueDemand": c.driver_torque_nm,
                },
            )
        if name == "TC1":
            return self.pack(
                name,
                {
                    "TransGearShiftInhibitRequest": InhibitRequest.INHIBIT_DISABLED,
                    "TransTorqueConverterLockupDisableReq": LockupDisableRequest.DONT_CARE,
                    "DisengageDrivelineRequest": DisengageRequest.DISENGAGE
                    if c.disengage
                    else DisengageRequest.ALLOW_ENGAGEMENT,
                    "TransReverseGearShiftInhibitRequest": InhibitRequest.DONT_CARE,
                    "RequestedPercentClutchSlip": 0.0,
                    "TransRequestedGear": c.requested_gear,
                },
            )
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
