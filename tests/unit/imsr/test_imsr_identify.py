"""The identification experiment (tcu.identify) and the shipped predictor file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from tcu.identify import (
    EXPERIMENTS,
    META_KEYS,
    OPERATING_POINTS,
    default_predictor_path,
    held_out_fit,
    identify_all,
    load_predictors,
    run_experiment,
    save_predictors,
    scales,
)
from tcu.imsr.spc import identify
from tcu.imsr_params import TorqueMpcCalibration


@pytest.mark.parametrize(("name", "min_fit"), [("slip", (60.0, 95.0)), ("locked", (-1e9, 60.0))])
def test_short_experiment_predicts_held_out_plant_data(
    name: str, min_fit: tuple[float, float]
) -> None:
    cal = TorqueMpcCalibration()
    rec = run_experiment(EXPERIMENTS[name], 2.0, seed=7, cal=cal)
    assert rec.regime_ok == 1.0  # slipping (engine above input) / locked throughout
    u_scale, y_scale = scales()
    u, y = rec.u / u_scale, rec.y / y_scale
    cut = int(0.7 * len(u))
    pred = identify(u[:cut], y[:cut], cal.past, cal.future, cal.ridge)
    fit = held_out_fit(pred, u[cut:], y[cut:])
    # 10-step (50 ms) ahead on data the predictor has not seen; the slip is meaningless
    # when locked (always ~0), the input torque is the output that matters there
    assert fit[0] >= min_fit[0] and fit[1] >= min_fit[1], fit


def test_identify_all_writes_a_loadable_file(tmp_path: Path) -> None:
    preds, meta = identify_all(duration_s=1.5, seed=3)
    path = tmp_path / "p.npz"
    save_predictors(path, preds, meta)
    loaded = load_predictors(path)
    assert set(loaded.predictors) == set(OPERATING_POINTS)
    for name in OPERATING_POINTS:
        np.testing.assert_array_equal(loaded.predictors[name].l_u, preds[name].l_u)
    assert path.with_suffix(".json").exists()


def test_shipped_predictor_loads_with_complete_metadata() -> None:
    path = default_predictor_path()
    assert path.exists() and path.parent.name == "data"
    ps = load_predictors()
    for key in META_KEYS:
        assert key in ps.meta, key
    assert ps.sample_ms == TorqueMpcCalibration().sample_ms
    cal = TorqueMpcCalibration()
    assert ps.meta["past"] == cal.past and ps.meta["future"] == cal.future
    fits = ps.meta["fit_percent"]
    assert isinstance(fits, dict) and set(fits) == set(OPERATING_POINTS)
    assert fits["slip"][1] > 95.0 and fits["locked"][1] > 60.0
    for p in ps.predictors.values():
        assert p.inputs == 3 and p.outputs == 2
        # causal: no future input increment acts on an earlier output increment
        for i in range(p.future):
            assert not p.l_u[i * 2 : (i + 1) * 2, (i + 1) * 3 :].any()


def test_load_rejects_missing_and_foreign_files(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError):
        load_predictors(tmp_path / "none.npz")
    bad = tmp_path / "bad.npz"
    np.savez(bad, meta=np.array('{"format": 99}'))
    with pytest.raises(ValueError, match="format"):
        load_predictors(bad)
