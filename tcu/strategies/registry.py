"""The shift control strategies by name; :func:`make_strategy` builds a fresh one."""

from __future__ import annotations

from collections.abc import Callable

from tcu.params import TcuParams
from tcu.strategies import imsr, none, pid
from tcu.strategies.base import Strategy

#: Strategy builders by name.
FACTORIES: dict[str, Callable[[TcuParams], Strategy]] = {
    "none": none.build,
    "pid": pid.build,
    "imsr": imsr.build,
}

#: Every strategy name the TCU knows (built or not yet).
NAMES: tuple[str, ...] = ("none", "pid", "imsr")


class StrategyUnavailableError(ValueError):
    """The strategy name is unknown, or known but not built yet (one-line message)."""


def make_strategy(name: str, params: TcuParams) -> Strategy:
    """Build a strategy by name.

    :param name: ``none`` or ``pid``.
    :param params: TCU parameters.
    :raises StrategyUnavailableError: for ``imsr`` (not implemented yet) or an unknown
        name.
    """
    factory = FACTORIES.get(name)
    if factory is None:
        if name in NAMES:
            raise StrategyUnavailableError(
                f"strategy {name!r} is not implemented yet; available: {', '.join(FACTORIES)}"
            )
        raise StrategyUnavailableError(
            f"unknown strategy {name!r}; known: {', '.join(NAMES)}"
        )
    return factory(params)


__all__ = ["FACTORIES", "NAMES", "StrategyUnavailableError", "make_strategy"]
