"""``bench run --daq-channel``: the DAQ stream on a second bus, one log, the same figures.

A sim1 run over udp in lockstep with the DAQ stream on its own multicast group and
port gives the shift figures of the same run on one bus (the DAQ channel is stamped
from its own SIM_SYNC copies, so its frames land on the ticks they belong to); its
log holds the DAQ frames on channel 1 only, and ``bench busload`` reports each
channel. The refusals are one line each, before anything is written.
"""

from __future__ import annotations

import collections
import json
import subprocess
import sys
from pathlib import Path

import can
import pytest

from dbc import database
from dbc.j1939 import pgn

BENCH = [sys.executable, "-m", "bench.cli"]


def _bench(*args: str, timeout: float = 300) -> subprocess.CompletedProcess[str]:
    return subprocess.run(  # noqa: PLW1510 - the return code is asserted
        [*BENCH, *args], capture_output=True, text=True, timeout=timeout
    )


def _run(folder: Path) -> dict[str, object]:
    runs = json.loads((folder / "metrics.json").read_text())["runs"]
    assert len(runs) == 1
    return dict(runs[0])


@pytest.mark.udp
def test_sim1_with_a_daq_channel_gives_the_one_channel_figures(
    udp_endpoint: tuple[str, int], tmp_path: Path
) -> None:
    group, _ = udp_endpoint
    common = ["run", "--scenario", "sim1", "--strategy", "imsr", "--no-plots"]
    one = _bench(*common, "--out", str(tmp_path / "one"))
    assert one.returncode == 0, one.stderr
    two = _bench(*common, "--out", str(tmp_path / "two"), "--daq-channel", group)
    assert two.returncode == 0, two.stderr
    assert f"DAQ channel udp_multicast {group}:" in two.stderr
    a, b = _run(tmp_path / "one"), _run(tmp_path / "two")
    assert b["valid"], b["invalid_reasons"]
    assert b["e2e_errors"] == 0
    # the same shift to the ms and the same jerk and friction work: DAQ stamped right
    assert b["shifts"] == a["shifts"]
    assert b["sim_time_s"] == a["sim_time_s"]
    shift = a["shifts"][0]  # type: ignore[index]
    assert shift["completed"] and shift["total_ms"] > 0

    contract = database.load()
    daq_pgn, sync_pgn = contract.message("DAQ").pgn, contract.message("SIM_SYNC").pgn
    counts: dict[int, collections.Counter[int]] = collections.defaultdict(collections.Counter)
    with can.LogReader(str(tmp_path / "two" / "logs" / "sim1-imsr.blf")) as reader:
        for msg in reader:
            counts[msg.channel][pgn(msg.arbitration_id)] += 1
    assert set(counts) == {0, 1}
    # DAQ only on channel 1, beside the SIM_SYNC copies; every tick's DAQ frame there
    assert set(counts[1]) == {daq_pgn, sync_pgn}
    assert daq_pgn not in counts[0]
    ticks = round(float(b["sim_time_s"]) * 1000)  # type: ignore[arg-type]
    assert counts[1][daq_pgn] == ticks
    assert counts[1][sync_pgn] == counts[0][sync_pgn]  # a copy of each SIM_SYNC
    # b's log holds one more frame per SIM_SYNC than a's (its copy), nothing else
    assert int(b["frames"]) - int(a["frames"]) == counts[1][sync_pgn]  # type: ignore[call-overload]

    load = _bench("busload", str(tmp_path / "two" / "logs" / "sim1-imsr.blf"))
    assert load.returncode == 0, load.stderr
    lines = load.stdout.splitlines()
    control = next(ln for ln in lines if ln.startswith("channel 0 (control): "))
    daq = next(ln for ln in lines if ln.startswith("channel 1 (DAQ): "))
    bare = lines[lines.index(control) + 1]
    assert "without SIM_SYNC/SIM_ACK" in bare
    # a real bus carries no SIM frames: the control traffic alone is under 60 %
    assert float(bare.split("mean ")[1].split(" %")[0]) < 60.0
    assert 15.0 < float(daq.split("mean ")[1].split(" %")[0]) < 33.0

    exported = _bench(
        "log-export", str(tmp_path / "two" / "logs" / "sim1-imsr.blf"), "--out", str(tmp_path)
    )
    assert exported.returncode == 0, exported.stderr
    candump = (tmp_path / "sim1-imsr.log").read_text().splitlines()
    by_channel = collections.Counter(line.split()[1] for line in candump)
    assert by_channel == {"can0": sum(counts[0].values()), "can1": sum(counts[1].values())}
    assert all(
        line.split()[1] == "can1" for line in candump if line.split()[2].startswith("18FF8096")
    )


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--transport", "inproc", "--daq-channel", "239.74.163.9"], "--daq-channel needs a bus"),
        (["--daq-port", "5000"], "--daq-port needs --daq-channel"),
        (
            ["--channel", "239.74.163.9", "--port", "5000", "--daq-channel", "239.74.163.10",
             "--daq-port", "5000"],
            "the control bus's port",
        ),
        (
            ["--transport", "socketcan", "--channel", "vcan0", "--daq-channel", "vcan0"],
            "is the control bus itself",
        ),
        (
            ["--transport", "socketcan", "--daq-channel", "vcan1", "--daq-port", "5"],
            "--daq-port is for udp_multicast",
        ),
    ],
)
def test_bad_daq_channel_is_one_line_and_exit_2(
    args: list[str], message: str, tmp_path: Path
) -> None:
    out = tmp_path / "out"
    result = _bench("run", "--scenario", "sim1", "--out", str(out), *args, timeout=60)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and message in lines[0], result.stderr
    assert not out.exists()
