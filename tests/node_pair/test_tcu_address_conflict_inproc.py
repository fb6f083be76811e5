"""A second controller under the TCU's address, in process (J1939-81 address conflict,
no address claim): the real TCU goes to its safe state, the bench ends the run at once,
the verdict names the TCU and 0x03; the safe state is left only once the conflict has
been gone for the fault hold time."""

from __future__ import annotations

import can

from bench.node import BenchNode
from bench.scenarios import build
from bench.verdict import RunFacts, invalid_reasons
from dbc import database
from dbc.codec import Decoded, Packer
from dbc.enums import FailReason, Phase
from dbc.runtime import CanNode, Node, run_inproc
from plant_node.config import PlantConfig
from plant_node.node import PlantNode
from tcu.node import FAULT_HOLD_MS, TcuNode
from tcu.sequencer import SHIFT_PHASES

CONTRACT = database.load()


class Spy(CanNode):
    """Records every TCU_STAT heard: (time, phase, fault bit, fail reason)."""

    def __init__(self) -> None:
        super().__init__(CONTRACT, ["BMS"], ["TCU_STAT"])
        self.status: list[tuple[int, int, int, int]] = []

    def on_message(self, frame: Decoded, now_ms: int) -> None:
        s = frame.signals
        self.status.append(
            (now_ms, int(s["TcuPhase"]), int(s["TcuFltAddressConflict"]), int(s["TcuFailReason"]))
        )

    def step(self, tick: int) -> list[can.Message]:
        return []


def test_a_second_tcu_beside_the_real_one_ends_the_run_with_the_tcu_in_its_safe_state() -> None:
    scenario = build("bench-accel", {})
    plant = PlantNode(CONTRACT, config=PlantConfig.from_overrides(scenario.plant_settings()))
    tcu, second = TcuNode(CONTRACT, "none"), TcuNode(CONTRACT, "none")
    bench = BenchNode(CONTRACT, scenario, None)
    participants: list[tuple[Node, int]] = [(tcu, 1), (bench, bench.period_ms), (second, 1)]
    stats = run_inproc(CONTRACT, plant, participants)
    assert tcu.outputs.phase is Phase.SAFE_STATE
    assert tcu.outputs.fail_reason is FailReason.ADDRESS_CONFLICT
    assert tcu.outputs.faults.address_conflict and tcu.safe_state_entries == 1
    assert bench.conflict == "TCU"
    # ended at the bench's first step after the TCU said so: a few tens of ms, not the
    # scenario's seconds
    assert stats["PLANT"].ticks <= 2 * bench.period_ms
    bus = {"TCU": tcu.bus_report(), "PLANT": plant.bus_report(), "BENCH": bench.bus_report()}
    assert bus["TCU"].address_conflicts and bus["TCU"].address_conflicts > 0
    reasons = invalid_reasons(RunFacts(bus, expected_nodes=("TCU", "PLANT", "BENCH")))
    conflict = [r for r in reasons if r.startswith("TCU (0x03) saw ")]
    assert len(conflict) == 1 and "address conflict" in conflict[0], reasons


class Spoofer(CanNode):
    """A second controller: sends TSC1 under the TCU's address, once the real TCU is in
    a shift phase, every 10 ms for ``burst_ms``."""

    def __init__(self, victim: TcuNode, burst_ms: int) -> None:
        super().__init__(CONTRACT, ["BMS"], [])
        self.victim, self.burst_ms = victim, burst_ms
        self.as_tcu = Packer(CONTRACT, "TCU")
        self.first_ms: int | None = None
        self.last_ms: int | None = None
        self.phase_hit: Phase | None = None

    def on_message(self, frame: Decoded, now_ms: int) -> None:
        del frame, now_ms

    def step(self, tick: int) -> list[can.Message]:
        if self.first_ms is None:
            if self.victim.outputs.phase not in SHIFT_PHASES:
                return []
            self.first_ms, self.phase_hit = tick, self.victim.outputs.phase
        if tick > self.first_ms + self.burst_ms or (tick - self.first_ms) % 10:
            return []
        self.last_ms = tick
        torque = {"EngOverrideCtrlMode": 2, "EngRqedSpeedCtrlConditions": 0,
                  "OverrideCtrlModePriority": 1, "EngRqedSpeed_SpeedLimit": 0.0,
                  "EngRqedTorque_TorqueLimit": 50.0, "TSC1TransRate": 7,
                  "TSC1CtrlPurpose": 31, "EngRqedTorqueFrac": 0.0}
        return [self.as_tcu.pack("TSC1", torque)]


class BenchGoingOn(BenchNode):
    """A bench that does not end the run on a conflict: to watch the TCU resume."""

    def _address_conflict(self) -> str | None:
        return None


def test_mid_shift_a_second_controller_aborts_to_the_safe_state_until_it_is_gone() -> None:
    scenario = build("sim2-heavy", {"timeout_s": 4.0})
    plant = PlantNode(CONTRACT, config=PlantConfig.from_overrides(scenario.plant_settings()))
    tcu = TcuNode(CONTRACT, "pid")
    spoofer, spy = Spoofer(tcu, burst_ms=200), Spy()
    bench = BenchGoingOn(CONTRACT, scenario, None)
    run_inproc(CONTRACT, plant, [(tcu, 1), (bench, 50), (spoofer, 1), (spy, 1)])
    assert spoofer.phase_hit in SHIFT_PHASES and spoofer.first_ms is not None
    assert spoofer.last_ms is not None
    first, last = spoofer.first_ms, spoofer.last_ms
    aborted = tcu.core.shift_log[0]
    assert not aborted.completed and aborted.reason is FailReason.ADDRESS_CONFLICT
    assert first <= aborted.end_ms <= first + 2  # at once
    held = [p for t, p, _, _ in spy.status if first + 2 <= t <= last + FAULT_HOLD_MS]
    assert held and all(p == Phase.SAFE_STATE for p in held)
    flagged = [f for t, _, f, _ in spy.status if first + 2 <= t <= last + FAULT_HOLD_MS]
    assert all(f == 1 for f in flagged)
    assert any(r == FailReason.ADDRESS_CONFLICT for _, _, _, r in spy.status)
    # it resumes once the conflict has been gone for the hold time (feedback was valid
    # all along), and the shift is done again
    resumed = next(t for t, p, _, _ in spy.status if t > first + 2 and p != Phase.SAFE_STATE)
    assert last + FAULT_HOLD_MS < resumed <= last + FAULT_HOLD_MS + 20
    assert all(f == 0 for t, _, f, _ in spy.status if t > last + FAULT_HOLD_MS + 1)
    assert tcu.core.shift_log[-1].completed and plant.plant.measurements().engaged_gear == 5
