"""Identification experiment of the IMSR torque MPC (paper section 3.1, Appendix A).

``python -m tcu.identify --out FILE`` (``bench identify``) excites the plant in process
around the two operating points of torque unload and recovery, records what the TCU
sees, identifies a subspace predictor for each (:func:`tcu.imsr.spc.identify`) and
saves both with their metadata.

* Inputs ``u = (T_e request, T_cl kinetic capacity request, T_EM request)``, Nm, as the
  commands are held on the bus: TSC1 every 10 ms (J1939 0.125 % of the reference
  torque), MG1_CMD and CLU_CMD every 5 ms (0.1 Nm).
* Outputs ``y = (clutch slip speed omega_e - omega_in, rad/s; torque at the gearbox
  input, Nm)`` from the feedback as it arrives on its DBC cycles and resolutions
  (:func:`tcu.imsr.torque_mpc.measured_outputs`): the slip is the paper's output
  (eq. 11); the input torque is the jerk-bounding output (in gear the vehicle's
  acceleration follows it through the driveline; the TCU has no acceleration signal on
  the bus, DAQ is the bench's).
* Operating points: ``slip`` -- 5th gear at 40 km/h, engine running below the input
  speed, clutch slipping (the clutch drags the engine up: recovery after an engine
  start, and a running engine closing in); ``locked`` -- the same with the clutch
  locked (unload with the engine connected, recovery after the lock).
* Excitation: multi-level pseudo-random steps, bounded, with random hold times of 10 to
  40 ms (the 10 ms TSC1 cycle is the shortest hold that reaches the engine), on all
  three inputs at once, independent seeds. Slipping, the slip is an integrator: a slow
  proportional loop on the engine torque holds it around its operating point (closed
  loop; the excitation dominates it, so the data stay informative).
* Sample time 5 ms (the MPC's, :class:`tcu.imsr_params.TorqueMpcCalibration`).

The file (``.npz``) holds ``<op>_l_w``, ``<op>_l_u`` and a JSON metadata string
``meta`` (horizons, sample time, scaling, operating points, fits, data source, date,
command). :func:`load_predictors` reads it; :func:`default_predictor_path` is the
shipped ``tcu/data/spc_predictor.npz``.
"""

from __future__ import annotations

import argparse
import datetime
import json
import math
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dbc import database
from plant_node.clutch import ClutchMode as PlantClutchMode
from plant_node.config import PlantConfig
from plant_node.electric_machine import EmMode as PlantEmMode
from plant_node.engine import EngineOverrideMode as PlantOverride
from plant_node.params import PlantParams
from plant_node.plant import Plant, PlantCommands, PlantMeasurements
from tcu.imsr.spc import SubspacePredictor, fit_percent, identify, past_vector
from tcu.imsr.torque_mpc import measured_outputs
from tcu.imsr_params import ImsrParams, TorqueMpcCalibration
from tcu.strategies.base import ClutchState, TcuInputs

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
class OperatingPoint:
    """Where an experiment runs and how hard it excites [C].

    Amplitudes are the half-ranges of the random levels around the centre, Nm: large
    enough that the 0.1 Nm and 3.1 Nm (J1939) resolutions and the feedback quantization
    are small beside the responses, small enough that the regime (slipping with the
    slip of one sign, or locked) holds throughout.
    """

    name: str
    gear: int
    speed_kmh: float
    engine_nm: float
    capacity_nm: float
    em_nm: float
    engine_amp_nm: float
    capacity_amp_nm: float
    em_amp_nm: float
    #: Slip the engine loop holds, rad/s (slipping point only).
    slip_ref_rad_s: float = 0.0
    #: Its gain, Nm per rad/s: J_e times 5 rad/s, below the engine's 20 ms delay + 20 ms
    #: lag + 10 ms TSC1 cycle.
    slip_gain: float = 7.6
    #: Before recording: clutch open, engine at 0 Nm for ``release_ms`` (the engine,
    #: started locked to the input shaft, falls behind it), then ``settle_ms`` in
    #: total at the operating point without excitation.
    release_ms: int = 0
    settle_ms: int = 300


EXPERIMENTS = {
    "slip": OperatingPoint("slip", 5, 40.0, 440.0, 350.0, 300.0, 120.0, 120.0, 150.0,
                           slip_ref_rad_s=20.0, release_ms=100, settle_ms=600),
    "locked": OperatingPoint("locked", 5, 40.0, 350.0, 1500.0, 150.0, 150.0, 0.0, 150.0),
}


