"""A recorded reference of the built-in scenarios' behaviour, for the scenario files that
replace their code (tests/unit/bench/test_scenario_files.py).

Each scenario is driven by a small fake bus, the same code before and after the files:
every 50 ms it turns the scenario's last :class:`~bench.scenarios.BenchCommand` into the
next :class:`~bench.scenarios.Observation` (a gear request is granted 300 ms later, a
disengage request gives neutral, the input shaft and the vehicle speed up under a
positive demand and slow down under a negative one). What the scenario returns at each
tick, its plant settings, its first command, its settings and its expected length are
the reference. ``python tests/support/scenario_reference.py`` writes it (run on the
code the files replace, commit 2d06d99).
"""

from __future__ import annotations

import dataclasses
import json
import sys
from pathlib import Path
from typing import Any

from bench import scenarios
from bench.scenarios import BenchCommand, Observation, Scenario
from dbc.enums import Phase, RunState

REFERENCE = Path(__file__).parents[1] / "unit" / "bench" / "data" / "scenario_reference.json"
#: the cases: a built-in name with typed --set values
CASES: list[tuple[str, dict[str, Any]]] = [
    *[(name, {}) for name in scenarios.SCENARIOS],
    ("sim1", {"torque_demand_nm": 1500.0, "timeout_s": 5.0, "mass_kg": 9200.0}),
    ("sim3-param", {"seed": 7, "actuator_scale": 1.2, "shift_noise_std_n": 50.0}),
    ("bench-decel", {"torque_demand_nm": 900.0, "grade_deg": -2.0}),
    ("bench-accel", {"timeout_s": 20.0}),
]
#: gearbox ratios, only for the fake input-shaft speed
_RATIO = {1: 14.0, 2: 10.0, 3: 7.5, 4: 5.5, 5: 4.0, 6: 3.0, 7: 2.2, 8: 1.6}
_SHIFT_MS = 300


#: a command's fields, in the order of each recorded row
FIELDS = [f.name for f in dataclasses.fields(BenchCommand)]


def _command_row(command: BenchCommand) -> list[Any]:
    """A command as a row of :data:`FIELDS` (enums as their numbers)."""
    values = dataclasses.astuple(command)
    return [int(v) if isinstance(v, int) and not isinstance(v, bool) else v for v in values]


def drive(scenario: Scenario, limit_ms: int = 200_000) -> list[list[Any]]:
    """The scenario's commands over the fake bus, one per 50 ms tick, until it ends."""
    plant = scenario.plant_settings()
    gear = int(plant["gear"])
    speed_kmh = float(plant["vehicle_speed_kmh"])
    shift_number = 0
    busy_until: int | None = None
    pending = gear
    out: list[list[Any]] = []
    for t_ms in range(0, limit_ms, 50):
        rpm = speed_kmh * _RATIO.get(gear, 0.0) * 8.0 if gear else 0.0
        # no frame heard yet during the first 100 ms: None, as on a bus
        obs = Observation(
            t_ms=t_ms,
            current_gear=None if t_ms < 100 else gear,
            tcu_phase=None if t_ms < 100 else (Phase.IDLE if busy_until is None else 1),
            shift_number=shift_number,
            fail_reason=0,
            input_speed_rpm=None if t_ms < 100 else rpm,
            vehicle_speed_kmh=None if t_ms < 100 else speed_kmh,
        )
        command = scenario.update(obs)
        out.append(_command_row(command))
        if command.run_state == RunState.END:
            break
        if busy_until is not None and t_ms >= busy_until:
            gear, busy_until, shift_number = pending, None, shift_number + 1
        wanted = 0 if command.disengage else command.requested_gear
        if busy_until is None and wanted != gear:
            pending, busy_until = wanted, t_ms + _SHIFT_MS
        speed_kmh = max(0.0, speed_kmh + command.driver_torque_nm * 1e-4)
    return out


def record(name: str, values: dict[str, Any]) -> dict[str, Any]:
    """One case's reference."""
    scenario = scenarios.build(name, values)
    return {
        "scenario": name,
        "values": values,
        "class": type(scenario).__name__,
        "settings": dataclasses.asdict(scenario.settings),
        "plant_settings": scenario.plant_settings(),
        "initial_command": _command_row(scenario.initial_command()),
        "expected_s": scenario.expected_s(),
        "commands": drive(scenarios.build(name, values)),
    }


def main() -> int:
    cases = [record(name, values) for name, values in CASES]
    REFERENCE.parent.mkdir(exist_ok=True)
    lines = ",\n".join(json.dumps(case) for case in cases)
    REFERENCE.write_text(f'{{"fields": {json.dumps(FIELDS)},\n"cases": [\n{lines}\n]}}\n')
    print(f"{REFERENCE}: {len(cases)} cases, "
          f"{sum(len(c['commands']) for c in cases)} commands", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
