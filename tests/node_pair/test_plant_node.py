"""The plant node on the bus contract: signal mapping, command fallbacks."""

from __future__ import annotations

import can
import pytest

from dbc import database
from dbc.codec import Decoded, Parser
from dbc.enums import ClutchMode, EmMode, EngineOverrideMode
from dbc.runtime import CanNode, run_inproc
from plant_node.node import (
    BusInputs,
    PlantNode,
    commands_from_bus,
    percent_torque_nm,
    split_percent,
)

CONTRACT = database.load()
REF = 2500.0  # Nm, EngReferenceTorque of the DBC


def test_reference_torque_from_the_dbc() -> None:
    assert CONTRACT.reference_torque_nm() == REF


@pytest.mark.parametrize(
    ("torque", "whole", "frac"),
    [
        (1000.0, 40.0, 0.0),  # 40 %
        (1003.125, 40.0, 0.125),  # 40.125 %
        (2500.0, 100.0, 0.0),
        (-10.0, -1.0, 0.625),  # -0.4 % -> -0.375 %: the fraction is always added
        (0.0, 0.0, 0.0),
    ],
)
def test_j1939_percent_torque_split(torque: float, whole: float, frac: float) -> None:
    assert split_percent(torque, REF) == (whole, frac)
    assert percent_torque_nm(whole, frac, REF) == pytest.approx(torque, abs=REF * 0.00125 / 2)


def test_lost_commands_fall_back_to_the_ecu_safe_state() -> None:
    commands = commands_from_bus(BusInputs(None, None, None, None, None), REF)
    assert commands.engine_override_mode is EngineOverrideMode.NO_OVERRIDE
    assert commands.driver_demand_torque_nm == 0.0
    assert commands.em_mode is EmMode.OFF and commands.em_torque_request_nm == 0.0
    assert commands.clutch_mode is ClutchMode.OPEN and commands.clutch_force_request_n == 0.0
    assert not commands.shift_actuator_enable and commands.shift_motor_voltage_v == 0.0


def test_bus_commands_map_to_physical_commands() -> None:
    commands = commands_from_bus(
        BusInputs(
            tsc1={
                "EngOverrideCtrlMode": 2,
                "EngRqedTorque_TorqueLimit": 40.0,
                "EngRqedTorqueFrac": 0.125,
                "EngRqedSpeed_SpeedLimit": 1200.0,
            },
            mg1_cmd={"Mg1Mode": 1, "Mg1TorqueReq": -150.5, "Mg1SpeedReq": 0.0},
            clu_cmd={"CluMode": 2, "CluForceReq": 0.0, "CluCapacityReq": 800.0},
            sac_cmd={"SacMotorVoltage": -12.0, "SacEnable": 1, "SacRailSelect": 1},
            bench_ctrl={"PedalPosition": 50.0},
        ),
        REF,
    )
    assert commands.engine_override_mode is EngineOverrideMode.TORQUE_CONTROL
    assert commands.engine_torque_request_nm == pytest.approx(1003.125)
    assert commands.driver_demand_torque_nm == pytest.approx(1250.0)
    assert (commands.em_mode, commands.em_torque_request_nm) == (EmMode.TORQUE, -150.5)
    assert commands.clutch_mode is ClutchMode.CAPACITY_CONTROL
    assert commands.clutch_capacity_request_nm == 800.0
    assert commands.shift_motor_voltage_v == -12.0 and commands.shift_actuator_enable
    assert commands.shift_rail == 2  # SacRailSelect 1 = Rail3_4 = rail 2


class FakeTcu(CanNode):
    """Sends an EM torque request until ``stop_at``, then goes quiet."""

    def __init__(self, stop_at: int) -> None:
        super().__init__(CONTRACT, ["TCU"], ["MG1_STAT", "EEC1", "EMT_SENS2"])
        self.stop_at = stop_at
        self.heard: dict[str, list[tuple[int, dict[str, float]]]] = {}

    def on_message(self, frame: Decoded, now_ms: int) -> None:
        self.heard.setdefault(frame.name, []).append((now_ms, frame.signals))

    def step(self, tick: int) -> list[can.Message]:
        if tick >= self.stop_at or tick % 5:
            return []
        return [self.pack("MG1_CMD", {"Mg1Mode": 1, "Mg1TorqueReq": 200.0, "Mg1SpeedReq": 0.0})]


