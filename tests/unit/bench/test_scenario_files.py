"""Scenario files (bench/scenario_file.py): the built-ins read from their shipped TOML
files reproduce the code they replace (a reference recorded from that code,
tests/support/scenario_reference.py), a file's keys are overridden by --set, a broken file
is one line naming the file and the key."""

from __future__ import annotations

import dataclasses
import json
import shutil
from pathlib import Path
from typing import Any

import pytest
from scenario_reference import FIELDS, REFERENCE, _command_row, drive

from bench import scenario_file, scenarios
from bench.scenarios import SingleShift
from dbc.enums import DriveMode
from plant_node.config import PlantConfig, SettingError, allowed_values, read_settings
from plant_node.params import PlantParams

CASES = json.loads(REFERENCE.read_text())["cases"]
SHIPPED = Path(scenarios.__file__).parent / "scenario_data"
SEVEN = ["sim1", "sim2-heavy", "sim2-light", "sim3-param", "sim3-noise",
         "bench-accel", "bench-decel"]


def test_the_reference_covers_the_seven_built_ins_and_has_the_fields_of_a_command() -> None:
    assert [c["scenario"] for c in CASES if not c["values"]] == SEVEN
    assert FIELDS == [f.name for f in dataclasses.fields(scenarios.BenchCommand)]
    assert json.loads(REFERENCE.read_text())["fields"] == FIELDS


#: what changed in a built-in since the reference was recorded, as the values that give
#: the reference back: sim2 now drives 2 s before its request (500 ms before), so that the
#: TCU's mass and grade estimator has converged at the shift (its file says why)
CHANGED_SINCE: dict[str, dict[str, Any]] = {
    "sim2-heavy": {"request_ms": 500},
    "sim2-light": {"request_ms": 500},
}


@pytest.mark.parametrize("case", CASES, ids=lambda c: f"{c['scenario']}{c['values'] or ''}")
def test_each_built_in_file_reproduces_the_code_it_replaces(case: dict[str, Any]) -> None:
    values = {**CHANGED_SINCE.get(case["scenario"], {}), **case["values"]}
    scenario = scenarios.build(case["scenario"], values)
    assert scenario.origin is not None and scenario.origin.builtin == case["scenario"]
    assert type(scenario).__name__ == case["class"]
    assert dataclasses.asdict(scenario.settings) == case["settings"]
    # the same types too: 25000.0 stays a float in metrics.json, the seed an int
    assert [type(v) for v in dataclasses.asdict(scenario.settings).values()] == [
        type(v) for v in case["settings"].values()]
    plant = scenario.plant_settings()
    # the new plant settings are the file's road load: no extra load and Table 2's
    # coefficients (the plant's defaults before) in every built-in; the others have the
    # same typed values (the code wrote sim3's speed as "40", now "40.0")
    table = allowed_values(PlantConfig)
    vehicle = PlantParams().vehicle
    assert read_settings(plant.items(), table, "-") == {
        **read_settings(case["plant_settings"].items(), table, "-"),
        "extra_load_torque_nm": 0.0,
        "rolling_resistance": vehicle.rolling_resistance,
        "drag_coefficient": vehicle.drag_coefficient,
    }
    assert PlantConfig.from_overrides(plant) == PlantConfig.from_overrides(
        case["plant_settings"])
    assert _command_row(scenario.initial_command()) == case["initial_command"]
    assert scenario.expected_s() == case["expected_s"]
    assert drive(scenarios.build(case["scenario"], values)) == case["commands"]


@pytest.mark.parametrize("name", SEVEN)
def test_the_built_ins_are_read_from_the_shipped_files(name: str) -> None:
    spec = scenarios.SCENARIOS[name]
    assert spec.path == SHIPPED / f"{name}.toml" and spec.builtin == name
    assert spec.sha256 == scenario_file.sha256((SHIPPED / f"{name}.toml").read_bytes())
    # every key is written in the shipped file: nothing rests on a default
    assert spec.given == set(scenarios.keys(spec))


