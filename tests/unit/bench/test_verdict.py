"""The verdict rules, table-style: each fact that makes a run invalid, and those that do not."""

from __future__ import annotations

import pytest

from bench.verdict import RunFacts, invalid_reasons
from dbc.runtime import BusReport

CLEAN = {"TCU": BusReport(), "PLANT": BusReport(), "BENCH": BusReport()}
DONE = ({"from": 4, "to": 5, "completed": True, "abort": None},)


def _with(node: str, account: BusReport) -> dict[str, BusReport]:
    return {**CLEAN, node: account}


@pytest.mark.parametrize(
    ("facts", "reasons"),
    [
        (RunFacts(CLEAN, DONE), []),
        # counted, not invalidating: a shared bus has other nodes
        (RunFacts(_with("TCU", BusReport(rejected={"unknown_id": 9, "foreign_source": 3})), DONE),
         []),
        (RunFacts(_with("TCU", BusReport(rejected={"wrong_dlc": 874})), DONE),
         ["TCU dropped 874 frames it consumes (874 wrong_dlc)"]),
        (RunFacts(_with("PLANT", BusReport(rejected={"counter_skipped": 2, "bad_checksum": 1,
                                                    "unknown_id": 5})), DONE),
         ["PLANT dropped 3 frames it consumes (1 bad_checksum, 2 counter_skipped)"]),
        (RunFacts(_with("TCU", BusReport(timeouts={"EEC1": 1, "MG1_STAT": 0})), DONE),
         ["TCU timeouts: 1 EEC1"]),
        (RunFacts(_with("TCU", BusReport(safe_state_entries=1)), DONE),
         ["TCU entered its safe state 1 times"]),
        (RunFacts(_with("BENCH", BusReport(address_conflicts=3)), DONE),
         ["BENCH saw 3 frames under its own source address that it did not send "
          "(address conflict)"]),
        (RunFacts(CLEAN, ({"from": 2, "to": 3, "completed": False, "abort": "PhaseTimeout"},)),
         ["shift 2->3 not completed (PhaseTimeout)"]),
        (RunFacts(CLEAN, DONE, realtime=True, deadline_misses=37, miss_budget=0),
         ["37 deadline misses, over the budget of 0"]),
        (RunFacts(CLEAN, DONE, realtime=True, deadline_misses=3, miss_budget=5), []),
        # lockstep runs have no deadlines
        (RunFacts(CLEAN, DONE, realtime=False, deadline_misses=3, miss_budget=0), []),
        (RunFacts(CLEAN, DONE, error="TCU went silent at tick 812"),
         ["error: TCU went silent at tick 812"]),
        (RunFacts(CLEAN, DONE, interrupted=True), ["interrupted before its end"]),
        (RunFacts({"BENCH": BusReport()}, DONE, expected_nodes=("TCU", "PLANT", "BENCH")),
         ["TCU did not report its bus counters", "PLANT did not report its bus counters"]),
    ],
)
def test_invalid_reasons(facts: RunFacts, reasons: list[str]) -> None:
    assert invalid_reasons(facts) == reasons


def test_bus_account_round_trips_through_json() -> None:
    account = BusReport(rejected={"wrong_dlc": 2}, timeouts={"EEC1": 1}, safe_state_entries=1)
    assert BusReport.from_json(account.as_json()) == account
    assert "address_conflicts" not in account.as_json()  # absent, not a 0 nobody counted
    assert BusReport(timeouts={"EEC1": 0}).as_json()["timeouts"] == {}  # non-zero only
    counted = BusReport(address_conflicts=0)
    assert BusReport.from_json(counted.as_json()) == counted
