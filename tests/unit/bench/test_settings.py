"""``--set`` settings: one table per settings class (field metadata), typed parsing,
one-line errors naming the key, the value and the allowed range."""

from __future__ import annotations

import pytest

from bench import scenarios
from bench.scenario_file import namespace
from bench.scenarios import Settings, parse_sets
from dbc import database
from plant_node.config import (
    Allowed,
    PlantConfig,
    SettingError,
    SettingValue,
    allowed_values,
    format_setting,
)
from plant_node.params import ElectricMachineParams, EngineParams

#: the --set namespace: every key of a scenario file (bench.scenario_file.KEYS)
VALID = ", ".join(namespace())


@pytest.mark.parametrize(
    ("items", "message"),
    [
        (["mass_kg=0"], "--set mass_kg=0: out of range, allowed 1000..60000 kg"),
        (["mass_kg=-1"], "--set mass_kg=-1: out of range, allowed 1000..60000 kg"),
        (["mass_kg=nan"], "--set mass_kg=nan: not a finite number, allowed 1000..60000 kg"),
        (["mass_kg=inf"], "--set mass_kg=inf: not a finite number, allowed 1000..60000 kg"),
        (["mass_kg=1e9"], "--set mass_kg=1e9: out of range, allowed 1000..60000 kg"),
        (["mass_kg=abc"], "--set mass_kg=abc: not a number, allowed 1000..60000 kg"),
        (["grade_deg=90"], "--set grade_deg=90: out of range, allowed -30..30 deg"),
        (["actuator_scale=0"], "--set actuator_scale=0: out of range, allowed 0.5..1.5"),
        (["actuator_scale=-1"], "--set actuator_scale=-1: out of range, allowed 0.5..1.5"),
        (["shift_noise_std_n=1e12"],
         "--set shift_noise_std_n=1e12: out of range, allowed 0..2000 N"),
        (["timeout_s=-1"], "--set timeout_s=-1: out of range, allowed 1..600 s"),
        (["timeout_s=nan"], "--set timeout_s=nan: not a finite number, allowed 1..600 s"),
        (["torque_demand_nm=nan"],
         "--set torque_demand_nm=nan: not a finite number, allowed -2900..2900 Nm"),
        (["seed=1.5"], "--set seed=1.5: not an integer, allowed integers 0..4294967295"),
        (["seed=-1"], "--set seed=-1: out of range, allowed integers 0..4294967295"),
        (["mass_kg=9200", "mass_kg=9300"],
         "--set mass_kg=9300: mass_kg is given twice (also mass_kg=9200)"),
        (["mass=9200"], f"--set mass=9200: unknown setting; valid: {VALID}"),
        (["gear=5"], f"--set gear=5: unknown setting; valid: {VALID}"),  # start_gear
        (["mass_kg"], "--set mass_kg: needs KEY=VALUE"),
        (["=3"], "--set =3: needs KEY=VALUE"),
    ],
)
def test_a_bad_setting_is_one_line_naming_key_value_and_range(
    items: list[str], message: str
) -> None:
    with pytest.raises(SettingError) as caught:
        parse_sets(items)
    assert str(caught.value) == message


def test_settings_parse_to_typed_values() -> None:
    values = parse_sets([" mass_kg = 9200", "seed=3", "timeout_s=1e1", "grade_deg=-2.5"])
    assert values == {"mass_kg": 9200.0, "seed": 3, "timeout_s": 10.0, "grade_deg": -2.5}
    assert [type(v) for v in values.values()] == [float, int, float, float]
    scenario = scenarios.build("sim2-light", values)
    assert scenario.settings.mass_kg == 9200.0 and scenario.settings.seed == 3


def test_every_scenario_builds_and_its_plant_settings_are_in_the_plants_ranges() -> None:
    for name in scenarios.SCENARIOS:
        scenario = scenarios.build(name, {})
        PlantConfig.from_overrides(scenario.plant_settings())


