"""Gear-scheduled predictors (issue 15 item 2): the excitation experiment in another
gear over the bus (``tcu --excite POINT --excite-gear N``, ``bench identify --gears``),
and the held-out fit of a predictor identified in its own gear.

The fits are reported (``record_property``, and in the assertion messages) and bounded
below, under the fits measured (the comment of :data:`GEAR_BOUNDS`). About 20 s of
CPU on the build machine (four 4.6 s experiments in process).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bench.identify import main, parse_gears, records_from_logs, run_experiments
from bench.predictor_fit import held_out_fit, scales
from bench.run import RunError, TcuLaunch
from dbc import database
from dbc.enums import Phase
from tcu.core import TcuCore
from tcu.excitation import EXPERIMENTS, point_in_gear
from tcu.imsr.spc import identify
from tcu.imsr.torque_mpc import TorqueUnloadMpc
from tcu.imsr_params import TorqueMpcCalibration
from tcu.params import GearboxNominal
from tcu.predictor import load_predictors


def test_a_point_in_another_gear_keeps_the_input_shaft_speed() -> None:
    g = GearboxNominal()
    for name, point in EXPERIMENTS.items():
        assert point_in_gear(point, point.gear) is point
        for gear in range(1, g.top_gear + 1):
            moved = point_in_gear(point, gear)
            assert moved.gear == gear and moved.engine_nm == point.engine_nm, name
            # v i_g is the input shaft speed (up to the 0.1 km/h rounding)
            assert moved.speed_kmh * g.ratio(gear) == pytest.approx(
                point.speed_kmh * g.ratio(point.gear), abs=0.05 * g.ratio(gear))
    with pytest.raises(ValueError, match=r"gear must be 1\.\.8"):
        point_in_gear(EXPERIMENTS["slip"], 9)
    assert parse_gears("1-3,5", 8) == (1, 2, 3, 5) and parse_gears("5", 8) == (5,)
    for bad in ("0-2", "9", "x", "3-1"):
        with pytest.raises(ValueError, match="--gears"):
            parse_gears(bad, 8)


#: (gear, slip point: slip and input torque fit %, locked point: input torque fit %)
#: lower bounds. Measured with this test's experiments (4 s, seed 7): 3rd 86.5 / 99.7,
#: 83.8; 8th 63.7 / 99.7, 82.5 (5th's predictor on the same data: slip -97 % and -693 %);
#: the shipped file's (seed 20231): 3rd 90.0 / 99.7, 77.6; 8th 70.0 / 99.7, 78.3
#: (tcu/data/spc_predictor.json). 1st and 2nd are not here: the slipping experiment
#: does not hold its regime there (docs/imsr.md).
GEAR_BOUNDS = [(3, (75.0, 98.0), 65.0), (8, (55.0, 98.0), 65.0)]


@pytest.mark.parametrize(("gear", "slip_min", "locked_min"), GEAR_BOUNDS)
def test_a_predictor_identified_in_its_gear_predicts_held_out_data_of_that_gear(
        tmp_path: Path, gear: int, slip_min: tuple[float, float], locked_min: float,
        record_property: Any) -> None:
    cal = TorqueMpcCalibration()
    duration, seed = 4.0, 7
    logs = run_experiments(tmp_path, "inproc", "lockstep", duration, seed, cal, gear=gear)
    records = records_from_logs(logs, duration, seed, cal, gear)
    reference = load_predictors().predictors  # the shipped reference gear's (5th)
    u_scale, y_scale = scales()
    fits: dict[str, dict[str, list[float]]] = {}
    for name, rec in records.items():
        assert rec.regime_ok == 1.0, (name, rec.regime_ok)
        u, y = rec.u / u_scale, rec.y / y_scale
        cut = int(0.7 * len(u))
        own = identify(u[:cut], y[:cut], cal.past, cal.future, cal.ridge)
        fits[name] = {
            f"gear {gear}": np.round(held_out_fit(own, u[cut:], y[cut:]), 1).tolist(),
            "gear 5": np.round(held_out_fit(reference[name], u[cut:], y[cut:]), 1).tolist(),
        }
    record_property("fit_percent_slip_input_torque", fits)
    own_slip, ref_slip = fits["slip"][f"gear {gear}"], fits["slip"]["gear 5"]
    # 10 steps (50 ms) ahead on data the predictor has not seen
    assert own_slip[0] >= slip_min[0] and own_slip[1] >= slip_min[1], fits
    assert fits["locked"][f"gear {gear}"][1] >= locked_min, fits
    # why the gear matters: the slip of another gear is badly predicted by 5th's (the
    # vehicle inertia the clutch sees scales with the ratio squared)
    assert own_slip[0] >= ref_slip[0] + 30.0, fits


def test_identify_several_gears_writes_a_gear_scheduled_file_check_reproduces_it(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "p.npz"
    args = ["--duration", "1.0", "--seed", "3", "--gears", "4,5", "--out", str(out)]
    assert main([*args, "--logs", str(tmp_path / "a")]) == 0
    ps = load_predictors(out)
    assert ps.gears == (4, 5) and ps.meta["reference_gear"] == 5 and ps.meta["format"] == 2
    assert ps.for_gear(7) is ps.predictors is ps.for_gear(5)
    assert not np.array_equal(ps.for_gear(4)["slip"].l_u, ps.predictors["slip"].l_u)
    assert (tmp_path / "a" / "logs" / "identify-slip-g4-excite.blf").exists()
    assert main([*args, "--from-logs", str(tmp_path / "a"), "--check"]) == 0
    assert "reproduced" in capsys.readouterr().out
    # a file of one gear is not the gear-scheduled one
    assert main(["--duration", "1.0", "--seed", "3", "--gears", "5", "--out", str(out),
                 "--from-logs", str(tmp_path / "a"), "--check"]) == 1
    assert "NOT reproduced" in capsys.readouterr().out
    with pytest.raises(SystemExit):
        main(["--gears", "3,4"])  # no reference gear
    assert "needs gear 5" in capsys.readouterr().err


def test_tcu_excite_gear_flag(capsys: pytest.CaptureFixture[str]) -> None:
    from tcu.cli import main as tcu_main

    with pytest.raises(SystemExit):
        tcu_main(["--excite", "slip", "--excite-gear", "9"])
    assert "--excite-gear must be 1..8" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        tcu_main(["--excite-gear", "3"])
    assert "--excite-gear is for --excite" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        tcu_main(["--gear-scheduled", "slip,coast"])
    assert "unknown operating point 'coast'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        tcu_main(["--strategy", "pid", "--gear-scheduled"])
    assert "--gear-scheduled is for --strategy imsr" in capsys.readouterr().err


def test_bench_run_passes_the_scheduled_points_to_the_tcu() -> None:
    launch = TcuLaunch("imsr", gear_scheduled=("slip",))
    assert launch.argv()[-2:] == ["--gear-scheduled", "slip"]
    core = launch.node(database.load()).core
    assert isinstance(core, TcuCore)
    unload = core.strategy.controller(Phase.TORQUE_UNLOAD)
    assert isinstance(unload, TorqueUnloadMpc)
    assert unload.mpc.cal.gear_scheduled == ("slip",) and set(unload.mpc.gear_mpcs) == set(
        range(1, 9))
    with pytest.raises(RunError, match="--gear-scheduled is for the imsr strategy"):
        TcuLaunch("pid", gear_scheduled=("slip",))
