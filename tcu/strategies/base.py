"""The per-phase strategy interface: :class:`PhaseController` and :class:`Strategy`.

A strategy is one :class:`PhaseController` per shift phase (docs/design.md section 2: "one
strategy = one object per phase behind a small common interface"). The core calls
``reset(inputs)`` when a phase is entered and ``update(inputs)`` on every tick of it;
every call gets the same :class:`~tcu.signals.PhaseInputs` (decoded feedback, the
shift's context, the supervisor's torque targets, the commands sent on the previous
tick, time) and ``update`` returns complete :class:`~tcu.signals.ActuatorCommands`. The
sequencer decides when a phase ends; a controller never sees the phase table and never
changes phase, so the strategies are interchangeable:

* ``none`` and ``pid`` (this package) use ramps, profiles, feed-forward pulses and PID
  loops;
* ``imsr`` (:mod:`tcu.strategies.imsr`) plugs in the same way: an MPC object for
  TORQUE_UNLOAD and TORQUE_RECOVERY returning engine torque, clutch capacity and EM
  torque, an LQ speed controller with disturbance observer for SPEED_SYNC returning EM
  torque, and a sliding-mode ADRC for PICKUP and ENGAGE returning the shift motor
  voltage. State that spans phases (an observer) is shared by handing the same object
  to two controllers when the strategy is built.

The signal types are :mod:`tcu.signals`'.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping
from dataclasses import dataclass

from dbc.enums import Phase, StrategyId
from tcu.signals import ActuatorCommands, PhaseInputs


class PhaseController(ABC):
    """One strategy's controller for one phase."""

    @abstractmethod
    def reset(self, inputs: PhaseInputs) -> None:
        """Prepare for a new run of the phase (called on its first tick).

        :param inputs: inputs at the phase's first tick.
        """

    @abstractmethod
    def update(self, inputs: PhaseInputs) -> ActuatorCommands:
        """Commands for this tick.

        :param inputs: inputs of this tick.
        """

    def planned_duration_ms(self) -> float | None:
        """How long this run of the phase is planned to take from its first tick, ms,
        ``None`` for no plan (the default). A controller whose plan follows the vehicle
        (imsr's unload: the jerk bound's envelope, longer the lighter the truck) says it
        here, and the sequencer's time-out of the phase is then at least the plan plus
        :attr:`~tcu.params.SequencerParams.planned_timeout_margin_ms`: a planned slow
        unload is not a fault. Valid after :meth:`reset`.
        """
        return None


@dataclass(frozen=True)
class Strategy:
    """A complete strategy: a controller for each of the five shift phases."""

    id: StrategyId
    controllers: Mapping[Phase, PhaseController]

    def controller(self, phase: Phase) -> PhaseController:
        """The controller of a shift phase.

        :param phase: one of the five shift phases.
        :raises KeyError: for IDLE or SAFE_STATE (not run by a strategy).
        """
        return self.controllers[phase]
