"""The verdict of a run: valid or not, and every reason why not.

A run is valid only when nothing a test engineer would distrust happened in it
(docs/design.md section 8): no consumed frame was dropped for its length,
checksum, counter (a repeat, or a step beyond the message's max delta), data or
range at any node; no received stream went INVALID (its E2E state, dbc.e2e_state:
a replay, a second sender with the same address, a burst of corrupt frames); no
message timed out; the TCU
never entered its safe state; every shift completed; no node saw a frame under
its own source address that it did not send; a realtime run stayed within its
deadline-miss budget; the run ran to its end without an error; the scenario reached
its goal (its shifts made: a shift the TCU refused, or one never started by the
run's time-out, is not a completed one). Frames of
unknown ids and frames from senders a node does not accept are counted, not
invalidating: a shared bus has other nodes. Frames lost on the way (a counter
step within the max delta: the next frame was accepted) are counted, not
invalidating: a lost frame is not an attack, and a gap that matters is a time-out.

Everything here is a pure function of the run's figures as ``metrics.json``
carries them, so ``bench report`` and a reader of the file reach the same
verdict.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from dbc import database
from dbc.runtime import BusReport
from plant_node.node import IDENTITIES as PLANT_IDENTITIES

#: rejection kinds (dbc.codec.Reject values) that mean a node dropped a frame it
#: needed: the run's control loops ran on less than the bus carried (counter_skipped:
#: a step beyond the message's max delta; smaller steps are accepted, frames_lost)
INVALIDATING_REJECTS = (
    "wrong_dlc",
    "bad_checksum",
    "counter_repeated",
    "counter_skipped",
    "bad_data",
    "out_of_range",
)
#: counted and reported, not invalidating (a shared bus carries other nodes' traffic)
COUNTED_REJECTS = ("unknown_id", "foreign_source", "not_data_frame")
#: the DBC nodes each reporting process sends as (its source addresses), where that is
#: more than the node of its name: the plant emulator speaks for seven
SENDS_AS: Mapping[str, Sequence[str]] = {"PLANT": PLANT_IDENTITIES}


def source_addresses(node: str) -> str:
    """The source addresses a reporting node sends under, as the DBC gives them
    (``0x03``; the plant's seven); empty for a name the DBC does not know."""
    addresses = database.load().node_address
    return ", ".join(f"0x{addresses[n]:02X}" for n in SENDS_AS.get(node, (node,)) if n in addresses)


@dataclass(frozen=True)
class RunFacts:
    """What the verdict is decided on.

    :param bus: per node (``TCU``, ``PLANT``, ``BENCH``), its own account; a node
        missing here did not report (a process that died, an attached node).
    :param shifts: the metrics' shift entries (``from``, ``to``, ``completed``, ``abort``).
    :param realtime: the run was on the wall clock.
    :param deadline_misses: all nodes' deadline misses (realtime).
    :param miss_budget: misses a valid realtime run may have.
    :param error: the run ended on an error (a node died or went silent).
    :param interrupted: stopped by SIGINT/SIGTERM before its end.
    :param expected_nodes: nodes that must have reported their account.
    :param unfinished: what the scenario asked for and did not get by its end
        (:meth:`bench.scenarios.Scenario.unfinished`; ``None``: it reached its goal).
    """

    bus: Mapping[str, BusReport]
    shifts: Sequence[Mapping[str, object]] = ()
    realtime: bool = False
    deadline_misses: int = 0
    miss_budget: int = 0
    error: str | None = None
    interrupted: bool = False
    expected_nodes: Sequence[str] = ()
    unfinished: str | None = None


def _counts(counts: Mapping[str, int], kinds: Sequence[str] | None = None) -> str:
    items = [(k, n) for k, n in sorted(counts.items()) if n and (kinds is None or k in kinds)]
    return ", ".join(f"{n} {k}" for k, n in items)


def invalid_reasons(facts: RunFacts) -> list[str]:
    """Every reason the run is not valid, in a fixed order; empty when it is valid."""
    reasons: list[str] = []
    if facts.error is not None:
        reasons.append(f"error: {facts.error}")
    if facts.interrupted:
        reasons.append("interrupted before its end")
    for node in facts.expected_nodes:
        if node not in facts.bus:
            reasons.append(f"{node} did not report its bus counters")
    for node, account in sorted(facts.bus.items()):
        dropped = sum(account.rejected.get(k, 0) for k in INVALIDATING_REJECTS)
        if dropped:
            detail = _counts(account.rejected, INVALIDATING_REJECTS)
            reasons.append(f"{node} dropped {dropped} frames it consumes ({detail})")
        for message, times in sorted(account.streams_invalid.items()):
            if times:
                reasons.append(
                    f"{node}: {message} stream invalid {times} time{'s' if times != 1 else ''} "
                    "(counter/checksum errors)"
                )
        if account.address_conflicts:
            addresses = source_addresses(node)
            plural = "es" if "," in addresses else ""
            reasons.append(
                f"{node} ({addresses}) saw {account.address_conflicts} frames under its own "
                f"source address{plural} that it did not send (address conflict: a second sender)"
            )
        if sum(account.timeouts.values()):
            reasons.append(f"{node} timeouts: {_counts(account.timeouts)}")
        if account.safe_state_entries:
            reasons.append(f"{node} entered its safe state {account.safe_state_entries} times")
        # lockstep SIM frames of another session: a second run on the bus, or a forger
        # (refused, never acted on; docs/design.md section 4)
        foreign = account.sim_refused.get("foreign_session", 0)
        if foreign:
            reasons.append(
                f"{node} refused {foreign} SIM frame{'s' if foreign != 1 else ''} of another "
                "session (a second run on the bus, or forged)"
            )
    for shift in facts.shifts:
        if not shift.get("completed"):
            why = shift.get("abort") or "not completed"
            reasons.append(f"shift {shift.get('from')}->{shift.get('to')} not completed ({why})")
    if facts.unfinished is not None:
        reasons.append(f"scenario unfinished: {facts.unfinished}")
    if facts.realtime and facts.deadline_misses > facts.miss_budget:
        reasons.append(
            f"{facts.deadline_misses} deadline misses, over the budget of {facts.miss_budget}"
        )
    return reasons
