"""DBC-level inspection with the tools CAN engineers use, on a real udp run.

An outside listener (``python -m can.logger``) records a three-process
``bench-accel`` run; ``cantools decode`` (the command line, with the DBC)
must then find the gear sequence 1..8 in ETC2 and every shift phase in
TCU_STAT; the bench's own BLF, exported with ``bench log-export``, decodes the
same way.
"""

from __future__ import annotations

import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import can
import pytest

from dbc.database import DBC_PATH
from tests.support.signals import sigint_reaches_children

pytestmark = [pytest.mark.udp, pytest.mark.slow]

PY = sys.executable
J1939_PGN_MASK = "0x03FFFF00"  # match by PGN, whatever the sender's address


def _can_tool(module: str, group: str, port: int, *args: str) -> list[str]:
    """The command line of one of python-can's tools (``can.logger``, ``can.player``)
    on the test's udp_multicast bus, classic CAN frames."""
    return [PY, "-m", module, "-i", "udp_multicast", "-c", group,
            "--bus-kwargs", f"port={port}", "fd=False", *args]


def _decode(log: Path) -> list[str]:
    with log.open() as stdin:
        out = subprocess.run(  # noqa: PLW1510 - the return code is asserted
            [
                PY,
                "-m",
                "cantools",
                "decode",
                "--single-line",
                "--no-decode-choices",
                "--frame-id-mask",
                J1939_PGN_MASK,
                str(DBC_PATH),
            ],
            stdin=stdin,
            capture_output=True,
            text=True,
            timeout=300,
        )
    assert out.returncode == 0, out.stderr
    return out.stdout.splitlines()


def _values(lines: list[str], message: str, signal_name: str) -> list[int]:
    pattern = re.compile(rf":: {message}\(.*?\b{signal_name}: (-?\d+)")
    return [int(m.group(1)) for line in lines if (m := pattern.search(line))]


def _dedupe(values: list[int]) -> list[int]:
    out: list[int] = []
    for v in values:
        if not out or out[-1] != v:
            out.append(v)
    return out


def test_outside_listener_log_decodes_with_cantools(
    udp_endpoint: tuple[str, int], tmp_path: Path
) -> None:
    group, port = udp_endpoint
    bus = [
        "--interface",
        "udp_multicast",
        "--channel",
        group,
        "--port",
        str(port),
        "--lockstep-timeout",
        "20",
        "--session",  # nodes started by hand and the attached bench share one run session
        "4242",
    ]
    listener_log = tmp_path / "listener.log"
    with sigint_reaches_children():  # stopped by SIGINT below
        listener = subprocess.Popen(
            _can_tool("can.logger", group, port, "-f", str(listener_log)),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
    nodes = [
        subprocess.Popen(
            [PY, "-m", "tcu.cli", "--strategy", "pid", *bus],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        ),
        subprocess.Popen(
            [
                PY,
                "-m",
                "plant_node.cli",
                *bus,
                "--set",
                "gear=1",
                "--set",
                "vehicle_speed_kmh=0",
                "--set",
                "engine_on=false",
            ],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        ),
    ]
    try:
        time.sleep(1.0)  # the listener must hear the run from its first frame
        run = subprocess.run(  # noqa: PLW1510 - the return code is asserted
            [
                PY,
                "-m",
                "bench.cli",
                "run",
                "--attach",
                "--scenario",
                "bench-accel",
                "--strategy",
                "pid",
                "--channel",
                group,
                "--port",
                str(port),
                "--lockstep-timeout",
                "20",
                "--session",
                "4242",
                "--out",
                str(tmp_path / "run"),
                "--no-plots",
            ],
            capture_output=True,
            text=True,
            timeout=600,
        )
        assert run.returncode == 0, run.stderr
        for node in nodes:
            assert node.wait(timeout=30) == 0, node.stderr.read() if node.stderr else ""
    finally:
        for proc in (*nodes, listener):
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
        listener.wait(timeout=30)
        for node in nodes:
            if node.poll() is None:
                node.kill()

    # python-can reads the listener's candump log back
    heard = sum(1 for _ in can.LogReader(str(listener_log)))
    assert heard > 10_000
    lines = _decode(listener_log)
    gears = [g for g in _dedupe(_values(lines, "ETC2", "TransCurrentGear")) if g > 0]
    assert gears == list(range(1, 9)), gears
    phases = set(_values(lines, "TCU_STAT", "TcuPhase"))
    assert {0, 1, 2, 3, 4, 5} <= phases, phases

    # the bench's own BLF, exported for other tools, says the same
    blf = tmp_path / "run" / "logs" / "bench-accel-pid.blf"
    export = subprocess.run(  # noqa: PLW1510 - the return code is asserted
        [PY, "-m", "bench.cli", "log-export", str(blf)],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert export.returncode == 0, export.stderr
    exported = _decode(blf.with_suffix(".log"))
    assert [g for g in _dedupe(_values(exported, "ETC2", "TransCurrentGear")) if g > 0] == gears
    assert sum(1 for _ in can.LogReader(str(blf.with_suffix(".asc")))) == sum(
        1 for _ in can.LogReader(str(blf))
    )


def test_can_player_replays_an_exported_log(udp_endpoint: tuple[str, int], tmp_path: Path) -> None:
    """``python -m can.player`` puts a run's exported candump log back on a bus, frame
    for frame; the nodes' own parser accepts every one of them."""
    from bench import scenarios
    from bench.export import export_log
    from bench.run import RunSpec, TcuLaunch, run_one
    from dbc import database
    from dbc.codec import Parser
    from dbc.transport import open_bus, resolve

    run_one(RunSpec("sim1", scenarios.build("sim1", {}), TcuLaunch("pid"), tmp_path))
    blf = tmp_path / "logs" / "sim1-pid.blf"
    (candump, _) = export_log(blf)
    sent = list(can.LogReader(str(candump)))
    group, port = udp_endpoint
    bus = open_bus(resolve("udp_multicast", group, {"port": port}))
    try:
        player = subprocess.Popen(
            _can_tool("can.player", group, port, "--ignore-timestamps", str(candump)),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )
        heard = []
        deadline = time.monotonic() + 120
        while len(heard) < len(sent) and time.monotonic() < deadline:
            msg = bus.recv(timeout=5.0)
            if msg is None:
                break
            heard.append(msg)
        assert player.wait(timeout=60) == 0, player.stderr.read() if player.stderr else ""
    finally:
        bus.shutdown()
    assert [(m.arbitration_id, bytes(m.data)) for m in heard] == [
        (m.arbitration_id, bytes(m.data)) for m in sent
    ]
    contract = database.load()
    parser = Parser(
        contract,
        list(contract.messages),
        allowed_senders={n: list(contract.node_address) for n in contract.messages},
    )
    for i, msg in enumerate(heard):
        parser.parse(msg, i)
    assert parser.rejected_total == 0, parser.rejections
