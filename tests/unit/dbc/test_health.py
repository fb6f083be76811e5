"""Message health with injected time (no clock is read)."""

from __future__ import annotations

import pytest

from dbc.health import TIMEOUT_FLOOR_MS, MessageHealth, timeout_ms


@pytest.mark.parametrize(
    ("cycle", "expected"),
    [(1, 1 + TIMEOUT_FLOOR_MS), (5, 15), (10, 30), (100, 300)],
)
def test_timeout_is_a_small_multiple_of_the_cycle(cycle: int, expected: int) -> None:
    assert timeout_ms(cycle) == expected


def test_never_seen_is_missing_but_not_a_timeout() -> None:
    health = MessageHealth({"EEC1": 10})
    assert health.check(0) == ("EEC1",)
    assert not health.valid(1000)
    assert health.timeouts["EEC1"] == 0


def test_alive_until_the_timeout_then_one_timeout_per_loss() -> None:
    health = MessageHealth({"EEC1": 10, "SAC_CMD": 1})
    health.seen("EEC1", 100)
    health.seen("SAC_CMD", 100)
    assert health.valid(106)  # SAC_CMD timeout is 6 ms
    assert health.check(107) == ("SAC_CMD",)
    assert health.check(130) == ("SAC_CMD",)  # EEC1 still alive at exactly 30 ms
    assert health.check(131) == ("EEC1", "SAC_CMD")
    assert health.check(500) == ("EEC1", "SAC_CMD")
    assert health.timeouts == {"EEC1": 1, "SAC_CMD": 1}  # counted once per loss
    health.seen("SAC_CMD", 501)
    assert health.check(502) == ("EEC1",)
    assert health.check(600) == ("EEC1", "SAC_CMD")
    assert health.timeouts["SAC_CMD"] == 2  # a second loss after it came back


def test_override_and_subset() -> None:
    health = MessageHealth({"EEC1": 10, "TC1": 50}, timeouts_ms={"TC1": 500})
    health.seen("TC1", 0)
    assert health.valid(500, ["TC1"])
    assert not health.valid(501, ["TC1"])
    with pytest.raises(KeyError):
        MessageHealth({"EEC1": 10}, timeouts_ms={"TC1": 5})