@pytest.mark.parametrize("name", [*SEVEN, "upshift-2-3", "downshift-5-4"])
def test_a_copy_of_a_built_in_file_runs_as_the_built_in(name: str, tmp_path: Path) -> None:
    copy = tmp_path / f"{name}.toml"
    shutil.copy(SHIPPED / f"{name}.toml", copy)
    from_file = scenarios.build(scenarios.load(copy), {"seed": 3})
    from_name = scenarios.build(name, {"seed": 3})
    assert from_file.origin is not None and from_file.origin.builtin is None
    assert from_file.origin.path == str(copy)
    assert from_file.plant_settings() == from_name.plant_settings()
    assert drive(from_file) == drive(from_name)


def test_a_set_overrides_a_file_key(tmp_path: Path) -> None:
    spec = scenarios.load("sim1")
    values = scenarios.parse_sets(
        ["target_gear=6", "start_gear=5", "speed_kmh=55", "drive_mode=hybrid",
         "mass_kg=9200", "request_ms=800", "extra_load_nm=-250.5"], spec)
    scenario = scenarios.build(spec, values)
    assert isinstance(scenario, SingleShift)
    assert (scenario.start_gear, scenario.target_gear, scenario.request_ms) == (5, 6, 800)
    assert scenario.mode_before is DriveMode.HYBRID
    plant = PlantConfig.from_overrides(scenario.plant_settings())
    assert (plant.gear, plant.vehicle_speed_kmh, plant.mass_kg, plant.extra_load_torque_nm) == (
        5, 55.0, 9200.0, -250.5)
    rows = drive(scenario)
    gear = FIELDS.index("requested_gear")
    t_request = 800 // 50  # the first tick at or after the request
    assert {r[gear] for r in rows[:t_request]} == {5} and rows[t_request][gear] == 6
    assert {r[FIELDS.index("extra_load_nm")] for r in rows} == {-250.5}
    # the file is unchanged: a --set is applied to a copy
    assert scenarios.build(spec, {}).plant_settings()["gear"] == "4"


def test_the_flat_set_keys_of_before_the_files_are_unchanged() -> None:
    old = ["mass_kg", "grade_deg", "actuator_scale", "shift_noise_std_n", "seed",
           "torque_demand_nm", "timeout_s"]
    for name in SEVEN:
        assert set(old) <= set(scenarios.keys(scenarios.SCENARIOS[name]))
    assert list(scenarios.Settings.table()) == old


def test_braking_negates_the_demand_and_a_set_demand_replaces_a_profile(tmp_path: Path) -> None:
    decel = scenarios.build("bench-decel", {"torque_demand_nm": 900.0})
    rows = drive(decel)
    assert {r[FIELDS.index("driver_torque_nm")] for r in rows} == {-900.0}
    path = tmp_path / "profile.toml"
    text = (SHIPPED / "sim1.toml").read_text().replace(
        "torque_demand_nm = 800.0", "demand_profile = [[0.0, 100.0], [1.0, 1100.0], [2, 600]]")
    path.write_text(text)
    spec = scenarios.load(path)
    assert spec.profile == ((0.0, 100.0), (1.0, 1100.0), (2.0, 600.0))
    late = scenarios.build(spec, {"request_ms": 5_000})  # drives 5 s before its shift
    demand = [r[FIELDS.index("driver_torque_nm")] for r in drive(late)]
    # linear between the points: 100 + 1000 t over the first second, held after 2 s
    assert demand[:3] == [100.0, 150.0, 200.0]
    assert demand[20] == 1100.0 and demand[30] == pytest.approx(850.0)
    assert set(demand[40:]) == {600.0}
    flat = drive(scenarios.build(spec, {"torque_demand_nm": 500.0}))
    assert {r[FIELDS.index("driver_torque_nm")] for r in flat} == {500.0}


def _sim1_with(tmp_path: Path, old: str, new: str) -> Path:
    text = (SHIPPED / "sim1.toml").read_text()
    assert old in text
    path = tmp_path / "broken.toml"
    path.write_text(text.replace(old, new, 1))
    return path


