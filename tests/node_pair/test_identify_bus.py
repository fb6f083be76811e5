"""The identification experiment over the bus (bench.identify, tcu --excite).

The TCU in its identification mode and the plant node exchange real frames in process
(the virtual bus: same bytes and codec as udp and SocketCAN); the samples rebuilt from
the bench's log are what the TCU saw and what the plant held.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from bench.identify import (
    IdentificationScenario,
    main,
    record_from_log,
    records_from_logs,
    run_experiments,
)
from bench.node import BenchNode
from bench.predictor_fit import held_out_fit, scales
from bench.recorder import Recorder
from bench.scenarios import Settings
from dbc import database
from dbc.runtime import run_inproc
from plant_node.config import PlantConfig
from plant_node.node import PlantNode
from tcu.excitation import EXPERIMENTS, ExcitationCore
from tcu.imsr.spc import identify
from tcu.imsr_params import TorqueMpcCalibration
from tcu.node import TcuNode

J1939_TORQUE_STEP_NM = 2500.0 * 0.125 / 100.0  # EngReferenceTorque x 0.125 %


def _experiment(tmp_path: Path, point: str, duration_s: float, seed: int
                ) -> tuple[ExcitationCore, Path]:
    contract = database.load()
    core = ExcitationCore(EXPERIMENTS[point], duration_s, seed)
    scenario = IdentificationScenario(Settings(), core.point, core.end_ms + 100)
    log = tmp_path / f"{point}.blf"
    recorder = Recorder(log, contract)
    bench = BenchNode(contract, scenario, recorder)
    plant = PlantNode(contract, config=PlantConfig.from_overrides(scenario.plant_settings()))
    tcu = TcuNode(contract, "none", core=core)
    run_inproc(contract, plant, [(tcu, 1), (bench, bench.period_ms)])
    bench.close()
    return core, log


def test_the_log_replays_what_the_tcu_saw_and_what_the_plant_held(tmp_path: Path) -> None:
    core, log = _experiment(tmp_path, "slip", 0.5, seed=11)
    rec = record_from_log(log, core.point, core.sample_times_ms(), core.sample_ms)
    assert len(core.samples) == len(rec.y) == core.n_samples == 100
    # the slip the core's loop used is the slip rebuilt from the feedback frames
    np.testing.assert_array_equal(rec.y[:, 0], [s.slip_rad_s for s in core.samples])
    req = np.array([s.request_nm for s in core.samples])
    # MG1_CMD and CLU_CMD every 5 ms: each sample's request, at 0.1 Nm
    assert np.max(np.abs(rec.u[:, 2] - req[:, 2])) <= 0.05 + 1e-9
    assert np.max(np.abs(rec.u[:, 1] - req[:, 1])) <= 0.05 + 1e-9
    # TSC1 every 10 ms: on odd samples the plant still holds the previous request
    sent_at = [(t // 10) * 10 for t in core.sample_times_ms()]
    held = [req[k] if t == sent_at[k] else req[k - 1] for k, t in enumerate(core.sample_times_ms())]
    err = np.abs(rec.u[:, 0] - np.array(held)[:, 0])
    assert np.max(err) <= J1939_TORQUE_STEP_NM / 2 + 1e-9
    assert rec.regime_ok == 1.0  # slipping with the engine above the input throughout


@pytest.mark.parametrize(("point", "fit_min"), [("slip", (60.0, 95.0)), ("locked", (-1e9, 60.0))])
def test_a_short_bus_experiment_predicts_held_out_plant_data(
        tmp_path: Path, point: str, fit_min: tuple[float, float]) -> None:
    cal = TorqueMpcCalibration()
    core, log = _experiment(tmp_path, point, 2.0, seed=7)
    rec = record_from_log(log, core.point, core.sample_times_ms(), cal.sample_ms)
    assert rec.regime_ok == 1.0
    u_scale, y_scale = scales()
    u, y = rec.u / u_scale, rec.y / y_scale
    cut = int(0.7 * len(u))
    pred = identify(u[:cut], y[:cut], cal.past, cal.future, cal.ridge)
    fit = held_out_fit(pred, u[cut:], y[cut:])
    # 10-step (50 ms) ahead on data the predictor has not seen; the slip is meaningless
    # when locked (always ~0), the input torque is the output that matters there
    assert fit[0] >= fit_min[0] and fit[1] >= fit_min[1], fit


def test_identify_writes_then_check_reproduces_and_detects_a_change(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "p.npz"
    args = ["--duration", "1.0", "--seed", "3", "--gears", "5", "--out", str(out)]
    assert main([*args, "--logs", str(tmp_path / "a")]) == 0
    assert out.exists() and out.with_suffix(".json").exists()
    assert main([*args, "--logs", str(tmp_path / "b"), "--check"]) == 0
    assert "reproduced" in capsys.readouterr().out
    # identified again from the first run's logs, without running anything
    assert main([*args, "--from-logs", str(tmp_path / "a"), "--check"]) == 0
    assert main(["--duration", "1.0", "--seed", "4", "--gears", "5", "--out", str(out),
                 "--logs", str(tmp_path / "c"), "--check"]) == 1
    assert "NOT reproduced" in capsys.readouterr().out


def test_bad_options_are_named(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main(["--duration", "0.1"])
    assert "--duration" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--from-logs", str(tmp_path)])
    assert "no log" in capsys.readouterr().err


@pytest.mark.slow
def test_bench_identify_reproduces_the_shipped_predictor(tmp_path: Path) -> None:
    # the shipped file's own command, default options (gears 1..8), over the in-process bus
    assert main(["--logs", str(tmp_path), "--check"]) == 0


def test_identify_without_out_leaves_the_shipped_file_alone(tmp_path: Path) -> None:
    from tcu.predictor import default_predictor_path

    shipped = default_predictor_path()
    before = shipped.read_bytes()
    assert main(["--duration", "1.0", "--seed", "9", "--gears", "5",
                 "--logs", str(tmp_path)]) == 0
    assert shipped.read_bytes() == before
    assert (tmp_path / "spc_predictor.npz").exists()  # in the experiment's folder


def test_records_need_every_point(tmp_path: Path) -> None:
    cal = TorqueMpcCalibration()
    logs = run_experiments(tmp_path, "inproc", "lockstep", 0.6, 5, cal)
    records = records_from_logs(logs, 0.6, 5, cal)
    assert set(records) == {"slip", "locked"}
    assert all(r.u.shape == (120, 3) and r.y.shape == (120, 2) for r in records.values())


def test_tcu_identification_flags(capsys: pytest.CaptureFixture[str]) -> None:
    from tcu.cli import EXCITE_POINTS
    from tcu.cli import main as tcu_main

    assert EXCITE_POINTS == tuple(EXPERIMENTS)
    with pytest.raises(SystemExit):
        tcu_main(["--excite", "coast"])
    assert "--excite" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        tcu_main(["--excite", "slip", "--excite-duration", "0"])
    assert "--excite-duration must be > 0 s" in capsys.readouterr().err


@pytest.mark.udp
@pytest.mark.usefixtures("udp_endpoint")
def test_identify_over_udp_processes_gives_the_inproc_file(tmp_path: Path) -> None:
    # plant-node and tcu --excite as processes: the same predictor as in process
    out = tmp_path / "p.npz"
    args = ["--duration", "1.0", "--seed", "9", "--gears", "5", "--out", str(out)]
    assert main([*args, "--logs", str(tmp_path / "inproc")]) == 0
    assert main([*args, "--logs", str(tmp_path / "udp"), "--transport", "udp", "--check"]) == 0
