"""Held-out fit of the torque MPC's predictors gear by gear (issue 15 item 2, measuring).

Run: ``.venv/bin/python scripts/predictor_per_gear.py [--out DIR]``. For each operating
point of ``bench identify`` (:data:`tcu.excitation.EXPERIMENTS`, identified in 5th at
40 km/h) and each gear 1..8, the same excitation experiment is run in that gear at the
speed that gives 5th's input shaft speed (40 km/h x i_5 / i_g), in process (lockstep
order, the bus frames of a udp run), with the experiment's seed; its record is split
70/30 as ``bench identify`` splits it. Printed per gear: the 10-step-ahead fit (%,
slip and input torque, :func:`bench.predictor_fit.held_out_fit`) on the last 30 % of
the shipped predictor (identified in 5th) and of one identified on the first 70 % in
that gear, and the share of samples in the intended regime. Changes no file but its
logs (``--out``).

The gear reaches the TCU as ``tcu --excite POINT --excite-gear N`` does
(:func:`tcu.excitation.point_in_gear`), the same experiments ``bench identify`` runs
for the gear-scheduled file.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

from bench.identify import END_MARGIN_MS, IdentificationScenario, record_from_log
from bench.predictor_fit import held_out_fit, scales
from bench.run import RunSpec, TcuLaunch, run_one
from bench.scenarios import Settings
from tcu.excitation import EXPERIMENTS, ExcitationCore
from tcu.imsr.spc import identify
from tcu.imsr_params import TorqueMpcCalibration
from tcu.params import TcuParams
from tcu.predictor import OPERATING_POINTS, load_predictors

SEED, DURATION_S, HOLDOUT = 20231, 4.0, 0.3


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=None, help="folder of the logs (default: a "
                    "temporary one)")
    args = ap.parse_args(argv)
    out = args.out or Path(tempfile.mkdtemp(prefix="predictor-per-gear-"))
    cal, shipped = TorqueMpcCalibration(), load_predictors()
    gearbox = TcuParams().plant.gearbox
    u_scale, y_scale = scales()
    for i, name in enumerate(OPERATING_POINTS):
        point0 = EXPERIMENTS[name]
        for gear in range(1, gearbox.top_gear + 1):
            core = ExcitationCore.at(name, DURATION_S, SEED + i, cal.sample_ms, gear=gear)
            point = core.point
            scenario = IdentificationScenario(Settings(), point, core.end_ms + END_MARGIN_MS)
            launch = TcuLaunch("none", excite=name, excite_seed=SEED + i,
                               excite_duration_s=DURATION_S, excite_gear=gear)
            result = run_one(RunSpec(f"identify-{name}-g{gear}", scenario, launch, out))
            if result.error is not None or not result.valid:
                print(f"{name} gear {gear}: run failed: {result.error or 'not valid'}")
                return 1
            rec = record_from_log(out / result.log, point, core.sample_times_ms(),
                                  cal.sample_ms)
            u, y = rec.u / u_scale, rec.y / y_scale
            cut = int(len(u) * (1.0 - HOLDOUT))
            # the shipped file's reference gear (5th): the predictor every gear used before
            fit_shipped = held_out_fit(shipped.predictors[name], u[cut:], y[cut:])
            own = identify(u[:cut], y[:cut], cal.past, cal.future, cal.ridge)
            fit_own = held_out_fit(own, u[cut:], y[cut:])
            print(f"{name} gear {gear} ({point.speed_kmh:g} km/h, in regime "
                  f"{rec.regime_ok:.0%}): fit slip / input torque %: shipped (gear "
                  f"{point0.gear}) {np.round(fit_shipped, 1).tolist()}, identified in gear "
                  f"{gear} {np.round(fit_own, 1).tolist()}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