VALID_START = "start_gear, speed_kmh, engine_on, drive_mode"


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("start_gear = 4", "start_gear = 9",
         "start.start_gear=9: out of range, allowed integers 0..8"),
        ("start_gear = 4", "start_gear = 4.0",
         "start.start_gear=4.0: not an integer, allowed integers 0..8"),
        ("start_gear = 4", "start_gear = \"4\"",
         "start.start_gear=\"4\": not an integer, allowed integers 0..8"),
        ("start_gear = 4", "gear = 4", f"start.gear: unknown key; valid in [start]: {VALID_START}"),
        ("mass_kg = 25000.0", "mass_kg = 0", "vehicle.mass_kg=0: out of range, "
         "allowed 1000..60000 kg"),
        ("mass_kg = 25000.0", "mass_kg = nan",
         "vehicle.mass_kg=nan: not a finite number, allowed 1000..60000 kg"),
        ("engine_on = false", "engine_on = 0",
         "start.engine_on=0: not true or false, allowed true/false (1/0, yes/no, on/off)"),
        ("drive_mode = \"ev\"", "drive_mode = \"electric\"",
         "start.drive_mode=\"electric\": not one of them, allowed one of ev, hybrid, engine"),
        ("target_gear = 5", "target_gear = 4",
         "shift.target_gear=4: the start gear (start.start_gear=4); a shift needs another gear"),
        ("target_gear = 5", "", "shift.target_gear: missing (schedule single needs it)"),
        ("schedule = \"single\"", "schedule = \"double\"",
         "shift.schedule=\"double\": not one of single, sweep, pickup"),
        ("schedule = \"single\"", "", "shift.schedule: missing; give one of single, sweep, pickup"),
        ("request_ms = 500", "request_ms = 500\nshift_rpm = 1500.0",
         "shift.shift_rpm: not a key of schedule single (its own: target_gear, request_ms, "
         "mode_after)"),
        ("request_ms = 500", "request_ms = 40000",
         "shift.request_ms=40000: not before the time-out (run.timeout_s=30.0): the run "
         "would end before the request"),
        ("timeout_s = 30.0", "timeout_s = 0.1", "run.timeout_s=0.1: out of range, allowed "
         "1..600 s"),
        ("seed = 0", "seed = -1", "actuator.seed=-1: out of range, allowed integers "
         "0..4294967295"),
        ("seed = 0", "", ""),  # a key may be left out: its default
        ("[run]", "[runs]", "runs: unknown table; valid: start, vehicle, driver, shift, "
         "actuator, run (and name, description at the top)"),
        ("torque_demand_nm = 800.0", "torque_demand_nm = 800.0\nmass_kg = 1.0",
         "driver.mass_kg: belongs in [vehicle]"),
        ("torque_demand_nm = 800.0", "torque_demand_nm = 800.0\ndemand_profile = [[0, 1]]",
         "driver.demand_profile: give it or driver.torque_demand_nm, not both"),
        ("torque_demand_nm = 800.0", "demand_profile = [[0, 1], [0, 2]]",
         "driver.demand_profile[1]: t_s=0 is not after the point before (0.0): times must "
         "increase"),
        ("torque_demand_nm = 800.0", "demand_profile = [[0, 1e5]]",
         "driver.demand_profile[0]: 100000.0 Nm: out of range, allowed -2900..2900 Nm"),
        ("torque_demand_nm = 800.0", "demand_profile = [[0, 1, 2]]",
         "driver.demand_profile[0]: not a [t_s, Nm] pair of numbers"),
        ("torque_demand_nm = 800.0", "demand_profile = []",
         "driver.demand_profile: not a list of [t_s, Nm] points"),
        ("[start]", "[start", "not TOML: Expected ']' at the end of a table declaration "
         "(at line 6, column 7)"),
    ],
)
def test_a_broken_file_is_one_line_naming_the_file_and_the_key(
    tmp_path: Path, old: str, new: str, message: str
) -> None:
    path = _sim1_with(tmp_path, old, new)
    if not message:
        assert scenarios.load(path).values["seed"] == 0
        return
    with pytest.raises(SettingError) as caught:
        scenarios.load(path)
    assert str(caught.value) == f"{path}: {message}"
    assert "\n" not in str(caught.value)