class _BusHarness:
    """The plant in process with the bus's cycles and resolutions (as the node pair)."""

    def __init__(self, config: PlantConfig) -> None:
        contract = database.load()
        self.plant = Plant(PlantParams(), config)
        self._ref = contract.reference_torque_nm()
        self._cyc = {n: contract.message(n).cycle_ms for n in
                     ("TSC1", "MG1_CMD", "CLU_CMD", "EEC1", "MG1_STAT", "CLU_STAT", "EMT_SENS2")}
        self.tick = 0
        self.held = np.zeros(3)  # commands on the bus: engine, capacity, EM
        self._fb: dict[str, dict[str, object]] = {}

    def j1939(self, torque_nm: float) -> float:
        step = self._ref * 0.125 / 100.0
        return round(torque_nm / step) * step

    def _feedback(self, m: PlantMeasurements) -> None:
        q = _quantize
        fields: dict[str, dict[str, object]] = {
            "EEC1": {"engine_speed_rpm": q(max(m.engine_speed_rpm, 0.0), 0.125),
                     "engine_torque_nm": self.j1939(m.engine_torque_nm)},
            "MG1_STAT": {"em_speed_rpm": q(m.em_speed_rpm, 0.125),
                         "em_torque_nm": q(m.em_torque_nm, 0.1)},
            "CLU_STAT": {"clutch_capacity_nm": q(m.clutch_torque_capacity_nm, 0.1),
                         "clutch_state": ClutchState(int(m.clutch_state))},
            "EMT_SENS2": {"input_shaft_speed_rpm": q(m.gearbox_input_speed_rpm, 0.125),
                          "output_shaft_speed_rpm": q(m.gearbox_output_speed_rpm, 0.125)},
        }
        for name, values in fields.items():
            if self.tick % self._cyc[name] == 0 or name not in self._fb:
                self._fb[name] = values

    def inputs(self) -> TcuInputs:
        """Feedback as the TCU has it now."""
        self._feedback(self.plant.measurements())
        merged: dict[str, object] = {}
        for values in self._fb.values():
            merged.update(values)
        return TcuInputs(**merged, engine_valid=True, em_valid=True,  # type: ignore[arg-type]
                         clutch_valid=True, gearbox_valid=True)

    def step(self, request: np.ndarray) -> None:
        """Latch the requests on their message cycles and advance the plant 1 ms."""
        k = self.tick
        if k % self._cyc["TSC1"] == 0:
            self.held[0] = self.j1939(float(request[0]))
        if k % self._cyc["CLU_CMD"] == 0:
            self.held[1] = _quantize(max(float(request[1]), 0.0), 0.1)
        if k % self._cyc["MG1_CMD"] == 0:
            self.held[2] = _quantize(float(request[2]), 0.1)
        self.plant.advance(PlantCommands(
            engine_override_mode=PlantOverride.TORQUE,
            engine_torque_request_nm=float(self.held[0]),
            em_mode=PlantEmMode.TORQUE, em_torque_request_nm=float(self.held[2]),
            clutch_mode=PlantClutchMode.CAPACITY,
            clutch_capacity_request_nm=float(self.held[1]),
        ), 1e-3)
        self.tick += 1


def _quantize(value: float, step: float) -> float:
    return round(value / step) * step


def _levels(rng: np.random.Generator, n: int, hold_choices: Sequence[int]) -> np.ndarray:
    """Random levels in [-1, 1] held for random numbers of samples."""
    out = np.empty(n)
    k = 0
    while k < n:
        hold = int(rng.choice(hold_choices))
        out[k : k + hold] = rng.uniform(-1.0, 1.0)
        k += hold
    return out


@dataclass
class Record:
    """One experiment's samples at the MPC sample time."""

    u: np.ndarray  # (N, 3) held commands
    y: np.ndarray  # (N, 2) measured outputs
    regime_ok: float  # share of samples in the intended regime


def run_experiment(op: OperatingPoint, duration_s: float, seed: int,
                   cal: TorqueMpcCalibration | None = None) -> Record:
    """Excite the plant at an operating point and record ``u``, ``y`` every sample.

    :param op: operating point and amplitudes.
    :param duration_s: recorded length, s (after a 0.3 s settling).
    :param seed: random seed of the excitation.
    :param cal: MPC calibration (sample time).
    """
    c = cal or TorqueMpcCalibration()
    ts_ms = c.sample_ms
    bus = _BusHarness(PlantConfig(gear=op.gear, vehicle_speed_kmh=op.speed_kmh, engine_on=True))
    rng = np.random.default_rng(seed)
    n = round(duration_s * 1000 / ts_ms)
    holds = (2, 4, 6, 8)  # samples of 5 ms: 10..40 ms
    exc = np.column_stack([_levels(rng, n, holds) for _ in range(3)])
    amp = np.array([op.engine_amp_nm, op.capacity_amp_nm, op.em_amp_nm])
    centre = np.array([op.engine_nm, op.capacity_nm, op.em_nm])
    settle = int(op.settle_ms / ts_ms)
    release = int(op.release_ms / ts_ms)
    us, ys, ok = [], [], 0
    for k in range(-settle, n):
        tcu = bus.inputs()
        y = measured_outputs(tcu)
        request = centre + (amp * exc[k] if k >= 0 else 0.0)
        if k < -settle + release:
            request = np.array([op.engine_nm, 0.0, op.em_nm])  # clutch open: the engine runs up
        elif op.name == "slip":
            request[0] += op.slip_gain * (op.slip_ref_rad_s - y[0])
            request[0] = min(max(request[0], 0.0), 1500.0)
        for _ in range(ts_ms):
            bus.step(request)
        if k >= 0:
            us.append(bus.held.copy())
            ys.append(y)
            want = ClutchState.SLIPPING if op.name == "slip" else ClutchState.LOCKED
            ok += tcu.clutch_state is want and (op.name != "slip" or y[0] > 0.0)
    # u(k) is what was held over the sample after y(k) was read: y(k+1) responds to it
    return Record(np.array(us), np.array(ys), ok / max(n, 1))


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


