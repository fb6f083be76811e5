"""Fitting the IMSR torque MPC's subspace predictors and writing the predictor file.

The offline half of :mod:`tcu.predictor` (whose format, names and loader the TCU
keeps): :func:`identify_records` identifies one predictor per operating point from the
samples :mod:`bench.identify` rebuilds from the excitation experiment's bus logs and
describes them (held-out fits, scaling, the experiment's metadata);
:func:`save_predictors` writes the ``.npz`` file (metadata also as ``.json``): one gear's
(format 1), or with :func:`gears_meta` every gear's (format 2, gear-scheduled).
"""

from __future__ import annotations

import datetime
import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tcu.imsr.spc import SubspacePredictor, fit_percent, identify, past_vector
from tcu.imsr_params import TorqueMpcCalibration
from tcu.predictor import (
    FORMAT_GEARS,
    FORMAT_SINGLE,
    INPUT_NAMES,
    OPERATING_POINTS,
    OUTPUT_NAMES,
)

#: Of :data:`tcu.predictor.META_KEYS`, what the experiment tells :func:`identify_records`.
INFO_KEYS = ("operating_points", "data_source", "command", "seed", "duration_s")


@dataclass
class Record:
    """One experiment's samples at the MPC sample time."""

    u: np.ndarray  # (N, 3) held commands, Nm
    y: np.ndarray  # (N, 2) measured outputs (rad/s, Nm)
    regime_ok: float  # share of samples in the intended regime


def scales() -> tuple[np.ndarray, np.ndarray]:
    """Input and output scaling of the identification (physical / scale) [C]:
    1000 Nm per input, 10 rad/s of slip, 100 Nm of input torque (the size of the
    excitation's responses, so the ridge term weighs them alike)."""
    return np.array([1000.0, 1000.0, 1000.0]), np.array([10.0, 100.0])


