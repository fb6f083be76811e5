"""``bench identify``: the excitation experiment over the bus -> the IMSR predictor file.

For each gear of ``--gears`` (default 1..8) and each operating point of
:data:`tcu.excitation.EXPERIMENTS` the bench starts the plant in that state (the gear at
the speed that keeps the point's input shaft speed, :func:`tcu.excitation.point_in_gear`)
and the TCU in its identification mode (``tcu --excite POINT --excite-gear N``), on the
chosen transport and clock like ``bench run``, and records every frame
(``DIR/logs/identify-<point>-g<N>-excite.blf``). Every gear uses the same seeds (point
``i``: ``seed + i``). The samples are rebuilt from the log alone, as an engineer would
from a bench recording:

* ``y(k)``: the feedback frames (EEC1, MG1_STAT, CLU_STAT, EMT_SENS2) stamped at or
  before the sample tick ``t_k``, decoded as the TCU decodes them
  (:func:`tcu.node.inputs_from_bus`) -> :func:`tcu.imsr.torque_mpc.measured_outputs`;
* ``u(k)``: the command frames (TSC1, MG1_CMD, CLU_CMD) stamped up to the end of the
  sample, ``t_k + T_s - 1``, decoded as the plant decodes them
  (:func:`plant_node.node.commands_from_bus`): what the plant holds when ``y(k+1)``
  is read.

:func:`bench.predictor_fit.identify_records` turns them into predictors, gear by gear; the
file (format 2, gear-scheduled; one gear: format 1, for every gear) and its metadata
(``.json`` beside it) name the logs, the transport and the command. The
lockstep runs are deterministic, so the same command gives the same file on any
transport (``--check`` compares with an existing file); ``--from-logs DIR`` identifies
again from recorded logs without running anything.
"""

from __future__ import annotations

import argparse
import datetime
import hashlib
import math
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from bench.logread import read_log
from bench.predictor_fit import Record, gears_meta, identify_records, save_predictors
from bench.run import RunError, RunSpec, TcuLaunch, Transport, run_one
from bench.scenarios import BenchCommand, Observation, Scenario, Settings
from dbc import database
from dbc.cli_common import CLOCKS, Clock
from dbc.enums import ClutchState, DriveMode, RunState
from dbc.errors import BusLayerError
from plant_node.node import BusInputs, commands_from_bus
from tcu.excitation import EXPERIMENTS, ExcitationCore, OperatingPoint, point_in_gear
from tcu.imsr.spc import SubspacePredictor
from tcu.imsr.torque_mpc import measured_outputs
from tcu.imsr_params import ImsrParams, TorqueMpcCalibration
from tcu.node import CONSUMES as TCU_CONSUMES
from tcu.node import inputs_from_bus
from tcu.params import TcuParams
from tcu.predictor import OPERATING_POINTS, PredictorSet, default_predictor_path, load_predictors

FEEDBACK = ("EEC1", "MG1_STAT", "CLU_STAT", "EMT_SENS2")
COMMANDS = ("TSC1", "MG1_CMD", "CLU_CMD")
#: the bench ends the run this long after the excitation, ms (two bench ticks)
END_MARGIN_MS = 100
#: predictors from two files agree when their matrices differ by at most this
#: (absolute, scaled units; lockstep runs are deterministic, so only float noise)
CHECK_TOLERANCE = 1e-9
DEFAULT_SEED = 20231
DEFAULT_DURATION_S = 4.0
#: gear whose predictors serve a gear a file lacks (the operating points' own gear)
REFERENCE_GEAR = 5


class IdentificationScenario(Scenario):
    """The bench's side of an experiment: the plant at the operating point, the load
    motor at the scenario's mass, no pedal and no shift request; ends after the
    excitation."""

    name = "identify"

    def __init__(self, settings: Settings, point: OperatingPoint, end_ms: int) -> None:
        super().__init__(settings)
        self.point, self.end_ms = point, end_ms

    def plant_settings(self) -> dict[str, str]:
        out = super().plant_settings()
        out.update(gear=str(self.point.gear), vehicle_speed_kmh=f"{self.point.speed_kmh:g}",
                   engine_on="true")
        return out

    def goal(self) -> str:
        return f"the excitation to {self.end_ms / 1e3:g} s"

    def update(self, obs: Observation) -> BenchCommand:
        if obs.t_ms >= self.end_ms and self.done_at is None:
            self.done_at = obs.t_ms  # the excitation has run to its end: the goal
        return self._command(
            run_state=RunState.END if obs.t_ms >= self.end_ms else RunState.RUN,
            drive_mode=DriveMode.HYBRID,
            requested_gear=self.point.gear,
        )


