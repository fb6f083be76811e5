"""``bench run``'s outputs as a user meets them: run folders, whole files, clear errors.

Each test calls ``bench run`` as a subprocess, as a user or a CI job does.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

BENCH = [sys.executable, "-m", "bench.cli"]
SIM1_NONE = ["run", "--scenario", "sim1", "--strategy", "none", "--transport", "inproc"]


def _bench(
    *args: str, cwd: Path | None = None, timeout: float = 300
) -> subprocess.CompletedProcess[str]:
    return subprocess.run(  # noqa: PLW1510 - the return code is asserted
        [*BENCH, *args], capture_output=True, text=True, timeout=timeout, cwd=cwd
    )


def _error_lines(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if line.startswith("bench")]


def test_out_naming_a_file_is_one_line_and_exit_1(tmp_path: Path) -> None:
    target = tmp_path / "results.txt"
    target.write_text("kept\n")
    result = _bench(*SIM1_NONE, "--out", str(target), "--no-plots")
    assert result.returncode == 1, result.stderr
    assert "Traceback" not in result.stderr
    assert _error_lines(result.stderr) == [f"bench run: --out {target} is a file, not a folder"]
    assert target.read_text() == "kept\n"


def test_a_bus_that_cannot_open_writes_nothing(tmp_path: Path) -> None:
    # no such SocketCAN interface (and on a kernel without CAN, no AF_CAN at all)
    result = _bench(
        "run", "--scenario", "sim1", "--strategy", "none", "--transport", "socketcan",
        "--channel", "hevamtnone0", "--no-plots", cwd=tmp_path,
    )
    assert result.returncode == 1, result.stderr
    assert "Traceback" not in result.stderr
    (line,) = _error_lines(result.stderr)
    assert "hevamtnone0" in line or "SocketCAN" in line, line
    assert list(tmp_path.iterdir()) == []  # no runs/ folder, no report


def test_channel_without_a_bus_is_a_bad_argument(tmp_path: Path) -> None:
    result = _bench(*SIM1_NONE, "--channel", "239.74.163.9", cwd=tmp_path)
    assert result.returncode == 2
    assert _error_lines(result.stderr) == [
        "bench run: --channel and --port need a bus: --transport udp or socketcan"
    ]
    assert list(tmp_path.iterdir()) == []


def test_two_runs_started_together_get_their_own_folders(tmp_path: Path) -> None:
    procs = [
        subprocess.Popen(
            [*BENCH, *SIM1_NONE, "--no-plots", "--set", f"seed={seed}"],
            cwd=tmp_path,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        for seed in (1, 2)
    ]
    for proc in procs:
        _, err = proc.communicate(timeout=300)
        assert proc.returncode == 0, err
    folders = sorted(p for p in (tmp_path / "runs").iterdir() if p.name != "latest")
    assert len(folders) == 2
    seeds = sorted(
        json.loads((f / "metrics.json").read_text())["runs"][0]["seed"] for f in folders
    )
    assert seeds == [1, 2]
    assert (tmp_path / "runs" / "latest").resolve() in [f.resolve() for f in folders]


@pytest.mark.skipif(
    os.geteuid() != 0 or shutil.which("mount") is None, reason="mounting a tmpfs needs root"
)
def test_a_full_disk_leaves_no_half_written_metrics(tmp_path: Path) -> None:
    disk = tmp_path / "small"
    disk.mkdir()
    mounted = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=64k", "tmpfs", str(disk)],
        capture_output=True,
        check=False,
    )
    if mounted.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {mounted.stderr.decode().strip()}")
    try:
        (disk / "metrics.json").write_text('{"version": 1, "runs": []}')
        result = _bench(*SIM1_NONE, "--out", str(disk), "--no-plots")
        assert result.returncode == 1, result.stderr
        assert "Traceback" not in result.stderr
        (line,) = _error_lines(result.stderr)
        assert "No space left on device" in line, line
        # the old metrics.json is whole (the new one could not be written)
        assert json.loads((disk / "metrics.json").read_text()) == {"version": 1, "runs": []}
        assert not [p for p in disk.iterdir() if p.name.endswith(".tmp")]
    finally:
        subprocess.run(["umount", str(disk)], check=False)