def identify_all(duration_s: float = 4.0, seed: int = 20231, holdout: float = 0.3,
                 cal: TorqueMpcCalibration | None = None,
                 ) -> tuple[dict[str, SubspacePredictor], dict[str, object]]:
    """Run both experiments, identify, and return predictors and metadata.

    :param duration_s: length of each experiment, s.
    :param seed: excitation seed (the locked experiment uses ``seed + 1``).
    :param holdout: fraction of each record kept out of the identification.
    :param cal: MPC calibration (horizons, ridge, sample time).
    """
    c = cal or TorqueMpcCalibration()
    u_scale, y_scale = scales()
    preds: dict[str, SubspacePredictor] = {}
    fits: dict[str, list[float]] = {}
    regimes: dict[str, float] = {}
    for i, name in enumerate(OPERATING_POINTS):
        rec = run_experiment(EXPERIMENTS[name], duration_s, seed + i, c)
        u, y = rec.u / u_scale, rec.y / y_scale
        cut = int(len(u) * (1.0 - holdout))
        pred = identify(u[:cut], y[:cut], c.past, c.future, c.ridge)
        fits[name] = [round(float(v), 2) for v in held_out_fit(pred, u[cut:], y[cut:])]
        regimes[name] = round(rec.regime_ok, 3)
        preds[name] = identify(u, y, c.past, c.future, c.ridge)  # all data for the file
    meta: dict[str, object] = {
        "format": FORMAT_VERSION, "past": c.past, "future": c.future,
        "sample_time_s": c.sample_ms * 1e-3, "ridge": c.ridge,
        "inputs": list(INPUT_NAMES), "outputs": list(OUTPUT_NAMES),
        "input_scale": u_scale.tolist(), "output_scale": y_scale.tolist(),
        "operating_points": {n: {**EXPERIMENTS[n].__dict__, "share_in_regime": regimes[n]}
                             for n in OPERATING_POINTS},
        "fit_percent": fits,
        "fit_note": f"{c.future}-step-ahead (absolute outputs) on the last {holdout:.0%} of "
                    "each record, predictor identified on the rest",
        "data_source": "plant_node.plant.Plant in process, commands held on their DBC cycles "
                       "and quantized, feedback on its DBC cycles and resolutions",
        "date": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
        "command": "python -m tcu.identify " + " ".join(sys.argv[1:]),
        "seed": seed, "duration_s": duration_s,
    }
    return preds, meta


def save_predictors(path: Path, preds: dict[str, SubspacePredictor],
                    meta: dict[str, object]) -> None:
    """Write predictors and metadata to one ``.npz`` (metadata also as ``.json``)."""
    arrays = {}
    for name, p in preds.items():
        arrays[f"{name}_l_w"] = p.l_w
        arrays[f"{name}_l_u"] = p.l_u
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez(path, meta=np.array(json.dumps(meta)), **arrays)  # type: ignore[arg-type]
    path.with_suffix(".json").write_text(json.dumps(meta, indent=2) + "\n")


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


def main(argv: Sequence[str] | None = None) -> int:
    """``bench identify``: run the experiments, print the fits, write the file."""
    ap = argparse.ArgumentParser(prog="identify", description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=default_predictor_path(),
                    help="predictor file to write (.npz, metadata also as .json)")
    ap.add_argument("--duration", type=float, default=4.0, help="s per operating point")
    ap.add_argument("--seed", type=int, default=20231)
    args = ap.parse_args(argv)
    if not math.isfinite(args.duration) or args.duration <= 0.5:
        ap.error("--duration must be > 0.5 s")
    preds, meta = identify_all(args.duration, args.seed, cal=ImsrParams().torque_mpc)
    given = list(argv) if argv is not None else sys.argv[1:]
    meta["command"] = "python -m tcu.identify " + " ".join(given)
    for name, fit in meta["fit_percent"].items():  # type: ignore[attr-defined]
        sys.stdout.write(f"{name}: held-out fit {fit} % ({', '.join(OUTPUT_NAMES)})\n")
    save_predictors(args.out, preds, meta)
    sys.stdout.write(f"wrote {args.out}\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
