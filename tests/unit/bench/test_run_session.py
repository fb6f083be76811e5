"""Handing the lockstep session to the nodes: bench run's --session, --attach, and
the nodes' --session / HEVAMT_SESSION (docs/design.md section 4)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from bench import scenarios
from bench.run import RunError, RunSpec, TcuLaunch, Transport
from dbc.cli_common import Clock
from plant_node import cli as plant_cli
from tcu import cli as tcu_cli


def _spec(tmp_path: Path, **extra: object) -> RunSpec:
    return RunSpec(
        scenario_name="sim1",
        scenario=scenarios.build("sim1", {}),
        tcu=TcuLaunch("none"),
        out_dir=tmp_path,
        transport=Transport.UDP,
        **extra,  # type: ignore[arg-type]
    )


def test_attach_in_lockstep_needs_the_nodes_session(tmp_path: Path) -> None:
    with pytest.raises(RunError, match=r"--attach in lockstep needs the session .*--session N"):
        _spec(tmp_path, attach=True)
    assert _spec(tmp_path, attach=True, session=7).session == 7
    assert _spec(tmp_path, attach=True, clock=Clock.REALTIME).session is None  # no SIM frames
    assert _spec(tmp_path).session is None  # chosen per run when it starts


def test_bench_run_attach_without_a_session_is_one_line_and_exit_2(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("HEVAMT_SESSION", raising=False)
    proc = subprocess.run(  # noqa: PLW1510 - the return code is asserted
        [sys.executable, "-m", "bench.cli", "run", "--attach", "--scenario", "sim1",
         "--strategy", "none", "--out", str(tmp_path / "out")],
        capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.splitlines() == [
        "bench run: --attach in lockstep needs the session the nodes were started with: "
        "--session N or HEVAMT_SESSION (1..65535, the same for every node)"
    ]
    bad = subprocess.run(  # noqa: PLW1510
        [sys.executable, "-m", "bench.cli", "run", "--session", "70000", "--scenario", "sim1",
         "--out", str(tmp_path / "out2")],
        capture_output=True, text=True, timeout=120,
    )
    assert bad.returncode == 2
    assert bad.stderr.splitlines() == [
        "bench run: --session=70000: not a session value, allowed 1..65535"
    ]
    assert not (tmp_path / "out").exists() and not (tmp_path / "out2").exists()


@pytest.mark.parametrize("main", [tcu_cli.main, plant_cli.main])
def test_a_node_refuses_a_bad_session_before_the_bus_opens(
    main: object, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    prog = "tcu" if main is tcu_cli.main else "plant-node"
    extra = ["--strategy", "none"] if prog == "tcu" else []
    assert main([*extra, "--session", "0"]) == 2  # type: ignore[operator]
    assert capsys.readouterr().err == (
        f"{prog}: --session=0: not a session value, allowed 1..65535\n"
    )
    monkeypatch.setenv("HEVAMT_SESSION", "x")
    assert main(extra) == 2  # type: ignore[operator]
    assert capsys.readouterr().err == (
        f"{prog}: HEVAMT_SESSION=x: not a session value, allowed 1..65535\n"
    )
