"""Exception hierarchy of the bus layer.

Modelled on python-can's (``CanError`` -> ``CanInitializationError`` ...): one
base class so a CLI can catch everything the bus layer raises and print it as a
single line, and specific classes for the cases callers handle differently.
"""

from __future__ import annotations


class BusLayerError(Exception):
    """Base class of every error raised by the :mod:`dbc` package."""


class ContractError(BusLayerError):
    """The DBC file breaks a rule of the bus contract (missing attribute, bad layout)."""


class EncodeError(BusLayerError):
    """A message could not be packed (unknown message, missing or non-finite signal)."""


class TransportError(BusLayerError):
    """A bus could not be opened or used; the message says how to fix it."""


class LockstepError(BusLayerError):
    """The lockstep protocol failed (a participant went silent, the master aborted)."""

    def __init__(self, message: str, silent_nodes: tuple[str, ...] = ()) -> None:
        super().__init__(message)
        #: DBC names of the nodes that did not answer in time (may be empty).
        self.silent_nodes = silent_nodes
