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
  :class:`tcu.imsr_params.TorqueMpcCalibration`), and per gear (format 2): the vehicle
  inertia the clutch and the EM see scales with the ratio squared, and the low gears'
  driveline shuffle is slow and large, so a predictor identified in 5th predicts the
  slip of other gears badly (docs/imsr.md, issue 15 item 2).

Format 1 (one gear): ``<op>_l_w``, ``<op>_l_u`` and a JSON metadata string ``meta``
(horizons, sample time, scaling, operating points, fits, data source, date, command);
its predictors serve every gear. Format 2 (gear-scheduled): ``g<N>_<op>_l_w``,
``g<N>_<op>_l_u`` for each gear of ``meta["gears"]``, and ``meta["reference_gear"]``,
whose predictors serve a gear the file does not hold. :func:`load_predictors` reads
both; :func:`default_predictor_path` is the shipped ``tcu/data/spc_predictor.npz``
(format 2, gears 1..8).

The file is made offline: the TCU in its identification mode (:mod:`tcu.excitation`)
excites the plant over the bus, the bench records the log, rebuilds the samples from it
(:mod:`bench.identify`, ``bench identify``) and fits and writes the predictors
(:mod:`bench.predictor_fit`).
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from tcu.imsr.spc import SubspacePredictor

#: one predictor pair for every gear
FORMAT_SINGLE = 1
#: one predictor pair per gear (``meta["gears"]``, ``meta["reference_gear"]``)
FORMAT_GEARS = 2
FORMAT_VERSION = FORMAT_GEARS
OPERATING_POINTS = ("slip", "locked")
INPUT_NAMES = ("engine_torque_request_nm", "clutch_capacity_request_nm", "em_torque_request_nm")
OUTPUT_NAMES = ("clutch_slip_rad_s", "input_torque_nm")
#: Keys the metadata must have (tested).
META_KEYS = (
    "format", "past", "future", "sample_time_s", "ridge", "inputs", "outputs",
    "input_scale", "output_scale", "operating_points", "fit_percent", "data_source",
    "date", "command", "seed", "duration_s",
)


def parse_scheduled_points(text: str | None) -> tuple[str, ...]:
    """``--gear-scheduled POINTS``: ``"slip,locked"`` -> ``("slip", "locked")`` (in
    :data:`OPERATING_POINTS` order; ``None`` or empty: none).

    :raises ValueError: an unknown operating point (named).
    """
    names = {n.strip() for n in (text or "").split(",") if n.strip()}
    unknown = sorted(names - set(OPERATING_POINTS))
    if unknown:
        raise ValueError(f"--gear-scheduled: unknown operating point {unknown[0]!r}; "
                         f"valid: {', '.join(OPERATING_POINTS)}")
    return tuple(n for n in OPERATING_POINTS if n in names)


def default_predictor_path() -> Path:
    """The shipped predictor file, ``tcu/data/spc_predictor.npz``."""
    return Path(__file__).resolve().parent / "data" / "spc_predictor.npz"


@dataclass(frozen=True)
class PredictorSet:
    """The loaded predictors (scaled units) with their metadata.

    ``predictors`` are the reference gear's (a format-1 file's only ones); ``by_gear``
    holds every gear of a format-2 file (empty for format 1).
    """

    predictors: dict[str, SubspacePredictor]
    meta: dict[str, object]
    input_scale: np.ndarray
    output_scale: np.ndarray
    sample_ms: int
    by_gear: dict[int, dict[str, SubspacePredictor]] = field(default_factory=dict)

    def share_in_regime(self, gear: int, point: str) -> float:
        """Share of the samples of ``gear``'s ``point`` experiment in the intended
        regime, from the metadata (1.0 where the file does not say)."""
        shares = self.meta.get("share_in_regime")
        if self.by_gear and isinstance(shares, dict):
            shares = shares.get(str(gear))
        value = shares.get(point) if isinstance(shares, dict) else None
        return float(value) if isinstance(value, int | float) else 1.0

    @property
    def gears(self) -> tuple[int, ...]:
        """The gears identified in their own gear (empty: one set for every gear)."""
        return tuple(sorted(self.by_gear))

    def for_gear(self, gear: int) -> dict[str, SubspacePredictor]:
        """The predictors of ``gear``: its own if the file has them, else the
        reference gear's (a format-1 file: its only ones)."""
        return self.by_gear.get(gear, self.predictors)


class PredictorError(ValueError):
    """A predictor file the TCU must not use; the message is one line naming the file."""


def _finite_array(p: Path, data: np.lib.npyio.NpzFile, key: str) -> np.ndarray:
    try:
        value = np.asarray(data[key], dtype=float)
    except KeyError:
        raise PredictorError(f"{p}: no array {key}") from None
    except (TypeError, ValueError) as exc:
        raise PredictorError(f"{p}: {key} is not numeric ({exc})") from None
    if not np.all(np.isfinite(value)):
        raise PredictorError(f"{p}: {key} has non-finite values")
    return value


