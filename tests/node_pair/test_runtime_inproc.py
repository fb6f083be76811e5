"""The node runtime in process: schedule, ordering, determinism."""

from __future__ import annotations

import io

import can
import pytest
from demo_nodes import ScheduleNode

from dbc import database
from dbc.codec import Decoded
from dbc.database import SIM_MESSAGES
from dbc.runtime import CanNode, Schedule, default_participants, run_inproc

CONTRACT = database.load()


def test_participants_and_periods_from_the_dbc() -> None:
    # TCU sends SAC_CMD every 1 ms; the bench's fastest message is TC1 at 50 ms
    assert default_participants(CONTRACT) == {"TCU": 1, "BENCH": 50}
    assert CONTRACT.period_ms(["PLANT", "EMT"]) == 1


def test_schedule_due_ticks() -> None:
    schedule = Schedule(s for s in CONTRACT.sent_by("TCU") if s.name not in SIM_MESSAGES)
    assert schedule.due(1) == ("SAC_CMD",)
    due_0 = set(schedule.due(0))
    assert {"TSC1", "MG1_CMD", "CLU_CMD", "SAC_CMD", "ETC1", "ETC2", "TCU_STAT"} <= due_0
    assert "ETC2" not in schedule.due(10) and "ETC2" in schedule.due(100)
    assert set(schedule.due(5)) >= {"MG1_CMD", "CLU_CMD", "SAC_CMD"}
    assert "TSC1" not in schedule.due(5)


def _run(ticks: int) -> tuple[dict[str, str], list[ScheduleNode]]:
    logs = {role: io.StringIO() for role in ("plant", "tcu", "bench")}
    nodes = [ScheduleNode(CONTRACT, role, ticks, logs[role]) for role in logs]
    periods = default_participants(CONTRACT)
    run_inproc(CONTRACT, nodes[0], [(n, periods[n.identities[0]]) for n in nodes[1:]])
    return {role: log.getvalue() for role, log in logs.items()}, nodes


def test_every_message_sent_at_its_cycle_and_accepted() -> None:
    ticks = 1000
    logs, nodes = _run(ticks)
    sent: dict[str, int] = {}
    for text in logs.values():
        for line in text.splitlines():
            spec = CONTRACT.lookup(int(line.split()[1], 16))
            assert spec is not None
            sent[spec.name] = sent.get(spec.name, 0) + 1
    for name, spec in CONTRACT.messages.items():
        if name in ("SIM_SYNC", "SIM_ACK"):
            continue
        assert sent[name] == ticks // spec.cycle_ms, name  # closed form: ticks / cycle
    for node in nodes:
        assert node.parser.rejected_total == 0, (node.role, node.parser.rejections)
        assert node.parser.valid(ticks - 1), (node.role, node.parser.health.check(ticks - 1))


def test_inproc_is_deterministic() -> None:
    first, _ = _run(400)
    second, _ = _run(400)
    assert first == second
    assert all(first.values())


class _Probe(CanNode):
    """Records what it heard, and when, to check the delivery order."""

    def __init__(self, identity: str) -> None:
        super().__init__(CONTRACT, [identity], ["SAC_CMD", "EMT_SENS1", "SIM_SYNC"])
        self.heard: list[tuple[str, int]] = []
        self.stepped: list[int] = []

    def on_message(self, frame: Decoded, now_ms: int) -> None:
        self.heard.append((frame.name, now_ms))

    def step(self, tick: int) -> list[can.Message]:
        self.stepped.append(tick)
        return []


def test_delivery_order_and_time() -> None:
    master = ScheduleNode(CONTRACT, "plant", ticks=3)
    tcu = ScheduleNode(CONTRACT, "tcu")
    probe = _Probe("BENCH")
    run_inproc(CONTRACT, master, [(tcu, 1), (probe, 2)])
    # the plant's frames of tick k arrive while the participant is still at k-1,
    # the TCU's frames of tick k after every participant stepped at k
    assert ("EMT_SENS1", -1) in probe.heard and ("EMT_SENS1", 1) in probe.heard
    assert [t for n, t in probe.heard if n == "SAC_CMD"] == [0, 1, 2]
    assert probe.stepped == [0, 2]


@pytest.mark.parametrize("max_ticks", [1, 7])
def test_max_ticks(max_ticks: int) -> None:
    master = ScheduleNode(CONTRACT, "plant")
    stats = run_inproc(CONTRACT, master, [(ScheduleNode(CONTRACT, "tcu"), 1)], max_ticks=max_ticks)
    assert stats["PLANT"].ticks == max_ticks and stats["TCU"].steps == max_ticks
