"""The predictor file (tcu.predictor, bench.predictor_fit): identification from records,
format, shipped file.

The experiment itself runs over the bus: tests/node_pair/test_identify_bus.py.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from bench.predictor_fit import INFO_KEYS, Record, identify_records, save_predictors
from dbc.enums import ClutchMode, EngineOverrideMode
from tcu.excitation import EXPERIMENTS, ExcitationCore, excitation_levels
from tcu.imsr_params import TorqueMpcCalibration
from tcu.predictor import (
    META_KEYS,
    OPERATING_POINTS,
    PredictorError,
    default_predictor_path,
    load_predictors,
)
from tcu.signals import TcuInputs


def _linear_records(n: int = 800, seed: int = 0) -> dict[str, Record]:
    """Records of a known discrete linear system, y(k+1) = A y(k) + B u(k)."""
    rng = np.random.default_rng(seed)
    a = np.array([[0.9, 0.0], [0.1, 0.5]])
    b = np.array([[2e-3, -2e-3, 1e-3], [0.05, 0.05, 0.05]])
    out = {}
    for name in OPERATING_POINTS:
        u = 1000.0 * excitation_levels(int(rng.integers(1 << 30)), n)
        y = np.zeros((n, 2))
        for k in range(n - 1):
            y[k + 1] = a @ y[k] + b @ u[k]
        out[name] = Record(u, y, 1.0)
    return out


def test_identify_records_fits_a_linear_system_and_writes_a_loadable_file(
        tmp_path: Path) -> None:
    cal = TorqueMpcCalibration()
    info = {"seed": 1, "operating_points": {}, "data_source": "a linear system",
            "command": "pytest", "duration_s": 4.0}
    preds, meta = identify_records(_linear_records(), cal, info=info)
    # a noiseless linear system of order 2 < past: the predictor is exact on held-out data
    for name in OPERATING_POINTS:
        assert min(meta["fit_percent"][name]) > 99.9, meta["fit_percent"]  # type: ignore[index]
    path = tmp_path / "p.npz"
    save_predictors(path, preds, meta)
    loaded = load_predictors(path)
    assert set(loaded.predictors) == set(OPERATING_POINTS) and loaded.meta["seed"] == 1
    for name in OPERATING_POINTS:
        np.testing.assert_array_equal(loaded.predictors[name].l_u, preds[name].l_u)
    assert path.with_suffix(".json").exists()


def test_identify_records_refuses_missing_or_short_records() -> None:
    cal = TorqueMpcCalibration()
    records = _linear_records()
    with pytest.raises(ValueError, match="locked"):
        identify_records({"slip": records["slip"]}, cal)
    with pytest.raises(ValueError, match="lacks"):
        identify_records(records, cal, info={"seed": 1})
    short = {n: Record(r.u[:50], r.y[:50], 1.0) for n, r in records.items()}
    with pytest.raises(ValueError, match="too short"):
        identify_records(short, cal, info=dict.fromkeys(INFO_KEYS, 0))


def test_excitation_core_timing_levels_and_modes() -> None:
    op = EXPERIMENTS["locked"]
    core = ExcitationCore(op, 0.1, seed=4)
    levels = excitation_levels(4, core.n_samples)
    assert core.n_samples == 20 and core.end_ms == op.settle_ms + 100
    assert np.all(np.abs(levels) <= 1.0)
    # held for 2..8 samples: no level changes twice within two samples
    changes = np.flatnonzero(np.diff(levels[:, 0]))
    assert np.all(np.diff(changes) >= 2)
    inputs = TcuInputs(gear_code=5, engine_speed_rpm=1200.0, input_shaft_speed_rpm=1200.0)
    outs = [core.update(inputs, t) for t in range(core.end_ms + 10)]
    first = outs[op.settle_ms].commands
    assert first.engine_override_mode is EngineOverrideMode.TORQUE_CONTROL
    assert first.clutch_mode is ClutchMode.CAPACITY_CONTROL and not first.shift_motor_enable
    assert first.engine_torque_request_nm == pytest.approx(
        op.engine_nm + op.engine_amp_nm * levels[0, 0])
    assert first.em_torque_request_nm == pytest.approx(op.em_nm + op.em_amp_nm * levels[0, 2])
    # held between samples, centre again after the excitation
    held = outs[op.settle_ms + 4].commands
    assert held.engine_torque_request_nm == first.engine_torque_request_nm
    assert outs[-1].commands.engine_torque_request_nm == op.engine_nm
    assert [s.t_ms for s in core.samples] == core.sample_times_ms()
    with pytest.raises(ValueError, match="duration"):
        ExcitationCore(op, 0.0, seed=0)


def test_shipped_predictor_comes_from_the_bus_with_complete_metadata() -> None:
    path = default_predictor_path()
    assert path.exists() and path.parent.name == "data"
    ps = load_predictors()
    for key in META_KEYS:
        assert key in ps.meta, key
    assert "bus logs" in str(ps.meta["data_source"])
    assert str(ps.meta["command"]).startswith("bench identify")
    cal = TorqueMpcCalibration()
    assert ps.sample_ms == cal.sample_ms
    assert ps.meta["past"] == cal.past and ps.meta["future"] == cal.future
    # gear-scheduled (format 2): every gear, 5th the reference (the points' own gear)
    assert ps.gears == tuple(range(1, 9)) and ps.meta["reference_gear"] == 5
    assert ps.for_gear(5) is ps.predictors and ps.for_gear(0) is ps.predictors
    fits = ps.meta["fit_percent"]
    assert isinstance(fits, dict) and set(fits) == {str(g) for g in ps.gears}
    assert set(fits["5"]) == set(OPERATING_POINTS)
    assert fits["5"]["slip"][1] > 95.0 and fits["5"]["locked"][1] > 60.0
    for p in (p for g in ps.gears for p in ps.for_gear(g).values()):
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


def _altered(tmp_path: Path, name: str, **changes: object) -> Path:
    """The shipped predictor file with arrays or metadata keys replaced."""
    with np.load(default_predictor_path(), allow_pickle=False) as data:
        arrays = {k: np.asarray(data[k]) for k in data.files}
    meta = json.loads(str(arrays["meta"]))
    for key, value in changes.items():
        if key in arrays and key != "meta":
            arrays[key] = np.asarray(value)
        else:
            meta[key] = value
    arrays["meta"] = np.array(json.dumps(meta))
    out = tmp_path / name
    np.savez(out, **arrays)  # type: ignore[arg-type]
    return out


def test_load_checks_the_file_before_the_tcu_uses_it(tmp_path: Path) -> None:
    shipped = load_predictors()
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(default_predictor_path().read_bytes()[:2000])
    l_w = shipped.predictors["slip"].l_w
    nan_l_w = l_w.copy()
    nan_l_w[3, 4] = np.nan
    cases = {
        truncated: "not a readable predictor archive",
        _altered(tmp_path, "nan.npz", g5_slip_l_w=nan_l_w): "g5_slip_l_w has non-finite values",
        _altered(tmp_path, "inf.npz", g1_locked_l_u=np.full_like(
            shipped.predictors["locked"].l_u, np.inf)): "g1_locked_l_u has non-finite values",
        _altered(tmp_path, "shape.npz", g8_slip_l_w=l_w[:, :-1]):
            "g8_slip predictor has the wrong shape",
        _altered(tmp_path, "gears.npz", gears=[1, 1, 5]): "distinct gears",
        _altered(tmp_path, "ref.npz", reference_gear=9): "reference_gear 9 is not one of",
        _altered(tmp_path, "dt0.npz", sample_time_s=0.0): "sample_time_s must be a positive",
        _altered(tmp_path, "dtnan.npz", sample_time_s="fast"): "sample_time_s must be a positive",
        _altered(tmp_path, "dtfrac.npz", sample_time_s=0.0025): "not a whole number of ms",
        _altered(tmp_path, "scale.npz", input_scale=[1.0, 0.0, 1.0]): "input_scale must be 3",
    }
    for path, message in cases.items():
        with pytest.raises(PredictorError, match=message):
            load_predictors(path)


def test_a_loaded_file_carries_its_sha256() -> None:
    digest = hashlib.sha256(default_predictor_path().read_bytes()).hexdigest()
    assert load_predictors().meta["sha256"] == digest


def test_a_single_gear_file_serves_every_gear_and_its_predictors_are_the_shipped_5th(
        tmp_path: Path) -> None:
    # format 1 (bench identify --gears 5, and every file before gear scheduling)
    shipped = load_predictors()
    cal = TorqueMpcCalibration()
    meta = {**{k: v for k, v in shipped.meta.items() if k not in ("gears", "reference_gear",
                                                                   "sha256")},
            "format": 1, "fit_percent": shipped.meta["fit_percent"]["5"]}  # type: ignore[index]
    path = tmp_path / "one.npz"
    save_predictors(path, shipped.predictors, meta)
    one = load_predictors(path)
    assert one.gears == () and one.sample_ms == cal.sample_ms
    for gear in range(0, 10):
        assert one.for_gear(gear) is one.predictors
    np.testing.assert_array_equal(one.predictors["slip"].l_w, shipped.predictors["slip"].l_w)
    assert one.share_in_regime(1, "slip") == 1.0  # format 1: the file's own share
    # the shipped file's shares per gear (the slipping experiment fails its regime in 1st)
    assert shipped.share_in_regime(1, "slip") < 0.5 <= shipped.share_in_regime(5, "slip")
