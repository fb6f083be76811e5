"""``bench run --progress``: the bar counts simulated seconds, on stderr only."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path


def test_progress_shows_simulated_seconds_of_an_inproc_run(tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = subprocess.run(  # noqa: PLW1510 - the return code is asserted
        [sys.executable, "-m", "bench.cli", "run", "--scenario", "sim1", "--strategy", "none",
         "--transport", "inproc", "--no-plots", "--progress", "--out", str(out)],
        capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    updates = [u for u in proc.stderr.replace("\r", "\n").splitlines() if "s simulated" in u]
    assert updates, proc.stderr
    # the run being done, and seconds simulated of the scenario's expected 2.0 s
    assert all(u.startswith("1/1 sim1 none:") for u in updates), updates
    assert any("/2.0 s simulated" in u for u in updates), updates
    # the bar ends full at the run's own length
    sim_time = json.loads((out / "metrics.json").read_text())["runs"][0]["sim_time_s"]
    assert f"{sim_time:.1f}/{sim_time:.1f} s simulated" in updates[-1], updates
    # a display only: nothing of it in stdout, the metrics or the report
    assert "simulated [" not in proc.stdout
    assert "s simulated" not in (out / "metrics.json").read_text()
    assert "s simulated" not in (out / "report.md").read_text()
