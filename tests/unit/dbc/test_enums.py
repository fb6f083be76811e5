"""Bus enums against the DBC's value tables: all of them, in one place."""

from __future__ import annotations

from enum import IntEnum

import pytest

from dbc import database, enums
from dbc.errors import ContractError


@pytest.mark.parametrize(
    ("label", "member"),
    [
        ("SpeedSync", "SPEED_SYNC"),
        ("ABSControl", "ABS_CONTROL"),
        ("E2eError", "E2E_ERROR"),
        ("Rail7_8", "RAIL7_8"),
        ("EV", "EV"),
        ("StandardRate10ms", "STANDARD_RATE10MS"),
        ("Gear8", "GEAR8"),
    ],
)
def test_label_to_member(label: str, member: str) -> None:
    assert enums.label_to_member(label) == member


def test_every_value_table_has_exactly_one_enum() -> None:
    contract = database.load()
    tables = [
        (m.name, s.name) for m in contract.db.messages for s in m.signals if s.choices
    ]
    owners = {t: [cls for cls, ts in enums.BUS_ENUMS.items() if t in ts] for t in tables}
    assert {t: len(o) for t, o in owners.items()} == dict.fromkeys(tables, 1)


def test_every_enum_equals_its_tables() -> None:
    contract = database.load()
    for cls, tables in enums.BUS_ENUMS.items():
        for message, signal in tables:
            table = enums.value_table(contract, message, signal)
            assert {m.value: m.name for m in cls} == table, (cls.__name__, message, signal)


def test_a_swapped_member_fails_the_check() -> None:
    class ClutchModeSwapped(IntEnum):  # the first build's plant had FORCE = 0
        FORCE_CONTROL = 0
        OPEN = 1
        CAPACITY_CONTROL = 2

    with pytest.raises(ContractError, match=r"CLU_CMD\.CluMode.*0=OPEN"):
        enums.check_enum(ClutchModeSwapped, (("CLU_CMD", "CluMode"),), database.load())


def test_a_missing_member_fails_the_check() -> None:
    class EmModeShort(IntEnum):
        OFF = 0
        TORQUE = 1

    with pytest.raises(ContractError, match="2=SPEED"):
        enums.bus_enum(("MG1_CMD", "Mg1Mode"))(EmModeShort)
    assert EmModeShort not in enums.BUS_ENUMS


def test_a_signal_without_table_is_refused() -> None:
    with pytest.raises(ContractError, match="no value table"):
        enums.value_table(database.load(), "EEC1", "EngSpeed")


def test_no_module_defines_its_own_copy_of_a_bus_enum() -> None:
    """No IntEnum of the nodes' packages has the members of a bus enum but another identity."""
    import importlib
    import pkgutil

    import bench
    import plant_node
    import tcu

    signatures = {frozenset((m.name, m.value) for m in cls): cls for cls in enums.BUS_ENUMS}
    copies = []
    for package in (tcu, plant_node, bench):
        for info in pkgutil.walk_packages(package.__path__, package.__name__ + "."):
            module = importlib.import_module(info.name)
            for value in vars(module).values():
                if (
                    isinstance(value, type)
                    and issubclass(value, IntEnum)
                    and value not in enums.BUS_ENUMS
                    and frozenset((m.name, m.value) for m in value) in signatures
                ):
                    copies.append(f"{info.name}.{value.__name__}")
    assert copies == []
