"""A planned slow unload is not a fault: on sim2-heavy at 9 t on +8 deg (1470 Nm in
4th) imsr's jerk bound plans an unload of about half a second, longer than the
sequencer's fixed 400 ms time-out, which aborted the shift (the robustness grid's one
invalid run). The unload controller states its plan and the sequencer's time-out
follows it (plan + margin), so the shift completes; the fixed time-out still holds for
a controller without a plan (pid here), whose unload is short anyway."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from bench import cli
from tcu.params import SequencerParams


def _run(out: Path, strategy: str) -> dict[str, Any]:
    assert cli.main(["run", "--scenario", "sim2-heavy", "--strategy", strategy,
                     "--transport", "inproc", "--no-plots", "--out", str(out),
                     "--set", "mass_kg=9000", "--set", "grade_deg=8"]) in (0, 3)
    run: dict[str, Any] = json.loads((out / "metrics.json").read_text())["runs"][0]
    return run


def test_a_light_trucks_jerk_bounded_unload_outlasts_the_fixed_time_out(tmp_path: Path) -> None:
    p = SequencerParams()
    imsr = _run(tmp_path / "imsr", "imsr")
    assert imsr["valid"], imsr.get("invalid_reasons")
    (shift,) = imsr["shifts"]
    assert shift["completed"]
    # the unload was longer than the fixed time-out and within plan + margin
    assert p.unload_timeout_ms < shift["t0_t1_ms"] < p.planned_timeout_max_ms
    pid = _run(tmp_path / "pid", "pid")
    (pid_shift,) = pid["shifts"]
    assert pid_shift["completed"] and pid_shift["t0_t1_ms"] < p.unload_timeout_ms


def test_an_overrun_release_is_planned_too(tmp_path: Path) -> None:
    """upshift-2-3 on a 9 t truck on -4 deg requested at 1 s: the engine still drives
    at t0 and drags once its envelope has ended (the 800 Nm have taken the truck to
    the governor), and the unload's release in overrun lets the clutch go at the 9 t
    jerk rate after the EM's short envelope. Its plan is then the time to the release
    plus the release (414 ms here); with the envelope alone the sequencer timed the
    unload out at 400 ms. (The case this test was written on, 0 deg requested at 2 s,
    no longer releases: the engine drives nothing at t0 there, so its clutch opens at
    once, ``TorqueUnloadMpc``'s open at t0.)"""
    p = SequencerParams()
    assert cli.main(["run", "--scenario", "upshift-2-3", "--strategy", "imsr",
                     "--transport", "inproc", "--no-plots", "--out", str(tmp_path),
                     "--set", "mass_kg=9000", "--set", "grade_deg=-4",
                     "--set", "request_ms=1000"]) in (0, 3)
    run = json.loads((tmp_path / "metrics.json").read_text())["runs"][0]
    assert run["valid"], run.get("invalid_reasons")
    (shift,) = run["shifts"]
    assert shift["completed"]
    assert p.unload_timeout_ms < shift["t0_t1_ms"] < p.planned_timeout_max_ms
