"""The subspace predictor file of the IMSR torque MPC (paper section 3.1, Appendix A),
as the TCU loads it.

* Inputs ``u = (T_e request, T_cl kinetic capacity request, T_EM request)``, Nm, as the
  plant holds them from the bus (TSC1 every 10 ms at J1939's 0.125 % of the reference
  torque, MG1_CMD and CLU_CMD every 5 ms at 0.1 Nm).
* Outputs ``y = (clutch slip speed omega_e - omega_in, rad/s; torque at the gearbox
  input, Nm)`` from the feedback frames as the TCU decodes them
  (:func:`tcu.imsr.torque_mpc.measured_outputs`): the slip is the paper's output
  (eq. 11); the input torque is the jerk-bounding output (in gear the vehicle's
  acceleration follows it through the driveline; the TCU has no acceleration signal on
  the bus, DAQ is the bench's).
* One predictor per operating point (``slip``, ``locked``), sample time 5 ms (the MPC's,
  :class:`tcu.imsr_params.TorqueMpcCalibration`).

The file (``.npz``) holds ``<op>_l_w``, ``<op>_l_u`` and a JSON metadata string
``meta`` (horizons, sample time, scaling, operating points, fits, data source, date,
command). :func:`load_predictors` reads it; :func:`default_predictor_path` is the
shipped ``tcu/data/spc_predictor.npz``.

The file is made offline: the TCU in its identification mode (:mod:`tcu.excitation`)
excites the plant over the bus, the bench records the log, rebuilds the samples from it
(:mod:`bench.identify`, ``bench identify``) and fits and writes the predictors
(:mod:`bench.predictor_fit`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tcu.imsr.spc import SubspacePredictor

FORMAT_VERSION = 1
OPERATING_POINTS = ("slip", "locked")
INPUT_NAMES = ("engine_torque_request_nm", "clutch_capacity_request_nm", "em_torque_request_nm")
OUTPUT_NAMES = ("clutch_slip_rad_s", "input_torque_nm")
#: Keys the metadata must have (tested).
META_KEYS = (
    "format", "past", "future", "sample_time_s", "ridge", "inputs", "outputs",
    "input_scale", "output_scale", "operating_points", "fit_percent", "data_source",
    "date", "command", "seed", "duration_s",
)


def default_predictor_path() -> Path:
    """The shipped predictor file, ``tcu/data/spc_predictor.npz``."""
    return Path(__file__).resolve().parent / "data" / "spc_predictor.npz"


@dataclass(frozen=True)
class PredictorSet:
    """The loaded predictors (scaled units) with their metadata."""

    predictors: dict[str, SubspacePredictor]
    meta: dict[str, object]
    input_scale: np.ndarray
    output_scale: np.ndarray
    sample_ms: int


def load_predictors(path: Path | str | None = None) -> PredictorSet:
    """Load a predictor file (``tcu --predictor FILE``; default: the shipped one).

    :param path: the ``.npz`` file, ``None`` for :func:`default_predictor_path`.
    :raises FileNotFoundError: no such file.
    :raises ValueError: the file is not a predictor file of this format.
    """
    p = Path(path) if path is not None else default_predictor_path()
    with np.load(p, allow_pickle=False) as data:
        meta = json.loads(str(data["meta"]))
        if meta.get("format") != FORMAT_VERSION:
            raise ValueError(f"{p}: predictor format {meta.get('format')!r}, "
                             f"expected {FORMAT_VERSION}")
        missing = [k for k in META_KEYS if k not in meta]
        if missing:
            raise ValueError(f"{p}: metadata lacks {missing}")
        past, future = int(meta["past"]), int(meta["future"])
        m, lo = len(meta["inputs"]), len(meta["outputs"])
        preds = {}
        for name in OPERATING_POINTS:
            l_w, l_u = np.asarray(data[f"{name}_l_w"]), np.asarray(data[f"{name}_l_u"])
            if l_w.shape != (future * lo, past * (lo + m)) or l_u.shape != (future * lo,
                                                                               future * m):
                raise ValueError(f"{p}: {name} predictor has the wrong shape")
            preds[name] = SubspacePredictor(l_w, l_u, past, future, m, lo)
    sample_ms = round(float(meta["sample_time_s"]) * 1000)
    return PredictorSet(preds, meta, np.asarray(meta["input_scale"], float),
                        np.asarray(meta["output_scale"], float), sample_ms)
