"""Shift control strategies: one controller object per phase (see :mod:`.base`).

Strategies are registered by name; :func:`make_strategy` builds a fresh one.
``imsr`` (the paper's method, :mod:`tcu.strategies.imsr`) is built on use.
"""

from __future__ import annotations

from collections.abc import Callable

from tcu.params import TcuParams
from tcu.strategies import none, pid
from tcu.strategies.base import PhaseController, PhaseInputs, Strategy, StrategyId


def _build_imsr(params: TcuParams) -> Strategy:
    # imported on use: tcu.imsr builds on the none/pid phase controllers of this package
    from tcu.strategies import imsr

    return imsr.build(params)


#: Strategy builders by name.
FACTORIES: dict[str, Callable[[TcuParams], Strategy]] = {
    "none": none.build,
    "pid": pid.build,
    "imsr": _build_imsr,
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


__all__ = [
    "FACTORIES",
    "NAMES",
    "PhaseController",
    "PhaseInputs",
    "Strategy",
    "StrategyId",
    "StrategyUnavailableError",
    "make_strategy",
]
