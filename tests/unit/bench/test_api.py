"""bench.api: the figures of a run are those ``bench run`` writes; errors are typed."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from bench import api


@pytest.mark.slow
def test_sim1_none_gives_the_figures_bench_run_writes(tmp_path: Path) -> None:
    figures = api.run("sim1", strategy="none", out_dir=tmp_path / "api")
    cli = subprocess.run(  # noqa: PLW1510 - the return code is asserted
        [sys.executable, "-m", "bench.cli", "run", "--transport", "inproc", "--scenario",
         "sim1", "--strategy", "none", "--out", str(tmp_path / "cli"), "--no-plots"],
        capture_output=True, text=True, timeout=600,
    )
    assert cli.returncode == 0, cli.stderr
    (written,) = json.loads((tmp_path / "cli" / "metrics.json").read_text())["runs"]

    assert figures.valid and figures.invalid_reasons == ()
    assert (figures.scenario, figures.strategy) == ("sim1", "none")
    shift = figures.shift
    assert (shift.from_gear, shift.to_gear, shift.completed) == (4, 5, True)
    assert [api.Shift.from_json(s) for s in written["shifts"]] == [shift]
    assert figures.as_json()["shifts"] == written["shifts"]
    for key in ("frames", "e2e_errors", "timeouts", "deadline_misses", "seed", "sim_time_s"):
        assert getattr(figures, key) == written[key], key
    assert figures.settings == written["settings"]
    assert figures.log == tmp_path / "api" / "logs" / "sim1-none.blf" and figures.log.exists()


def test_a_bad_setting_raises_the_settings_error_before_anything_is_written(
    tmp_path: Path,
) -> None:
    out = tmp_path / "never"
    with pytest.raises(api.SettingsError, match=r"mass_kg=0: out of range") as info:
        api.run("sim1", strategy="none", settings={"mass_kg": 0}, out_dir=out)
    assert isinstance(info.value, api.BenchError) and isinstance(info.value, ValueError)
    assert "\n" not in str(info.value)
    with pytest.raises(api.SettingsError, match="unknown"):
        api.run("sim1", settings={"mass": 9200}, out_dir=out)
    with pytest.raises(api.SettingsError, match="unknown scenario 'sim9'"):
        api.run("sim9", out_dir=out)
    with pytest.raises(api.SettingsError, match="unknown strategy 'mpc'"):
        api.run("sim1", strategy="mpc", out_dir=out)
    with pytest.raises(api.SettingsError, match="inproc"):
        api.run("sim1", strategy="none", clock="realtime", out_dir=out)
    assert not out.exists()


def test_the_error_hierarchy() -> None:
    assert issubclass(api.InvalidRunError, api.BenchRunError)
    assert issubclass(api.BenchRunError, api.BenchError)
    assert issubclass(api.SettingsError, api.BenchError)
    assert not issubclass(api.BenchRunError, api.SettingsError)
    assert set(api.scenario_names()) >= {"sim1", "sim2-heavy", "bench-accel"}


def test_shift_from_json_keeps_missing_marks() -> None:
    item = {
        "from": 4, "to": 5, "t0_t1_ms": 54, "t1_t2_ms": None, "t2_t3_ms": None,
        "t3_t4_ms": None, "engage_ms": None, "total_ms": None, "max_jerk": -1.5,
        "max_jerk_shift": -1.5, "settle_ms": 0, "friction_work_j": 0.0,
        "friction_work_shift_j": 0.0, "completed": False, "abort": "feedback",
        "max_jerk_by_phase": {"unload": -1.5},
    }
    shift = api.Shift.from_json(item)
    assert shift.t1_t2_ms is None and shift.abort == "feedback" and not shift.completed
    assert shift.max_jerk_by_phase == {"unload": -1.5}