def test_plant_settings_read_back_exactly() -> None:
    # the first build formatted them with :g (six digits): 25000.123456789 became 25000.1
    values = {"mass_kg": 25_000.123456789, "grade_deg": 1e-7, "actuator_scale": 0.9}
    sim1 = scenarios.build("sim1", values)
    plant = PlantConfig.from_overrides(sim1.plant_settings())
    assert (plant.mass_kg, plant.grade_deg, plant.actuator_scale) == (
        25_000.123456789, 1e-7, 0.9)


@pytest.mark.parametrize(
    ("allowed", "value"),
    [
        (Allowed.boolean("-"), True),
        (Allowed.boolean("-"), False),
        (Allowed.integer(0, 2**32 - 1, "-"), 0),
        (Allowed.integer(0, 2**32 - 1, "-"), 2**32 - 1),
        (Allowed.number(-3e3, 3e3, "Nm", "-"), 0.1),
        (Allowed.number(-3e3, 3e3, "Nm", "-"), -2900.0),
        (Allowed.number(-3e3, 3e3, "Nm", "-"), 1 / 3),
    ],
)
def test_a_formatted_setting_parses_back_to_the_same_typed_value(
    allowed: Allowed, value: SettingValue
) -> None:
    back = allowed.parse(format_setting(value))
    assert back == value and type(back) is type(value)


def test_direct_construction_is_checked_by_the_same_table() -> None:
    with pytest.raises(SettingError, match=r"^scenario setting timeout_s=-1\.0: out of range, "
                       r"allowed 1\.\.600 s$"):
        Settings(timeout_s=-1.0)
    with pytest.raises(SettingError, match="scenario setting mass: unknown setting"):
        Settings.with_values(Settings(), {"mass": 9200.0})


def test_the_scenario_takes_the_plants_range_for_what_it_hands_to_the_plant() -> None:
    plant, ours = allowed_values(PlantConfig), Settings.table()
    shared = [name for name in ours if name in plant]
    assert shared == ["mass_kg", "grade_deg", "actuator_scale", "shift_noise_std_n", "seed"]
    assert all(ours[name] is plant[name] for name in shared)  # the same entry, no copy


def _dbc_range(message: str, signal: str) -> tuple[float, float]:
    s = database.load().message(message).message.get_signal_by_name(signal)
    return float(s.minimum), float(s.maximum)


def test_the_ranges_agree_with_the_bus_and_the_plant() -> None:
    plant, ours = allowed_values(PlantConfig), Settings.table()
    # what the bench sends in LMC_CMD and BENCH_CTRL fits the signal
    for allowed, (message, signal) in (
        (ours["mass_kg"], ("LMC_CMD", "VehicleMass")),
        (ours["grade_deg"], ("LMC_CMD", "RoadGrade")),
        (ours["torque_demand_nm"], ("BENCH_CTRL", "DriverTorqueDemand")),
    ):
        lo, hi = _dbc_range(message, signal)
        assert lo <= allowed.lo and allowed.hi <= hi, (message, signal)
    # every extra load LMC_CMD can carry is one the plant takes (Plant.set_load checks)
    lo, hi = _dbc_range("LMC_CMD", "ExtraLoadTorque")
    assert plant["extra_load_torque_nm"].lo <= lo and hi <= plant["extra_load_torque_nm"].hi
    # the driver's demand: up to engine full load plus EM peak, either sign
    most = max(EngineParams().full_load_torque_nm) + ElectricMachineParams().peak_torque_nm
    assert ours["torque_demand_nm"].hi == most == -ours["torque_demand_nm"].lo
    # a cap shorter than the first shift request would cut the run before it shifts: the
    # range's floor is past sim1's and sim3's (0.5 s); sim2 drives 2 s first, and a cap
    # before its request is refused in one line naming both keys
    for name in ("sim1", "sim2-heavy", "sim2-light", "sim3-param", "sim3-noise"):
        scenario = scenarios.build(name, {})
        assert isinstance(scenario, scenarios.SingleShift | scenarios.Pickup)
        if ours["timeout_s"].lo * 1e3 > scenario.request_ms:
            continue
        with pytest.raises(ValueError, match="request_ms=2000: not before the time-out") as err:
            scenarios.build(name, {"timeout_s": ours["timeout_s"].lo})
        assert "\n" not in str(err.value) and name.startswith("sim2")