def record_from_log(log_path: Path, point: OperatingPoint, sample_times_ms: Sequence[int],
                    sample_ms: int) -> Record:
    """Rebuild an experiment's samples from its bus log (module docstring).

    :param log_path: the run's log.
    :param point: its operating point (for the regime check).
    :param sample_times_ms: ticks of the samples.
    :param sample_ms: sample time, ms.
    :raises ValueError: the log lacks feedback or commands before the first sample.
    """
    contract = database.load()
    log = read_log(log_path, contract, (*FEEDBACK, *COMMANDS))
    series = {name: log.get(name) for name in (*FEEDBACK, *COMMANDS)}
    ticks = {name: np.rint(s.t_s * 1000.0).astype(np.int64) for name, s in series.items()}
    ref = contract.reference_torque_nm()
    alive = dict.fromkeys(TCU_CONSUMES, True)

    def latest(name: str, tick: int) -> dict[str, float]:
        i = int(np.searchsorted(ticks[name], tick, side="right")) - 1
        if i < 0:
            raise ValueError(f"{log_path}: no {name} before tick {tick}")
        return {sig: float(values[i]) for sig, values in series[name].signals.items()}

    us, ys, ok = [], [], 0
    want = ClutchState.SLIPPING if point.slipping else ClutchState.LOCKED
    for t in sample_times_ms:
        tcu = inputs_from_bus({name: latest(name, t) for name in FEEDBACK}, alive, ref)
        y = measured_outputs(tcu)
        held = commands_from_bus(BusInputs(
            tsc1=latest("TSC1", t + sample_ms - 1), mg1_cmd=latest("MG1_CMD", t + sample_ms - 1),
            clu_cmd=latest("CLU_CMD", t + sample_ms - 1), sac_cmd=None, bench_ctrl=None), ref)
        us.append((held.engine_torque_request_nm, held.clutch_capacity_request_nm,
                   held.em_torque_request_nm))
        ys.append(y)
        ok += tcu.clutch_state is want and (not point.slipping or y[0] > 0.0)
    return Record(np.array(us), np.array(ys), ok / max(len(sample_times_ms), 1))


def _core(point: str, duration_s: float, seed: int, cal: TorqueMpcCalibration,
          gear: int | None = None) -> ExcitationCore:
    return ExcitationCore.at(point, duration_s, seed, cal.sample_ms, gear=gear)


def run_name(point: str, gear: int | None) -> str:
    """The run (and log) name of an experiment: ``identify-<point>[-g<N>]``."""
    return f"identify-{point}" if gear is None else f"identify-{point}-g{gear}"


def run_experiments(out_dir: Path, transport: str, clock: str, duration_s: float, seed: int,
                    cal: TorqueMpcCalibration, channel: str | None = None,
                    gear: int | None = None) -> dict[str, Path]:
    """Run every operating point's experiment over the bus in one gear; return the logs.

    The point ``OPERATING_POINTS[i]`` uses seed ``seed + i`` (in every gear).

    :param gear: the gear (``tcu --excite-gear``; ``None``: the points' own, and the
        logs' names without the gear).
    :raises RunError: a run failed (one line naming the culprit).
    """
    logs: dict[str, Path] = {}
    for i, name in enumerate(OPERATING_POINTS):
        core = _core(name, duration_s, seed + i, cal, gear)
        scenario = IdentificationScenario(Settings(), core.point, core.end_ms + END_MARGIN_MS)
        launch = TcuLaunch("none", excite=name, excite_seed=seed + i,
                           excite_duration_s=duration_s, excite_gear=gear)
        wall0 = time.perf_counter()
        spec = RunSpec(run_name(name, gear), scenario, launch, out_dir,
                       transport=Transport(transport), clock=Clock(clock), channel=channel)
        result = run_one(spec)
        if result.error is not None or not result.valid:
            raise RunError(f"{run_name(name, gear)}: {result.error or 'run not valid'}")
        sys.stderr.write(f"{run_name(name, gear)}: {result.sim_time_s:.1f} s simulated over "
                         f"{transport} in {time.perf_counter() - wall0:.1f} s, "
                         f"{result.frames} frames, {result.e2e_errors} rejected\n")
        logs[name] = out_dir / result.log
    return logs


def records_from_logs(logs: dict[str, Path], duration_s: float, seed: int,
                      cal: TorqueMpcCalibration, gear: int | None = None,
                      ) -> dict[str, Record]:
    """The records of every operating point in one gear from its log."""
    records = {}
    for i, name in enumerate(OPERATING_POINTS):
        core = _core(name, duration_s, seed + i, cal, gear)
        records[name] = record_from_log(logs[name], core.point, core.sample_times_ms(),
                                        cal.sample_ms)
    return records


