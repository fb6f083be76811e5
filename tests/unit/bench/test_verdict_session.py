"""The verdict on lockstep SIM frames of another session (docs/design.md section 4)."""

from __future__ import annotations

from bench.verdict import RunFacts, invalid_reasons
from dbc.runtime import BusReport


def test_a_refused_sim_frame_invalidates_the_run_naming_node_and_count() -> None:
    facts = RunFacts(
        bus={
            "TCU": BusReport(sim_refused={"foreign_session": 1}),
            "BENCH": BusReport(sim_refused={"foreign_session": 3}),
            "PLANT": BusReport(),
        }
    )
    assert invalid_reasons(facts) == [
        "BENCH refused 3 SIM frames of another session (a second run on the bus, or forged)",
        "TCU refused 1 SIM frame of another session (a second run on the bus, or forged)",
    ]


def test_sim_refused_travels_through_metrics_json() -> None:
    report = BusReport(sim_refused={"foreign_session": 2})
    assert report.as_json()["sim_refused"] == {"foreign_session": 2}
    assert BusReport.from_json(report.as_json()) == report
    assert BusReport().as_json()["sim_refused"] == {}
    assert BusReport.from_json({"rejected": {}, "timeouts": {}}).sim_refused == {}