def held_out_fit(pred: SubspacePredictor, u: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Fit (%) of the ``f``-step-ahead prediction of the absolute outputs on a record.

    From each sample ``k`` the predictor gets the past increments and the true future
    input increments; ``y(k) + sum(dy_hat)`` is compared with ``y(k+f)``.

    :param pred: predictor (scaled units as ``u``, ``y``).
    :param u: inputs (N x m).
    :param y: outputs (N x l).
    """
    du, dy = np.diff(u, axis=0), np.diff(y, axis=0)
    p, f, lo = pred.past, pred.future, pred.outputs
    meas, est = [], []
    for k in range(p, du.shape[0] - f):
        dy_hat = pred.predict(past_vector(dy, du, k, p), du[k : k + f].ravel())
        # dy[k] = y[k+1] - y[k]: the last known output is y[k+1]
        est.append(y[k + 1] + dy_hat.reshape(f, lo).sum(axis=0))
        meas.append(y[k + f + 1])
    return fit_percent(np.array(meas), np.array(est))


def identify_records(
    records: Mapping[str, Record],
    cal: TorqueMpcCalibration,
    *,
    holdout: float = 0.3,
    info: Mapping[str, object] | None = None,
) -> tuple[dict[str, SubspacePredictor], dict[str, object]]:
    """Identify one predictor per operating point and describe them.

    The fit is measured on the last ``holdout`` of each record with a predictor
    identified on the rest; the returned predictors use all the data.

    :param records: operating point name -> its samples (all of :data:`OPERATING_POINTS`).
    :param cal: MPC calibration (horizons, ridge, sample time).
    :param holdout: fraction of each record kept out of the fit's identification.
    :param info: the rest of the metadata: :data:`INFO_KEYS` and more.
    :raises ValueError: a record is missing or too short for the horizons, or ``info``
        lacks one of :data:`INFO_KEYS`.
    """
    missing = [n for n in OPERATING_POINTS if n not in records]
    if missing:
        raise ValueError(f"no record of operating point {missing[0]!r}")
    lacking = [k for k in INFO_KEYS if k not in (info or {})]
    if lacking:
        raise ValueError(f"predictor metadata lacks {lacking}")
    u_scale, y_scale = scales()
    preds: dict[str, SubspacePredictor] = {}
    fits: dict[str, list[float]] = {}
    regimes: dict[str, float] = {}
    for name in OPERATING_POINTS:
        rec = records[name]
        u, y = rec.u / u_scale, rec.y / y_scale
        cut = int(len(u) * (1.0 - holdout))
        unknowns = cal.past * (u.shape[1] + y.shape[1]) + cal.future * u.shape[1]
        if cut - cal.past - cal.future < 2 * unknowns:  # windows per unknown of a row
            raise ValueError(f"record {name!r} has {len(u)} samples: too short for "
                             f"past {cal.past} and future {cal.future}")
        pred = identify(u[:cut], y[:cut], cal.past, cal.future, cal.ridge)
        fits[name] = [round(float(v), 2) for v in held_out_fit(pred, u[cut:], y[cut:])]
        regimes[name] = round(rec.regime_ok, 3)
        preds[name] = identify(u, y, cal.past, cal.future, cal.ridge)  # all data for the file
    meta: dict[str, object] = {
        "format": FORMAT_SINGLE, "past": cal.past, "future": cal.future,
        "sample_time_s": cal.sample_ms * 1e-3, "ridge": cal.ridge,
        "inputs": list(INPUT_NAMES), "outputs": list(OUTPUT_NAMES),
        "input_scale": u_scale.tolist(), "output_scale": y_scale.tolist(),
        "fit_percent": fits,
        "share_in_regime": regimes,
        "fit_note": f"{cal.future}-step-ahead (absolute outputs) on the last {holdout:.0%} of "
                    "each record, predictor identified on the rest",
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        **(info or {}),
    }
    return preds, meta


#: metadata that differs from gear to gear (kept per gear in a format-2 file)
PER_GEAR_KEYS = ("fit_percent", "share_in_regime", "operating_points", "logs")


def gears_meta(metas: Mapping[int, Mapping[str, object]], reference_gear: int
               ) -> dict[str, object]:
    """The metadata of a gear-scheduled file (format 2) from each gear's
    (:func:`identify_records`): the common keys from the reference gear's,
    :data:`PER_GEAR_KEYS` per gear (JSON keys: the gear as a string).

    :param metas: gear -> its metadata.
    :param reference_gear: the gear whose predictors serve gears the file lacks.
    :raises ValueError: the reference gear is not among them, or the gears' horizons,
        sample times, ridges or scales differ.
    """
    if reference_gear not in metas:
        raise ValueError(f"reference gear {reference_gear} is not among {sorted(metas)}")
    ref = metas[reference_gear]
    common = ("past", "future", "sample_time_s", "ridge", "input_scale", "output_scale")
    for gear, m in metas.items():
        differ = [k for k in common if m[k] != ref[k]]
        if differ:
            raise ValueError(f"gear {gear}: {differ} differ from gear {reference_gear}'s")
    out = {k: v for k, v in ref.items() if k not in PER_GEAR_KEYS}
    out["format"] = FORMAT_GEARS
    out["gears"] = sorted(metas)
    out["reference_gear"] = reference_gear
    for key in PER_GEAR_KEYS:
        out[key] = {str(g): metas[g].get(key) for g in sorted(metas)}
    return out


def save_predictors(path: Path, preds: Mapping[str, SubspacePredictor] | Mapping[
                        int, Mapping[str, SubspacePredictor]],
                    meta: dict[str, object]) -> None:
    """Write predictors and metadata to one ``.npz`` (metadata also as ``.json``).

    :param preds: operating point -> predictor (format 1), or gear -> those
        (format 2, ``meta`` from :func:`gears_meta`).
    """
    arrays = {}
    for key, value in preds.items():
        pairs = value.items() if isinstance(value, Mapping) else [("", value)]
        for name, p in pairs:
            full = f"g{key}_{name}" if name else str(key)
            arrays[f"{full}_l_w"] = p.l_w
            arrays[f"{full}_l_u"] = p.l_u
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, meta=np.array(json.dumps(meta)), **arrays)  # type: ignore[arg-type]
    path.with_suffix(".json").write_text(json.dumps(meta, indent=2) + "\n")
