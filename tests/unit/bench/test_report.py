"""The report's tables say which window each figure comes from; the plots draw them."""

from __future__ import annotations

import json
from pathlib import Path

from bench.metrics import SETTLE_WINDOW_MS
from bench.plots import make_plots
from bench.recorder import Recorder
from bench.report import build_markdown
from dbc import database
from dbc.codec import Packer
from dbc.enums import FailReason

CONTRACT = database.load()
WHOLE = f"t0..t4+{SETTLE_WINDOW_MS} ms"


def _shift(completed: bool = True, abort: str | None = None) -> dict[str, object]:
    return {
        "from": 4, "to": 5, "t0_t1_ms": 44, "t1_t2_ms": 45, "t2_t3_ms": 35,
        "t3_t4_ms": 360 if completed else None, "engage_ms": 45,
        "total_ms": 484 if completed else None, "max_jerk": 8.018, "max_jerk_shift": -6.389,
        "settle_ms": SETTLE_WINDOW_MS, "friction_work_j": 11880.4,
        "friction_work_shift_j": 11693.9, "completed": completed, "abort": abort,
        "max_jerk_by_phase": {"unload": -6.389, "recovery": -3.86, "settle": 8.018},
    }


def _run(scenario: str, strategy: str, shifts: list[dict[str, object]]) -> dict[str, object]:
    return {
        "scenario": scenario, "strategy": strategy, "transport": "inproc",
        "clock": "lockstep", "seed": 0, "overrides": {}, "sim_time_s": 1.5,
        "wall_time_s": 0.4, "rtf": 3.8, "frames": 9863, "e2e_errors": 0, "timeouts": 0,
        "deadline_misses": 0, "valid": True, "shifts": shifts, "actuator": None,
    }


def test_every_jerk_and_friction_figure_names_its_window() -> None:
    metrics = {"version": 1, "runs": [
        _run("sim1", "imsr", [_shift()]),
        _run("bench-accel", "imsr", [_shift(), _shift(False, "PhaseTimeout")]),
    ]}
    text = build_markdown(metrics)
    assert f"| Maximum jerk, {WHOLE} (m/s^3) | 8.02 (-7.58) |" in text
    assert "| Maximum jerk, t0..t4 only (m/s^3) | -6.39 (-) |" in text
    assert f"| Friction work, {WHOLE} (J) | 11880.40 (-) |" in text
    assert "| Friction work, t0..t4 only (J) | 11693.90 (-) |" in text
    assert f"| settle (t4..t4+{SETTLE_WINDOW_MS} ms) | 8.02 |" in text
    assert "| recovery (t3e..t4) | -3.86 |" in text
    assert "| completed | yes | no: PhaseTimeout |" in text
    assert f"sim1 max jerk ({WHOLE}), imsr vs none" in text


def test_plots_of_a_completed_and_an_aborted_shift(tmp_path: Path) -> None:
    # two shifts: completed (t4 = 1340 ms), then a recovery time-out (idle at 3900 ms)
    logs = tmp_path / "logs"
    logs.mkdir()
    recorder = Recorder(logs / "bench-accel-imsr.blf", CONTRACT)
    tcu, plant = Packer(CONTRACT, "TCU"), Packer(CONTRACT, "PLANT")
    stat = {s.name: 0.0 for s in CONTRACT.message("TCU_STAT").message.signals
            if s.name not in ("Counter", "CRC")}
    stat.update(TcuShiftNumber=1, TcuSourceGear=4, TcuTargetGear=5)
    changes: dict[int, dict[str, float]] = {
        1000: {"TcuPhase": 1}, 1060: {"TcuPhase": 2}, 1120: {"TcuPhase": 3},
        1170: {"TcuPhase": 4}, 1200: {"TcuPhase": 5}, 1340: {"TcuPhase": 0},
        2000: {"TcuPhase": 1, "TcuShiftNumber": 2, "TcuSourceGear": 5, "TcuTargetGear": 6},
        2060: {"TcuPhase": 2}, 2120: {"TcuPhase": 3}, 2170: {"TcuPhase": 4},
        2400: {"TcuPhase": 5},
        3900: {"TcuPhase": 0, "TcuFailReason": FailReason.PHASE_TIMEOUT,
               "TcuFltShiftAborted": 1},
    }
    for tick in range(4100):
        accel = 0.3 if 1340 < tick < 1500 else 0.0
        daq = {"VehicleAccel": accel, "ClutchSlipSpeed": 0.0, "ClutchTorque": 0.0,
               "PlantFltAddressConflict": 0}
        recorder.record(plant.pack("DAQ", daq), tick - 1)
        if tick in changes or tick % 10 == 0:
            stat.update(changes.get(tick, {}))
            recorder.record(tcu.pack("TCU_STAT", stat), tick)
    recorder.close()
    metrics = {"version": 1, "runs": [_run("bench-accel", "imsr", [])]}
    (tmp_path / "metrics.json").write_text(json.dumps(metrics))
    paths = make_plots(tmp_path, metrics)
    names = sorted(p.name for p in paths)
    assert names == ["bench-accel-imsr-shifts.png", "bench-accel-imsr.png"]
    assert all(p.stat().st_size > 10_000 for p in paths)


def test_an_invalid_run_is_listed_with_its_reasons() -> None:
    bad = _run("upshift-2-3", "imsr", [])
    bad["valid"] = False
    bad["invalid_reasons"] = ["scenario unfinished: the shift 2->3 requested at 2 s was "
                              "not made by the run's 30 s time-out", "1 e2e error"]
    metrics = {"version": 1, "runs": [_run("sim1", "none", [_shift()]), bad]}
    text = build_markdown(metrics)
    assert "### Invalid runs (the verdict's reasons)" in text
    assert ("- upshift-2-3 / imsr: scenario unfinished: the shift 2->3 requested at 2 s "
            "was not made by the run's 30 s time-out; 1 e2e error") in text
    assert "sim1 / none" not in text  # a valid run is not listed
    good = {"version": 1, "runs": [_run("sim1", "none", [_shift()])]}
    assert "Invalid runs" not in build_markdown(good)