def test_a_sweep_and_a_pickup_are_checked_for_their_own_gears(tmp_path: Path) -> None:
    accel = (SHIPPED / "bench-accel.toml").read_text()
    path = tmp_path / "sweep.toml"
    path.write_text(accel.replace("start_gear = 1", "start_gear = 0"))
    with pytest.raises(SettingError, match=r"sweep\.toml: a sweep shifts between gears 1\.\.8 "):
        scenarios.load(path)
    pickup = (SHIPPED / "sim3-noise.toml").read_text()
    path = tmp_path / "pickup.toml"
    path.write_text(pickup.replace("start_gear = 4", "start_gear = 0"))
    with pytest.raises(SettingError, match=r"pickup\.toml: start\.start_gear=0: a pickup starts"):
        scenarios.load(path)


def test_a_missing_file_and_an_unknown_name_are_one_line(tmp_path: Path) -> None:
    with pytest.raises(SettingError, match=r"nothing\.toml: cannot read: No such file"):
        scenarios.load(tmp_path / "nothing.toml")
    with pytest.raises(ValueError, match=r"^unknown scenario 'sim9'; valid: sim1, "):
        scenarios.load("sim9")


NAMESPACE = ", ".join(scenario_file.namespace())


@pytest.mark.parametrize(
    ("items", "spec", "message"),
    [
        (["gear=5"], None, f"--set gear=5: unknown setting; valid: {NAMESPACE}"),
        (["schedule=sweep"], None,
         "--set schedule=sweep: schedule is given in a scenario file only"),
        (["drive_mode=fast"], None,
         "--set drive_mode=fast: not one of them, allowed one of ev, hybrid, engine"),
        (["target_gear=9"], None, "--set target_gear=9: out of range, allowed integers 0..8"),
        (["shift_rpm=1400"], "sim1",
         "--set shift_rpm=1400: unknown setting; valid: start_gear, speed_kmh, engine_on, "
         "drive_mode, mass_kg, grade_deg, rolling_resistance, drag_coefficient, extra_load_nm, "
         "torque_demand_nm, braking, "
         "target_gear, request_ms, mode_after, actuator_scale, shift_noise_std_n, seed, "
         "timeout_s"),
    ],
)
def test_a_bad_set_is_one_line_listing_the_namespace(
    items: list[str], spec: str | None, message: str
) -> None:
    with pytest.raises(SettingError) as caught:
        scenarios.parse_sets(items, scenarios.load(spec) if spec else None)
    assert str(caught.value) == message


def test_a_set_key_the_schedule_lacks_or_that_disagrees_is_refused_on_build() -> None:
    values = scenarios.parse_sets(["shift_rpm=1400", "target_gear=4"])
    with pytest.raises(SettingError, match=r"^--set shift_rpm: sim1 \(built-in sim1, schedule "
                       r"single\) has no shift_rpm; its keys: start_gear, "):
        scenarios.build("sim1", {"shift_rpm": values["shift_rpm"]})
    with pytest.raises(SettingError, match=r"^built-in sim1 with --set: shift\.target_gear=4: "
                       r"the start gear"):
        scenarios.build("sim1", {"target_gear": values["target_gear"]})


def test_the_keys_take_the_plants_entries_for_what_goes_to_the_plant() -> None:
    plant = allowed_values(PlantConfig)
    table = scenario_file.namespace()
    for ours, theirs in (("start_gear", "gear"), ("speed_kmh", "vehicle_speed_kmh"),
                         ("engine_on", "engine_on"), ("mass_kg", "mass_kg"),
                         ("actuator_scale", "actuator_scale"), ("seed", "seed"),
                         ("rolling_resistance", "rolling_resistance"),
                         ("drag_coefficient", "drag_coefficient")):
        assert table[ours] is plant[theirs]
    # what LMC_CMD carries is a value the plant takes
    extra = table["extra_load_nm"]
    assert isinstance(extra, type(plant["extra_load_torque_nm"]))
    assert plant["extra_load_torque_nm"].lo <= extra.lo and extra.hi <= (
        plant["extra_load_torque_nm"].hi)


def test_the_two_campaign_shifts_are_single_hybrid_shifts_with_the_engine_running() -> None:
    for name, start, target in (("upshift-2-3", 2, 3), ("downshift-5-4", 5, 4)):
        scenario = scenarios.build(name, {})
        assert isinstance(scenario, SingleShift)
        assert (scenario.start_gear, scenario.target_gear) == (start, target)
        assert scenario.engine_on
        assert scenario.mode_before is scenario.mode_after is DriveMode.HYBRID