def parse_gears(text: str, top_gear: int) -> tuple[int, ...]:
    """``"1-8"``, ``"5"``, ``"1,2,5"`` -> the gears, ascending.

    :raises ValueError: not a list of gears within 1..top_gear.
    """
    gears: set[int] = set()
    for part in text.split(","):
        lo, _, hi = part.strip().partition("-")
        try:
            a, b = int(lo), int(hi or lo)
        except ValueError:
            raise ValueError(f"--gears: {text!r} is not a list of gears (e.g. 1-8, 5, 1,2,5)"
                             ) from None
        if not 1 <= a <= b <= top_gear:
            raise ValueError(f"--gears: {part.strip()!r} is not within 1..{top_gear}")
        gears.update(range(a, b + 1))
    return tuple(sorted(gears))


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _sets(ps: PredictorSet) -> dict[int | None, dict[str, SubspacePredictor]]:
    out: dict[int | None, dict[str, SubspacePredictor]] = {None: ps.predictors}
    if ps.by_gear:
        out = dict(ps.by_gear.items())
    return out


def compare(new: Path, old: Path) -> list[str]:
    """Differences between two predictor files beyond :data:`CHECK_TOLERANCE` (their
    format, gears, reference gear, horizons, scales and every matrix)."""
    a, b = load_predictors(new), load_predictors(old)
    problems = []
    for key in ("format", "past", "future", "sample_time_s", "ridge", "input_scale",
                "output_scale", "gears", "reference_gear"):
        if a.meta.get(key) != b.meta.get(key):
            problems.append(f"{key}: {a.meta.get(key)!r} vs {b.meta.get(key)!r}")
    sa, sb = _sets(a), _sets(b)
    for gear in sa.keys() & sb.keys():
        where = "" if gear is None else f"gear {gear} "
        for name in OPERATING_POINTS:
            pa, pb = sa[gear][name], sb[gear][name]
            if pa.l_w.shape != pb.l_w.shape or pa.l_u.shape != pb.l_u.shape:
                problems.append(f"{where}{name}: shapes differ")
                continue
            diff = max(float(np.max(np.abs(pa.l_w - pb.l_w))),
                       float(np.max(np.abs(pa.l_u - pb.l_u))))
            if diff > CHECK_TOLERANCE:
                problems.append(f"{where}{name}: matrices differ by up to {diff:.3g}")
    return problems


def build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="bench identify",
        description="Excitation experiment over the bus (the TCU in identification mode) "
        "-> subspace predictor file of imsr's torque MPC.",
    )
    ap.add_argument("--out", type=Path, default=None,
                    help="predictor file to write (.npz, metadata also as .json; default: "
                    "spc_predictor.npz in the experiment's folder (--logs); the shipped file "
                    "changes only when named: --out tcu/data/spc_predictor.npz); with "
                    "--check the file to compare with (default: the shipped one)")
    ap.add_argument("--logs", type=Path, default=None, metavar="DIR",
                    help="where the experiment's logs go (default runs/identify-<time>)")
    ap.add_argument("--from-logs", type=Path, default=None, metavar="DIR",
                    help="identify from the logs of an earlier experiment, run nothing")
    ap.add_argument("--transport", choices=[t.value for t in Transport], default="inproc")
    ap.add_argument("--clock", choices=CLOCKS, default="lockstep",
                    help="lockstep (deterministic) or realtime (a HIL bench)")
    ap.add_argument("--channel", default=None, help="bus channel (udp group, vcan0, can0)")
    ap.add_argument("--duration", type=float, default=DEFAULT_DURATION_S,
                    help=f"s of excitation per operating point (default {DEFAULT_DURATION_S:g})")
    ap.add_argument("--seed", type=int, default=DEFAULT_SEED,
                    help=f"excitation seed (default {DEFAULT_SEED}; point i uses seed + i, "
                    "in every gear)")
    ap.add_argument("--gears", default=None, metavar="LIST",
                    help="gears to identify in, e.g. 1-8, 5, 1,2,5 (default 1-8: a "
                    "gear-scheduled file, format 2; one gear: a format-1 file whose "
                    "predictors serve every gear)")
    ap.add_argument("--check", action="store_true",
                    help="do not write --out: identify and compare with it (exit 1 if they "
                    "differ; the new file is kept beside the logs as <out>.check.npz)")
    return ap


def _report(gear: int, meta: dict[str, object]) -> None:
    for name, fit in meta["fit_percent"].items():  # type: ignore[attr-defined]
        share = meta["share_in_regime"][name]  # type: ignore[index]
        sys.stdout.write(f"gear {gear} {name}: held-out fit {fit} % (slip, input torque), "
                         f"{share:.1%} of the samples in the regime\n")


