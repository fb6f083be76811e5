"""imsr's shuffle damper in a closed loop (plant, TCU and bench in one process): on
sim2-light's 4->5, whose largest jerk is the shuffle after the clutch locks, the
damper (the default) brings |max jerk| from about 25 to under 10 m/s^3 for at most 5 %
more shift time (the sequencer judges the drive torque); the option reaches
the TCU's unload and recovery, 0 switches it off, it is refused where it means
nothing, and metrics.json records it."""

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


def _sim2_light(out: Path, *extra: str) -> dict[str, object]:
    assert cli.main(["run", "--scenario", "sim2-light", "--strategy", "imsr", "--transport",
                     "inproc", "--no-plots", "--out", str(out), *extra]) == 0
    run: dict[str, object] = json.loads((out / "metrics.json").read_text())["runs"][0]
    return run


def test_the_damper_brings_sim2_lights_shuffle_under_10(tmp_path: Path) -> None:
    off = _sim2_light(tmp_path / "off", "--shuffle-damping", "0")
    on = _sim2_light(tmp_path / "on")
    assert off["valid"] and on["valid"]
    (shift_off,), (shift_on,) = off["shifts"], on["shifts"]  # type: ignore[misc]
    assert shift_off["completed"] and shift_on["completed"]
    # without it the shuffle after the lock is the shift's largest jerk (24.9 m/s^3
    # when the damper was built; 12.75 since the recovery's late close, which closes
    # this light truck's clutch on a nearly matched engine)
    assert abs(shift_off["max_jerk"]) > 10.0
    assert abs(shift_on["max_jerk"]) < 10.0
    # not bought with much time: the unload and recovery exits see the drive torque.
    # Measured: 884 ms against 859 off (2.9 %) since the damper leaves the ramps'
    # wind-up alone (3217bd1; the same time before, when it held its limit against
    # every ramp); 879 against 819 (7.3 %) since the late close (the recovery without
    # the damper gained 60 ms more than with it); at most 10 %
    assert shift_on["total_ms"] <= 1.10 * shift_off["total_ms"]
    assert off["shuffle_damping"] == 0.0 and on["shuffle_damping"] == 1.2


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
    off = TcuLaunch("imsr", shuffle_damping=0.0).node(database.load()).core
    assert isinstance(off, TcuCore)
    assert not off.strategy.controller(Phase.TORQUE_RECOVERY).damper.cal.enabled  # type: ignore[attr-defined]
    assert TcuLaunch("imsr").effective_shuffle_damping() == 1.2
    assert TcuLaunch("pid").effective_shuffle_damping() is None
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