def test_bench_run_gives_each_run_a_scenario_of_its_own(tmp_path: Path) -> None:
    from bench import cli

    copy = tmp_path / "mine.toml"
    shutil.copy(SHIPPED / "upshift-2-3.toml", copy)
    args = cli.build_parser().parse_args(
        ["run", "--scenario", "bench", "--scenario-file", str(copy), "--scenario", "sim1",
         "--strategy", "all", "--transport", "inproc", "--set", "seed=4"])
    specs = cli._run_specs(args, tmp_path)
    # in the order given, composites expanded, every strategy of each
    assert [(s.scenario_name, s.tcu.label) for s in specs] == [
        (name, strategy) for name in ("bench-accel", "bench-decel", "mine", "sim1")
        for strategy in ("none", "pid", "imsr")]
    # a scenario is a state machine (a sweep counts its gears): never shared by two runs
    assert len({id(s.scenario) for s in specs}) == len(specs)
    assert {s.scenario.settings.seed for s in specs} == {4}
    origin = specs[6].scenario.origin
    assert origin is not None and origin.path == str(copy) and origin.builtin is None


def test_the_api_takes_one_scenario_or_one_file_and_refuses_a_broken_file(
    tmp_path: Path,
) -> None:
    from bench import api

    out = tmp_path / "never"
    with pytest.raises(api.SettingsError, match=r"^give a scenario or a scenario_file"):
        api.run(out_dir=out)
    with pytest.raises(api.SettingsError, match=r"^give a scenario or a scenario_file"):
        api.run("sim1", scenario_file=SHIPPED / "sim1.toml", out_dir=out)
    broken = _sim1_with(tmp_path, "target_gear = 5", "target_gear = 4")
    with pytest.raises(api.SettingsError, match=r"broken\.toml: shift\.target_gear=4: the start"):
        api.run(scenario_file=broken, out_dir=out)
    with pytest.raises(api.SettingsError, match=r"^--set shift_rpm: sim1 \(built-in sim1"):
        api.run("sim1", settings={"shift_rpm": 1500}, out_dir=out)
    assert not out.exists()  # nothing was written


@pytest.mark.parametrize(
    ("flags", "message"),
    [
        (["--scenario-file", "{broken}"],
         "{broken}: shift.target_gear=4: the start gear (start.start_gear=4); a shift needs "
         "another gear"),
        (["--scenario-file", "{missing}"], "{missing}: cannot read: No such file or directory"),
        (["--scenario", "sim1", "--set", "shift_rpm=1400"],
         "--set shift_rpm: sim1 (built-in sim1, schedule single) has no shift_rpm; its keys: "
         "start_gear, speed_kmh, engine_on, drive_mode, mass_kg, grade_deg, "
         "rolling_resistance, drag_coefficient, extra_load_nm, torque_demand_nm, braking, "
         "target_gear, request_ms, mode_after, actuator_scale, "
         "shift_noise_std_n, seed, timeout_s"),
        (["--scenario", "sim1", "--scenario-file", "{copy}"],
         "two scenarios are named sim1 (built-in sim1 and {copy}); give one file another "
         "name (its name key or its file name)"),
    ],
)
def test_bench_run_refuses_a_bad_file_or_set_in_one_line_before_anything_is_written(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], flags: list[str], message: str
) -> None:
    from bench import cli

    paths = {
        "broken": str(_sim1_with(tmp_path, "target_gear = 5", "target_gear = 4")),
        "missing": str(tmp_path / "missing.toml"),
        "copy": str(tmp_path / "copy" / "sim1.toml"),
    }
    Path(paths["copy"]).parent.mkdir()
    shutil.copy(SHIPPED / "sim2-heavy.toml", paths["copy"])  # another scenario, named sim1
    out = tmp_path / "out"
    argv = ["run", *[f.format(**paths) for f in flags], "--transport", "inproc",
            "--out", str(out)]
    assert cli.main(argv) == 2
    captured = capsys.readouterr()
    assert captured.err == f"bench run: {message.format(**paths)}\n"
    assert captured.out == "" and not out.exists()
