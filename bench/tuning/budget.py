"""The one optimizer budget every tuned strategy gets, and the optimizer run with it.

Both tunings (:mod:`bench.tuning.pid`, :mod:`bench.tuning.eso`) search their gains with
:func:`scipy.optimize.differential_evolution` under the same settings, so that the
comparison of the strategies is fair:

* ``seed`` fixed, ``generations`` x ``popsize`` x (number of gains) candidates, no
  polishing, ``tol = 0`` (every generation runs: the effort is the budget, not luck),
  ``updating="immediate"``, one worker, Latin hypercube initialisation
  (:func:`evolve`);
* the result rounded to three significant digits (:func:`round_significant`), which
  is what the TCU's parameters ship;
* the command lines take ``--generations``, ``--popsize`` and ``--seed``
  (:func:`add_budget_arguments`, :func:`budget_from_arguments`).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np
from scipy.optimize import differential_evolution


@dataclass(frozen=True, slots=True)
class TuningBudget:
    """Optimizer settings: the effort every tuned strategy gets."""

    seed: int = 20231
    generations: int = 25
    #: Population per generation = popsize x number of gains.
    popsize: int = 10
    mutation: tuple[float, float] = (0.5, 1.0)
    recombination: float = 0.7


#: The budget of the shipped gains (pid's and imsr's).
BUDGET = TuningBudget()


def round_significant(value: float, digits: int = 3) -> float:
    """A value rounded to a number of significant digits (0 stays 0).

    :param value: the value.
    :param digits: significant digits, >= 1.
    """
    if value == 0.0:
        return 0.0
    return round(value, digits - 1 - math.floor(math.log10(abs(value))))


def evolve(
    cost: Callable[[np.ndarray], float],
    bounds: Sequence[tuple[float, float]],
    budget: TuningBudget = BUDGET,
) -> np.ndarray:
    """Minimize a cost with differential evolution under a budget (module docstring).

    :param cost: cost of a candidate (one value per searched gain).
    :param bounds: search range of each gain.
    :param budget: optimizer settings.
    :returns: the best candidate found, not rounded.
    """
    result = differential_evolution(
        cost,
        bounds,
        seed=budget.seed,
        maxiter=budget.generations,
        popsize=budget.popsize,
        mutation=budget.mutation,
        recombination=budget.recombination,
        tol=0.0,
        polish=False,
        updating="immediate",
        workers=1,
        init="latinhypercube",
    )
    return np.asarray(result.x)


def add_budget_arguments(parser: argparse.ArgumentParser) -> None:
    """``--generations``, ``--popsize`` and ``--seed``, defaulting to :data:`BUDGET`.

    :param parser: a tuner's command line.
    """
    parser.add_argument("--generations", type=int, default=BUDGET.generations)
    parser.add_argument("--popsize", type=int, default=BUDGET.popsize)
    parser.add_argument("--seed", type=int, default=BUDGET.seed)


def budget_from_arguments(args: argparse.Namespace) -> TuningBudget:
    """:data:`BUDGET` with the command line's ``--generations``, ``--popsize``, ``--seed``.

    :param args: parsed arguments of a parser given :func:`add_budget_arguments`.
    """
    return replace(BUDGET, generations=args.generations, popsize=args.popsize, seed=args.seed)