def _logs_of(folder: Path, gear: int) -> dict[str, Path]:
    """An earlier experiment's logs of one gear (``--from-logs``); in the points' own
    gear a log without the gear in its name (before gear scheduling) also serves."""
    logs = {}
    for name in OPERATING_POINTS:
        log = folder / "logs" / f"{run_name(name, gear)}-excite.blf"
        older = folder / "logs" / f"{run_name(name, None)}-excite.blf"
        logs[name] = older if (not log.exists() and gear == EXPERIMENTS[name].gear
                               and older.exists()) else log
    return logs


def main(argv: Sequence[str] | None = None) -> int:
    """``bench identify``."""
    ap = build_parser()
    args = ap.parse_args(argv)
    if not math.isfinite(args.duration) or args.duration <= 0.5:
        ap.error("--duration must be > 0.5 s")
    top = TcuParams().plant.gearbox.top_gear
    try:
        gears = parse_gears(args.gears or f"1-{top}", top)
    except ValueError as exc:
        ap.error(str(exc))
    if len(gears) > 1 and REFERENCE_GEAR not in gears:
        ap.error(f"--gears: a gear-scheduled file needs gear {REFERENCE_GEAR} (it serves the "
                 "gears the file lacks)")
    cal = ImsrParams().torque_mpc
    given = list(argv) if argv is not None else sys.argv[1:]
    all_logs: dict[int, dict[str, Path]] = {}
    if args.from_logs is not None:
        for gear in gears:
            all_logs[gear] = _logs_of(args.from_logs, gear)
            absent = [str(p) for p in all_logs[gear].values() if not p.exists()]
            if absent:
                ap.error(f"--from-logs: no log {absent[0]}")
        source = f"bus logs of an earlier experiment in {args.from_logs}"
    else:
        stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
        out_dir = args.logs if args.logs is not None else Path("runs") / f"identify-{stamp}"
        try:
            for gear in gears:
                all_logs[gear] = run_experiments(out_dir, args.transport, args.clock,
                                                 args.duration, args.seed, cal, args.channel,
                                                 gear)
        except (RunError, BusLayerError) as exc:
            sys.stderr.write(f"bench identify: {exc}\n")
            return 2
        source = (f"bus logs of the excitation experiment ({args.transport}, {args.clock}): "
                  "TCU in identification mode (tcu --excite --excite-gear), plant-node, "
                  "bench recorder")
    by_gear: dict[int, dict[str, SubspacePredictor]] = {}
    metas: dict[int, dict[str, object]] = {}
    try:
        for gear in gears:
            logs = all_logs[gear]
            records = records_from_logs(logs, args.duration, args.seed, cal, gear)
            info: dict[str, object] = {
                "data_source": source,
                "logs": {n: {"file": p.name, "sha256": _sha256(p)} for n, p in logs.items()},
                "operating_points": {n: point_in_gear(EXPERIMENTS[n], gear).__dict__
                                     for n in OPERATING_POINTS},
                "command": " ".join(["bench identify", *given]),
                "seed": args.seed, "duration_s": args.duration,
            }
            by_gear[gear], metas[gear] = identify_records(records, cal, info=info)
            _report(gear, metas[gear])
        preds: Mapping[str, SubspacePredictor] | Mapping[int, Mapping[str, SubspacePredictor]]
        if len(gears) == 1:
            preds, meta = by_gear[gears[0]], metas[gears[0]]
        else:
            preds, meta = by_gear, gears_meta(metas, REFERENCE_GEAR)
    except (OSError, ValueError) as exc:
        sys.stderr.write(f"bench identify: {exc}\n")
        return 2
    log_dir = all_logs[gears[0]][OPERATING_POINTS[0]].parent
    if args.check:
        reference = args.out if args.out is not None else default_predictor_path()
        # the fresh file is kept beside the experiment's logs, for a look at the difference
        fresh = log_dir / f"{Path(reference).stem}.check.npz"
        save_predictors(fresh, preds, meta)
        try:
            problems = compare(fresh, reference)
        except (OSError, ValueError) as exc:
            sys.stderr.write(f"bench identify --check: {exc}\n")
            return 2
        if problems:
            sys.stdout.write(f"--check: {reference} is NOT reproduced: {'; '.join(problems)}\n")
            return 1
        sys.stdout.write(f"--check: {reference} reproduced (matrices within "
                         f"{CHECK_TOLERANCE:g})\n")
        return 0
    out = args.out if args.out is not None else log_dir.parent / "spc_predictor.npz"
    save_predictors(out, preds, meta)
    sys.stdout.write(f"wrote {out} (use it: bench run --predictor {out})\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