def test_em_command_timeout_turns_the_inverter_off_and_reports_it() -> None:
    plant = PlantNode(CONTRACT, max_ticks=400)
    tcu = FakeTcu(stop_at=200)
    run_inproc(CONTRACT, plant, [(tcu, 1)])
    stat = dict(tcu.heard["MG1_STAT"])
    assert stat[149]["Mg1TorqueActual"] == pytest.approx(200.0, abs=1.0)  # follows the request
    assert stat[149]["Mg1State"] == 2  # Active
    # MG1_CMD cycle 5 ms -> timeout 15 ms after the last frame (tick 195)
    last = stat[max(stat)]  # the frame of tick 395
    assert last["Mg1State"] == 3  # Fault (lost at 211 ms)
    assert abs(last["Mg1TorqueActual"]) < 1.0  # inverter off
    assert plant.command_losses["MG1_CMD"] == 1
    assert plant.parser.rejected_total == 0


def test_reported_values_decode_to_the_plant_state() -> None:
    plant = PlantNode(CONTRACT, max_ticks=50)
    listener = FakeTcu(stop_at=0)
    run_inproc(CONTRACT, plant, [(listener, 1)])
    m = plant.plant.measurements()
    _, eec1 = listener.heard["EEC1"][-1]
    assert eec1["EngSpeed"] == pytest.approx(m.engine_speed_rpm, abs=5.0)  # 10 ms old frame
    _, sens2 = listener.heard["EMT_SENS2"][-1]
    assert sens2["EngagedGear"] == m.engaged_gear == 4
    assert listener.parser.rejected_total == 0


def test_plant_ignores_a_tc1_spoofed_mg1_cmd_from_the_bench() -> None:
    parser = Parser(CONTRACT, ["MG1_CMD"], own_nodes=["PLANT"])
    from dbc.codec import Packer

    frame = Packer(CONTRACT, "BENCH").pack(
        "MG1_CMD", {"Mg1Mode": 1, "Mg1TorqueReq": 500.0, "Mg1SpeedReq": 0.0}
    )
    assert parser.parse(frame, 0) is None  # only the TCU may command the EM


@pytest.mark.parametrize(
    ("mass_kg", "grade_deg"), [(0.0, 0.0), (65535.0, 0.0), (25_000.0, 44.0)]
)
def test_a_load_command_the_model_refuses_is_dropped_and_counted(
    mass_kg: float, grade_deg: float
) -> None:
    """Inside the DBC's ranges, outside the model's: the node keeps its load, lives on,
    and counts the frame (it makes the run invalid)."""
    from dbc.codec import Packer
    from dbc.enums import LoadMotorMode

    plant = PlantNode(CONTRACT)
    bench = Packer(CONTRACT, "BENCH")

    def load(mass: float, grade: float) -> can.Message:
        return bench.pack("LMC_CMD", {"LmcMode": LoadMotorMode.ROAD_LOAD, "VehicleMass": mass,
                                      "RoadGrade": grade, "ExtraLoadTorque": 0.0})

    plant.receive(load(mass_kg, grade_deg), 0)
    plant.step(1)
    assert plant.bus_report().rejected == {"out_of_range": 1}
    plant.receive(load(9_200.0, 5.0), 100)  # a good one is still taken
    plant.step(101)
    assert plant.bus_report().rejected == {"out_of_range": 1}


def test_a_skipped_realtime_tick_is_integrated_not_lost() -> None:
    """A realtime loop that fell behind steps the plant at tick 40 after tick 10: the
    physics covers the 30 ms (30 steps of 1 ms with the commands of the bus), so the
    emulated truck stays on the wall clock. Without commands (no TCU) the plant coasts
    in 4th under its road load: the same state as 40 consecutive ticks."""
    consecutive, skipping = PlantNode(CONTRACT), PlantNode(CONTRACT)
    for tick in range(41):
        consecutive.step(tick)
    for tick in [*range(11), 40]:
        skipping.step(tick)
    a, b = consecutive.plant.measurements(), skipping.plant.measurements()
    assert a.time_s == pytest.approx(0.040)
    assert a.vehicle_speed_m_s != PlantNode(CONTRACT).plant.measurements().vehicle_speed_m_s
    assert b == a
