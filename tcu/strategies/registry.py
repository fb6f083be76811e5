"""The shift control strategies by name: the one list the TCU, its command line and the
bench read (:data:`STRATEGIES`, :data:`STRATEGY_NAMES`).

Each name is its TCU_STAT ``TcuStrategy`` label in lower case (:class:`dbc.enums.StrategyId`,
checked against the DBC) and maps to that id and the strategy's builder;
:func:`make_strategy` builds a fresh one.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from typing import NamedTuple

from dbc.enums import StrategyId
from tcu.params import TcuParams
from tcu.strategies import imsr, none, pid
from tcu.strategies.base import Strategy


class RegisteredStrategy(NamedTuple):
    """A strategy the TCU can run: its TCU_STAT id and its builder."""

    id: StrategyId
    build: Callable[[TcuParams], Strategy]


#: Every strategy by name, in the order none, pid, imsr (the paper's last).
STRATEGIES: Mapping[str, RegisteredStrategy] = {
    "none": RegisteredStrategy(StrategyId.NONE, none.build),
    "pid": RegisteredStrategy(StrategyId.PID, pid.build),
    "imsr": RegisteredStrategy(StrategyId.IMSR, imsr.build),
}

#: The strategy names, in :data:`STRATEGIES`' order (command-line choices, bench runs).
STRATEGY_NAMES: tuple[str, ...] = tuple(STRATEGIES)


class StrategyUnavailableError(ValueError):
    """The strategy name is unknown (one-line message)."""


def make_strategy(name: str, params: TcuParams) -> Strategy:
    """Build a strategy by name.

    :param name: one of :data:`STRATEGY_NAMES`.
    :param params: TCU parameters.
    :raises StrategyUnavailableError: for an unknown name.
    """
    registered = STRATEGIES.get(name)
    if registered is None:
        raise StrategyUnavailableError(
            f"unknown strategy {name!r}; known: {', '.join(STRATEGY_NAMES)}"
        )
    return registered.build(params)


__all__ = [
    "STRATEGIES",
    "STRATEGY_NAMES",
    "RegisteredStrategy",
    "StrategyUnavailableError",
    "make_strategy",
]
