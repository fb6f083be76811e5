"""imsr's experimental shuffle damper in a closed loop (plant, TCU and bench in one
process): on sim2-heavy's 4->5, whose largest jerk is the shuffle after the clutch
locks, the damper lowers |max jerk| under 10 m/s^3; the option reaches the TCU's
recovery and unload, is refused where it means nothing, and is in metrics.json."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from bench import cli
from bench.run import RunError, TcuLaunch
from dbc import database
from dbc.enums import Phase
from tcu.core import TcuCore
from tcu.imsr.torque_mpc import TorqueRecoveryMpc, TorqueUnloadMpc


def _sim2_heavy(out: Path, *extra: str) -> dict[str, object]:
    assert cli.main(["run", "--scenario", "sim2-heavy", "--strategy", "imsr", "--transport",
                     "inproc", "--no-plots", "--out", str(out), *extra]) == 0
    run: dict[str, object] = json.loads((out / "metrics.json").read_text())["runs"][0]
    return run


def test_the_damper_brings_sim2_heavys_shuffle_under_10(tmp_path: Path) -> None:
    off = _sim2_heavy(tmp_path / "off")
    on = _sim2_heavy(tmp_path / "on", "--shuffle-damping", "0.5")
    assert off["valid"] and on["valid"]
    (shift_off,), (shift_on,) = off["shifts"], on["shifts"]  # type: ignore[misc]
    assert shift_off["completed"] and shift_on["completed"]
    # without it the shuffle after the lock is the shift's largest jerk (10.8 m/s^3)
    assert abs(shift_off["max_jerk"]) > 10.0
    assert abs(shift_on["max_jerk"]) < 10.0
    assert abs(shift_on["max_jerk"]) < abs(shift_off["max_jerk"]) - 1.0
    assert "shuffle_damping" not in off and on["shuffle_damping"] == 0.5


def test_the_option_reaches_unload_and_recovery_and_is_refused_elsewhere(
    capsys: pytest.CaptureFixture[str],
) -> None:
    launch = TcuLaunch("imsr", shuffle_damping=0.3)
    assert launch.argv()[-2:] == ["--shuffle-damping", "0.3"]
    core = launch.node(database.load()).core
    assert isinstance(core, TcuCore)
    unload = core.strategy.controller(Phase.TORQUE_UNLOAD)
    recovery = core.strategy.controller(Phase.TORQUE_RECOVERY)
    assert isinstance(unload, TorqueUnloadMpc) and isinstance(recovery, TorqueRecoveryMpc)
    for phase in (unload, recovery):
        assert phase.damper.cal.enabled and phase.damper.cal.damping_ratio == 0.3
    off = TcuLaunch("imsr").node(database.load()).core
    assert isinstance(off, TcuCore)
    assert not off.strategy.controller(Phase.TORQUE_RECOVERY).damper.cal.enabled  # type: ignore[attr-defined]
    with pytest.raises(RunError, match="--shuffle-damping is for the imsr strategy"):
        TcuLaunch("pid", shuffle_damping=0.3)
    with pytest.raises(RunError, match="ratio >= 0"):
        TcuLaunch("imsr", shuffle_damping=-1.0)
    from tcu.cli import main as tcu_main

    with pytest.raises(SystemExit):
        tcu_main(["--strategy", "none", "--shuffle-damping", "0.5"])
    assert "--shuffle-damping is for --strategy imsr" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        tcu_main(["--shuffle-damping", "nan"])
    assert "must be a ratio >= 0" in capsys.readouterr().err
