"""``bench busload``: the worst case per channel of each layout, a log per channel."""

from __future__ import annotations

from pathlib import Path

import can
import pytest

from bench.cli import main
from dbc import database

CONTRACT = database.load()


def _percent(line: str) -> tuple[float, float]:
    realtime, lockstep = line.split()[-5], line.split()[-2]
    return float(realtime), float(lockstep)


def test_worst_case_per_channel_without_a_log(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["busload"]) == 0
    lines = capsys.readouterr().out.splitlines()
    rows = {ln.split("  ")[0]: ln for ln in lines if ln.endswith(" %")}
    # the figures of docs/design.md section 3: 160-bit frames at 1 ms are 16 % each
    assert _percent(rows["control"]) == (51.9, 83.9)  # with TCU_VEH (100 ms, 0.16 %)
    assert _percent(rows["DAQ"]) == (16.00, 32.00)
    assert _percent(rows["one channel"]) == (67.9, 99.9)


def test_a_two_channel_log_is_reported_per_channel(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "two.blf"
    plant = CONTRACT.node_address["PLANT"]
    daq = CONTRACT.message("DAQ").frame_id(plant)
    sync = CONTRACT.message("SIM_SYNC").frame_id(plant)
    lmc = CONTRACT.message("LMC_STAT").frame_id(CONTRACT.node_address["LMC"])
    writer = can.Logger(str(path))
    for k in range(100):
        t = 1_797_000_000.0 + k / 1000
        for arbitration_id, channel in ((lmc, 0), (sync, 0), (daq, 1), (sync, 1)):
            writer.on_message_received(
                can.Message(timestamp=t, arbitration_id=arbitration_id, data=bytes(8),
                            channel=channel)
            )
    writer.stop()
    assert main(["busload", str(path)]) == 0
    out = capsys.readouterr().out
    assert "channel 0 (control)\n" in out and "channel 1 (DAQ)\n" in out
    lines = out.splitlines()
    control = lines.index(next(ln for ln in lines if ln.startswith("channel 0 (control): ")))
    assert "mean 32.00 %" in lines[control]  # LMC_STAT and SIM_SYNC every ms: 2 x 16 %
    assert "mean 16.00 %" in lines[control + 1]  # without the SIM frames
