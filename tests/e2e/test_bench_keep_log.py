"""A run without its BLF (RunSpec.keep_log=False, a sweep's row) gives the metrics of
the same run with it, and those are the metrics of the log written."""

from __future__ import annotations

from pathlib import Path

from bench import analysis, scenarios
from bench.logread import read_log
from bench.run import RunSpec, TcuLaunch, run_one
from dbc import database

VOLATILE = ("wall_time_s", "rtf", "date")


def test_a_run_without_its_log_gives_the_metrics_of_the_run_with_it(tmp_path: Path) -> None:
    kept_dir, skipped_dir = tmp_path / "kept", tmp_path / "skipped"
    # a scenario keeps state (it is a state machine): one each
    kept = run_one(RunSpec("sim1", scenarios.build("sim1", {}), TcuLaunch("imsr"), kept_dir,
                           session=4242))
    skipped = run_one(RunSpec("sim1", scenarios.build("sim1", {}), TcuLaunch("imsr"),
                              skipped_dir, session=4242, keep_log=False))
    assert kept.error is None and kept.valid and kept.shifts
    assert (kept_dir / kept.log).is_file()
    assert skipped.log == "" and not (skipped_dir / "logs").exists()
    a, b = kept.as_json(), skipped.as_json()
    for key in VOLATILE:
        a.pop(key), b.pop(key)
    assert a == b

    # and they are the metrics of the log on disk, read back by the same reader
    contract = database.load()
    log = read_log(kept_dir / kept.log, contract, analysis.ANALYSIS_MESSAGES)
    assert log.frames == kept.frames and sum(log.rejected.values()) == kept.e2e_errors
    settings = scenarios.build("sim1", {}).settings
    truth = (settings.mass_kg, settings.grade_deg)
    from_disk = [s.as_json() for s in analysis.shifts(log, contract, analysis.daq_trace(log),
                                                      truth)]
    assert from_disk == kept.shifts
