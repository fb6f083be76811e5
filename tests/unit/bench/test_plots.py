"""The plots of a short real run are written: their names, one overview and one
per-shift figure per run, the strategies side by side once, PNGs with content."""

from __future__ import annotations

import json
import struct
import subprocess
import sys
from pathlib import Path

import pytest

from bench.plots import COMPARED

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"


def _png_size(path: Path) -> tuple[int, int]:
    """Width and height from the PNG's IHDR chunk (it must be a PNG)."""
    head = path.read_bytes()[:24]
    assert head[:8] == PNG_SIGNATURE, path.name
    assert head[12:16] == b"IHDR", path.name
    width, height = struct.unpack(">II", head[16:24])
    return int(width), int(height)


@pytest.mark.slow
def test_a_sim1_run_of_every_strategy_writes_its_plots(tmp_path: Path) -> None:
    out = tmp_path / "run"
    result = subprocess.run(  # noqa: PLW1510 - the return code is asserted
        [sys.executable, "-m", "bench.cli", "run", "--transport", "inproc", "--scenario",
         "sim1", "--strategy", "all", "--out", str(out)],
        capture_output=True, text=True, timeout=600,
    )
    assert result.returncode == 0, result.stderr
    runs = json.loads((out / "metrics.json").read_text())["runs"]
    strategies = [r["strategy"] for r in runs]
    assert sorted(strategies) == ["imsr", "none", "pid"]
    assert "sim1" in COMPARED

    written = sorted(p.name for p in (out / "plots").iterdir())
    per_run = [f"sim1-{s}{suffix}.png" for s in strategies for suffix in ("", "-shifts")]
    assert written == sorted([*per_run, "sim1-strategies.png"])
    for name in strategies:  # two figures per run: the overview and its shifts
        assert len([w for w in written if w.startswith(f"sim1-{name}")]) == 2
    for name in written:
        path = out / "plots" / name
        assert path.stat().st_size > 10_000, name
        width, height = _png_size(path)
        assert width > 300 and height > 300, (name, width, height)
    # one column per strategy, the shift figure one column for sim1's one shift
    assert _png_size(out / "plots" / "sim1-strategies.png")[0] > _png_size(
        out / "plots" / "sim1-none-shifts.png"
    )[0]
    report = (out / "report.md").read_text()
    for name in written:
        assert f"(plots/{name})" in report, name
