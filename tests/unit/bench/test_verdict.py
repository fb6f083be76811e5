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
        # frames lost on the way (counter steps within the max delta) are counted only
        (RunFacts(_with("PLANT", BusReport(frames_lost={"SAC_CMD": 4, "TSC1": 1})), DONE), []),
        # a stream that went INVALID (E2E state): named by node and message
        (RunFacts(_with("TCU", BusReport(rejected={"counter_skipped": 3},
                                         streams_invalid={"EMT_SENS2": 1, "TC1": 0})), DONE),
         ["TCU dropped 3 frames it consumes (3 counter_skipped)",
          "TCU: EMT_SENS2 stream invalid 1 time (counter/checksum errors)"]),
        (RunFacts(_with("PLANT", BusReport(streams_invalid={"SAC_CMD": 2, "TSC1": 1})), DONE),
         ["PLANT: SAC_CMD stream invalid 2 times (counter/checksum errors)",
          "PLANT: TSC1 stream invalid 1 time (counter/checksum errors)"]),
        (RunFacts(_with("TCU", BusReport(timeouts={"EEC1": 1, "MG1_STAT": 0})), DONE),
         ["TCU timeouts: 1 EEC1"]),
        (RunFacts(_with("TCU", BusReport(safe_state_entries=1)), DONE),
         ["TCU entered its safe state 1 times"]),
        (RunFacts(_with("BENCH", BusReport(address_conflicts=3)), DONE),
         ["BENCH (0xF9) saw 3 frames under its own source address that it did not send "
          "(address conflict: a second sender)"]),
        (RunFacts(_with("TCU", BusReport(address_conflicts=1204)), DONE),
         ["TCU (0x03) saw 1204 frames under its own source address that it did not send "
          "(address conflict: a second sender)"]),
        # the plant emulator sends as seven DBC nodes: any of their addresses
        (RunFacts(_with("PLANT", BusReport(address_conflicts=2)), DONE),
         ["PLANT (0x96, 0x00, 0x90, 0x91, 0x92, 0x93, 0x94) saw 2 frames under its own "
          "source addresses that it did not send (address conflict: a second sender)"]),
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
        # a requested shift the TCU refused, or never started: no shift entry at all
        (RunFacts(CLEAN, (), unfinished="the shift 2->3 requested at 2 s was not made by "
                  "the run's 30 s time-out"),
         ["scenario unfinished: the shift 2->3 requested at 2 s was not made by the run's "
          "30 s time-out"]),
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
    streams = BusReport(frames_lost={"SAC_CMD": 3}, streams_invalid={"EEC1": 1})
    assert BusReport.from_json(streams.as_json()) == streams
    assert BusReport(frames_lost={"TSC1": 0}).as_json()["frames_lost"] == {}
    # a report written before the stream figures existed reads as none
    old = {"rejected": {}, "timeouts": {}, "safe_state_entries": 0}
    assert BusReport.from_json(old) == BusReport()
    with pytest.raises(ValueError, match="streams_invalid"):
        BusReport.from_json({**old, "streams_invalid": {"EEC1": "one"}})
