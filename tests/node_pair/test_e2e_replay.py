"""A replayed stream in process: stale frames of a recorded stream, interleaved with the
live ones under the same sender, make the stream INVALID within a few frames, its
message not alive, the receiver fall back as on a time-out, and the run invalid with
the stream named (dbc.e2e_state, docs/design.md section 10)."""

from __future__ import annotations

import can
import pytest

from bench.node import BenchNode
from bench.scenarios import build
from bench.verdict import RunFacts, invalid_reasons
from dbc import database
from dbc.runtime import CanNode, Node, run_inproc
from plant_node.config import PlantConfig
from plant_node.node import PlantNode
from tcu.node import TcuNode

CONTRACT = database.load()


class Replay(Node):
    """Wraps a node: records the frames of one message it hears, and from ``start_ms``
    to ``end_ms`` hands it, after each live frame of that message, the one recorded
    ``lag`` frames earlier (a replay at the stream's own pace)."""

    def __init__(
        self, inner: CanNode, message: str, lag: int, start_ms: int, end_ms: int
    ) -> None:
        self.inner = inner
        self.identities = inner.identities
        self.frame_id = CONTRACT.message(message).frame_id(
            CONTRACT.message(message).default_source
        )
        self.lag, self.start_ms, self.end_ms = lag, start_ms, end_ms
        self.recorded: list[can.Message] = []
        self.replayed = 0
        self.first_invalid_ms: int | None = None

    def receive(self, msg: can.Message, now_ms: int) -> None:
        self.inner.receive(msg, now_ms)
        if msg.arbitration_id != self.frame_id:
            return
        self.recorded.append(msg)
        if self.start_ms <= now_ms < self.end_ms and len(self.recorded) > self.lag:
            self.inner.receive(self.recorded[-1 - self.lag], now_ms)
            self.replayed += 1
            if self.first_invalid_ms is None and self.inner.parser.streams_invalid:
                self.first_invalid_ms = now_ms

    def step(self, tick: int) -> list[can.Message]:
        return self.inner.step(tick)

    @property
    def finished(self) -> bool:
        return self.inner.finished


#: lag in frames of the replayed stream: 16 repeats every counter (a duplicate), 14 and
#: 15 look like lost frames or the next frame to every other check, 1 and 8 jump
LAGS = (1, 8, 14, 15, 16)


@pytest.mark.parametrize("lag", LAGS)
def test_a_replayed_emt_sens2_stream_puts_the_tcu_in_its_safe_state(lag: int) -> None:
    scenario = build("sim1", {"timeout_s": 2.0})
    plant = PlantNode(CONTRACT, config=PlantConfig.from_overrides(scenario.plant_settings()))
    tcu = TcuNode(CONTRACT, "none")
    # the shift is requested at 500 ms; the replay runs mid-shift, 540..700 ms
    replay = Replay(tcu, "EMT_SENS2", lag, 540, 700)
    bench = BenchNode(CONTRACT, scenario, None)
    run_inproc(CONTRACT, plant, [(replay, 1), (bench, 50)])
    assert replay.replayed > 20
    # caught within a few frames (3 errors, at most one good frame between them: 6
    # frames of 5 ms, the replayed ones included)
    assert replay.first_invalid_ms is not None and replay.first_invalid_ms <= 540 + 30
    report = tcu.bus_report()
    assert report.streams_invalid == {"EMT_SENS2": 1}
    assert report.safe_state_entries >= 1  # the gearbox group went invalid mid-shift
    assert not report.timeouts  # an invalid stream is not counted as a time-out
    reasons = invalid_reasons(RunFacts({"TCU": report}))
    assert "TCU: EMT_SENS2 stream invalid 1 time (counter/checksum errors)" in reasons
    # after the replay the stream is valid again and the message alive
    assert tcu.parser.health.alive("EMT_SENS2", plant._tick - 1)


def test_a_replayed_sac_cmd_stream_disables_the_plants_shift_motor() -> None:
    scenario = build("sim1", {"timeout_s": 2.0})
    plant = PlantNode(CONTRACT, config=PlantConfig.from_overrides(scenario.plant_settings()))
    tcu = TcuNode(CONTRACT, "none")
    bench = BenchNode(CONTRACT, scenario, None)
    enabled_during: list[bool] = []

    class Watch(Node):
        """Steps the plant and notes, while the replay runs, whether the plant takes
        SAC_CMD at all (its fallback: bridge disabled)."""

        identities = plant.identities

        def __init__(self) -> None:
            self.replay = Replay(plant, "SAC_CMD", 8, 560, 640)

        def receive(self, msg: can.Message, now_ms: int) -> None:
            self.replay.receive(msg, now_ms)

        def step(self, tick: int) -> list[can.Message]:
            frames = plant.step(tick)
            if 580 <= tick < 640:
                enabled_during.append(plant.bus_inputs(tick).sac_cmd is not None)
            return frames

        @property
        def finished(self) -> bool:
            return plant.finished

    watch = Watch()
    run_inproc(CONTRACT, watch, [(tcu, 1), (bench, 50)])
    report = plant.bus_report()
    assert report.streams_invalid == {"SAC_CMD": 1}
    assert enabled_during and not any(enabled_during)  # fell back as on a time-out
    reasons = invalid_reasons(RunFacts({"PLANT": report}))
    assert "PLANT: SAC_CMD stream invalid 1 time (counter/checksum errors)" in reasons