def _scale(p: Path, meta: dict[str, object], key: str, size: int) -> np.ndarray:
    try:
        value = np.asarray(meta[key], dtype=float)
    except (TypeError, ValueError):
        raise PredictorError(f"{p}: {key} is not a list of numbers") from None
    if value.shape != (size,) or not np.all(np.isfinite(value)) or not np.all(value > 0):
        raise PredictorError(f"{p}: {key} must be {size} finite positive numbers")
    return value


def load_predictors(path: Path | str | None = None) -> PredictorSet:
    """Load and check a predictor file (``tcu --predictor FILE``; default: the shipped
    one), of either format (module docstring). Refused unless it is a readable ``.npz``
    of a known format with every metadata key (format 2: its gears and reference gear),
    matrices of the shapes its horizons give, finite values, positive scales and a
    positive sample time that is a whole number of ms.

    :param path: the ``.npz`` file, ``None`` for :func:`default_predictor_path`.
    :raises FileNotFoundError: no such file.
    :raises PredictorError: the file is not a usable predictor file (one line).
    """
    p = Path(path) if path is not None else default_predictor_path()
    if not p.exists():
        raise FileNotFoundError(f"{p}: no such predictor file")
    try:
        raw = p.read_bytes()
        with np.load(io.BytesIO(raw), allow_pickle=False) as data:
            meta = _metadata(p, data)
            past, future = int(meta["past"]), int(meta["future"])  # type: ignore[call-overload]
            m, lo = len(meta["inputs"]), len(meta["outputs"])  # type: ignore[arg-type]
            if past < 1 or future < 1 or m != len(INPUT_NAMES) or lo != len(OUTPUT_NAMES):
                raise PredictorError(f"{p}: horizons or input/output counts out of range")

            def pair(prefix: str) -> dict[str, SubspacePredictor]:
                preds = {}
                for name in OPERATING_POINTS:
                    l_w = _finite_array(p, data, f"{prefix}{name}_l_w")
                    l_u = _finite_array(p, data, f"{prefix}{name}_l_u")
                    if l_w.shape != (future * lo, past * (lo + m)) or l_u.shape != (
                        future * lo,
                        future * m,
                    ):
                        raise PredictorError(f"{p}: {prefix}{name} predictor has the wrong shape")
                    preds[name] = SubspacePredictor(l_w, l_u, past, future, m, lo)
                return preds

            by_gear: dict[int, dict[str, SubspacePredictor]] = {}
            if meta["format"] == FORMAT_SINGLE:
                preds = pair("")
            else:
                gears, ref = meta.get("gears"), meta.get("reference_gear")
                if (not isinstance(gears, list) or not gears
                        or not all(isinstance(g, int) and g >= 1 for g in gears)
                        or len(set(gears)) != len(gears)):
                    raise PredictorError(f"{p}: gears must be a list of distinct gears >= 1")
                if ref not in gears:
                    raise PredictorError(f"{p}: reference_gear {ref!r} is not one of {gears}")
                by_gear = {g: pair(f"g{g}_") for g in gears}
                preds = by_gear[ref]  # type: ignore[index]
    except (OSError, zipfile.BadZipFile, EOFError) as exc:
        raise PredictorError(f"{p}: not a readable predictor archive ({exc})") from None
    except ValueError as exc:
        if isinstance(exc, PredictorError):
            raise
        raise PredictorError(f"{p}: not a predictor file ({exc})") from None
    sample_s = meta["sample_time_s"]
    if not isinstance(sample_s, int | float) or not math.isfinite(sample_s) or sample_s <= 0:
        raise PredictorError(f"{p}: sample_time_s must be a positive number, not {sample_s!r}")
    sample_ms = round(float(sample_s) * 1000)
    if sample_ms < 1 or abs(sample_ms - float(sample_s) * 1000) > 1e-6:
        raise PredictorError(f"{p}: sample_time_s {sample_s!r} is not a whole number of ms")
    meta["sha256"] = hashlib.sha256(raw).hexdigest()
    return PredictorSet(
        preds,
        meta,
        _scale(p, meta, "input_scale", m),
        _scale(p, meta, "output_scale", lo),
        sample_ms,
        by_gear,
    )


def _metadata(p: Path, data: np.lib.npyio.NpzFile) -> dict[str, object]:
    try:
        meta = json.loads(str(data["meta"]))
    except KeyError:
        raise PredictorError(f"{p}: no metadata (meta)") from None
    except json.JSONDecodeError as exc:
        raise PredictorError(f"{p}: metadata is not JSON ({exc.msg})") from None
    if not isinstance(meta, dict):
        raise PredictorError(f"{p}: metadata is not a JSON object")
    if meta.get("format") not in (FORMAT_SINGLE, FORMAT_GEARS):
        raise PredictorError(
            f"{p}: predictor format {meta.get('format')!r}, expected {FORMAT_SINGLE} "
            f"or {FORMAT_GEARS}"
        )
    missing = [k for k in META_KEYS if k not in meta]
    if missing:
        raise PredictorError(f"{p}: metadata lacks {missing}")
    return meta
