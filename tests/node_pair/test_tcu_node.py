"""The TCU node on the bus contract: signal mapping, command sources, feedback loss."""

from __future__ import annotations

import can
import pytest

from bench.node import BenchNode
from bench.scenarios import Settings, SingleShift
from dbc import database
from dbc.codec import Decoded, Reject
from dbc.enums import ClutchState, DriveMode, RunState
from dbc.runtime import CanNode, Node, run_inproc
from plant_node.config import PlantConfig
from plant_node.node import PlantNode
from tcu.node import TcuNode, inputs_from_bus, split_percent

CONTRACT = database.load()
REF = 2500.0


def test_inputs_from_bus_maps_signals_and_health() -> None:
    latest = {
        "EEC1": {
            "EngSpeed": 1200.0,
            "ActualEngPercentTorque": 40.0,
            "ActlEngPrcntTorqueHighRes": 0.125,
        },
        "CLU_STAT": {"CluForceActual": 1000.0, "CluCapacityActual": 31.4, "CluState": 2},
        "EMT_SENS2": {
            "InputShaftSpeed": 1500.0,
            "OutputShaftSpeed": 500.0,
            "SleevePosition": 8.0,
            "EngagedGear": 4,
        },
        "TC1": {
            "TransRequestedGear": 5,
            "TransGearShiftInhibitRequest": 0,
            "DisengageDrivelineRequest": 0,
        },
        "BENCH_CTRL": {"DriveModeReq": 1, "DriverTorqueDemand": 800.0, "BenchRunState": 1},
    }
    alive = dict.fromkeys(["EEC1", "CLU_STAT", "EMT_SENS2", "TC1", "BENCH_CTRL"], True)
    inputs = inputs_from_bus(latest, alive, REF)
    assert inputs.engine_torque_nm == pytest.approx(1003.125)
    assert inputs.clutch_state is ClutchState.LOCKED
    assert inputs.gear_code == 4 and inputs.requested_gear == 5
    assert inputs.drive_mode_request is DriveMode.HYBRID and inputs.run_state is RunState.RUN
    assert inputs.engine_valid and inputs.clutch_valid and inputs.gearbox_valid
    assert inputs.bench_valid
    assert not inputs.em_valid  # MG1_STAT and BMS_STAT never seen
    assert not inputs.actuator_valid
    lost = inputs_from_bus(latest, {**alive, "TC1": False}, REF)
    assert not lost.bench_valid


@pytest.mark.parametrize(
    ("torque", "parts"), [(0.0, (0.0, 0.0)), (1003.125, (40.0, 0.125)), (-100.0, (-4.0, 0.0))]
)
def test_tsc1_torque_split(torque: float, parts: tuple[float, float]) -> None:
    assert split_percent(torque, REF) == parts


class Rogue(CanNode):
    """A node at another source address (the load motor's) sending TC1: gear 5."""

    def __init__(self) -> None:
        super().__init__(CONTRACT, ["LMC"], [])

    def on_message(self, frame: Decoded, now_ms: int) -> None:
        del frame, now_ms

    def step(self, tick: int) -> list[can.Message]:
        if tick % 50:
            return []
        return [
            self.packers["LMC"].pack(
                "TC1",
                {
                    "TransGearShiftInhibitRequest": 0,
                    "TransTorqueConverterLockupDisableReq": 3,
                    "DisengageDrivelineRequest": 0,
                    "TransReverseGearShiftInhibitRequest": 3,
                    "RequestedPercentClutchSlip": 0.0,
                    "TransRequestedGear": 5,
                },
            )
        ]


class StatusProbe(CanNode):
    def __init__(self) -> None:
        super().__init__(CONTRACT, ["BMS"], ["TCU_STAT"])
        self.status: list[dict[str, float]] = []

    def on_message(self, frame: Decoded, now_ms: int) -> None:
        self.status.append(frame.signals)

    def step(self, tick: int) -> list[can.Message]:
        return []


def test_a_tc1_from_a_foreign_address_changes_nothing() -> None:
    settings = Settings(timeout_s=1.5)
    hold = SingleShift(
        settings,
        4,
        4,
        speed_kmh=30.0,
        engine_on=True,
        mode_before=DriveMode.HYBRID,
        mode_after=DriveMode.HYBRID,
    )
    plant = PlantNode(CONTRACT, config=PlantConfig.from_overrides(hold.plant_settings()))
    tcu = TcuNode(CONTRACT, "pid")
    bench = BenchNode(CONTRACT, hold, None)
    probe = StatusProbe()
    participants: list[tuple[Node, int]] = [(tcu, 1), (bench, 50), (Rogue(), 50), (probe, 1)]
    run_inproc(CONTRACT, plant, participants)
    assert tcu.parser.rejections[("TC1", Reject.FOREIGN_SOURCE)] >= 20
    assert all(s["TcuShiftNumber"] == 0 for s in probe.status)  # no shift was started
    assert plant.plant.measurements().engaged_gear == 4
    assert any(s["TcuFltForeignSource"] == 1 for s in probe.status)  # and it is reported


class Deaf(Node):
    """Wraps a node and drops the frames of some sender between two times."""

    def __init__(self, inner: TcuNode, source: int, start_ms: int, end_ms: int) -> None:
        self.inner = inner
        self.identities = inner.identities
        self.source, self.start_ms, self.end_ms = source, start_ms, end_ms

    def receive(self, msg: can.Message, now_ms: int) -> None:
        if msg.arbitration_id & 0xFF == self.source and self.start_ms <= now_ms < self.end_ms:
            return
        self.inner.receive(msg, now_ms)

    def step(self, tick: int) -> list[can.Message]:
        return self.inner.step(tick)


def test_feedback_lost_mid_shift_goes_to_the_safe_state_and_reports_it() -> None:
    from bench.scenarios import build

    scenario = build("sim2-heavy", {"timeout_s": 3.0, "request_ms": 500})
    plant = PlantNode(CONTRACT, config=PlantConfig.from_overrides(scenario.plant_settings()))
    tcu = TcuNode(CONTRACT, "pid")
    emt = CONTRACT.node_address["EMT"]
    # the shift is requested at 500 ms; the gearbox sensors go quiet from 540 to 1500 ms
    deaf = Deaf(tcu, emt, 540, 1500)
    probe = StatusProbe()
    phases: list[tuple[int, int, int]] = []

    class Spy(StatusProbe):
        def on_message(self, frame: Decoded, now_ms: int) -> None:
            phases.append(
                (
                    now_ms,
                    int(frame.signals["TcuPhase"]),
                    int(frame.signals["TcuFltFeedbackTimeout"]),
                )
            )

    run_inproc(
        CONTRACT,
        plant,
        [(deaf, 1), (BenchNode(CONTRACT, scenario, None), 50), (Spy(), 1), (probe, 1)],
    )
    during = [p for t, p, _ in phases if 600 <= t < 1500]
    assert during and all(p == 6 for p in during[-5:])  # SafeState while deaf
    assert any(f == 1 for t, _, f in phases if 600 <= t < 1500)  # fault reported
    # no engagement was attempted without speed feedback: the gearbox is not in 5th
    assert all(f == 0 for t, _, f in phases if t > 2500)  # the fault clears once back
    assert plant.plant.measurements().engaged_gear == 5  # and the shift is done again
    assert any(int(s["TcuShiftNumber"]) == 2 for s in probe.status)
