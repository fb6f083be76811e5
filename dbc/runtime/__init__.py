"""Node runtime: one node code under three clocks (docs/design.md section 4).

A node (:class:`Node`) is written once: it is handed every frame it hears
(:meth:`Node.receive`, with the time in ms) and, on each of its ticks, returns
the frames to send (:meth:`Node.step`). It never touches a bus or a clock.
The drivers here decide when those calls happen:

``inproc`` (:func:`run_inproc`)
    All nodes in one process, single-threaded, frames handed from node to node
    directly (same bytes, same codec). Order per tick ``k``: the master steps
    (integrates to ``t_k`` and emits what is due at ``k``), then SIM_SYNC(k);
    each participant whose period divides ``k`` steps and sends SIM_ACK(k);
    participants' frames are delivered after every participant has stepped.

``lockstep`` (:class:`LockstepMaster`, :class:`LockstepParticipant`)
    The same order across processes, enforced with SIM_SYNC/SIM_ACK frames on
    the bus. The master (the plant) waits for SIM_ACK(k) from every participant
    whose period divides ``k`` before going on; a participant acts on
    SIM_SYNC(k) having handled everything received before it. A missing ACK
    within the lockstep timeout raises :class:`~dbc.errors.LockstepError`
    naming the silent node. Participants join by sending SIM_ACK (Join) until
    the first SIM_SYNC.

``realtime`` (:class:`RealtimeLoop`)
    No SIM frames: each node runs its schedule on the wall clock (sleep, then
    spin for the last fraction of a millisecond), reads the bus between ticks,
    and counts late ticks, overruns and deadline misses.

Because a participant's step at ``k`` sees exactly the frames sent before
SIM_SYNC(k) under every driver, a run's frames are the same under all three
(per sender; the interleaving of two participants within one tick is not
defined, as on a real bus).

Time seen by a node: in lockstep and inproc, ``now_ms`` passed to
:meth:`Node.receive` is the tick of the last SIM_SYNC (the master's frames
for tick ``k`` arrive while the participant is still at ``k - 1``).

Where each part is (the names the nodes, the bench and the tests use are
re-exported here):

* :mod:`dbc.runtime.node`: :class:`Node`, :class:`CanNode`, :class:`Schedule`,
  :data:`TICK_S`;
* :mod:`dbc.runtime.inproc`: :func:`run_inproc`;
* :mod:`dbc.runtime.lockstep`: :class:`LockstepMaster`, :class:`LockstepParticipant`;
* :mod:`dbc.runtime.sim_protocol`: the SIM_SYNC/SIM_ACK frames
  (:class:`~dbc.runtime.sim_protocol.SimFrames`), the lockstep timings
  (:data:`LOCKSTEP_TIMEOUT_S`, ...), :func:`default_participants` and the run's
  session value (:func:`new_session`, :func:`parse_session`, :func:`session_from_env`); the frames'
  :class:`~dbc.enums.SimState` and :class:`~dbc.enums.AckKind` are
  :mod:`dbc.enums`' (the DBC's value tables);
* :mod:`dbc.runtime.realtime`: :class:`RealtimeLoop`;
* :mod:`dbc.runtime.gc_policy`: the realtime loop's garbage collection in a
  tick's slack (:data:`GC_SLACK_S`, :data:`GC_OVERDUE_FACTOR`);
* :mod:`dbc.runtime.stats`: :class:`RuntimeStats`, :class:`StepTimes` (a node's step
  CPU time);
* :mod:`dbc.runtime.stop_flag`: :class:`StopFlag` (SIGINT/SIGTERM);
* :mod:`dbc.runtime.bus_io`: the drivers' bus reads (transport errors counted,
  the process's own frames recognised).
"""

from dbc.enums import AckKind, SimState
from dbc.runtime.gc_policy import GC_OVERDUE_FACTOR, GC_SLACK_S
from dbc.runtime.inproc import run_inproc
from dbc.runtime.lockstep import LockstepMaster, LockstepParticipant
from dbc.runtime.node import TICK_S, BusReport, CanNode, Node, Schedule
from dbc.runtime.realtime import RealtimeLoop
from dbc.runtime.sim_protocol import (
    FOREIGN_SESSION,
    JOIN_RESEND_S,
    JOIN_TIMEOUT_S,
    LOCKSTEP_TIMEOUT_S,
    MASTER_NODE,
    SESSION_ENV,
    SESSION_UNSET,
    SYNC_RESEND_S,
    WATCHDOG_S,
    default_participants,
    new_session,
    parse_session,
    session_from_env,
)
from dbc.runtime.stats import RuntimeStats, StepTimes
from dbc.runtime.stop_flag import StopFlag

__all__ = [
    "FOREIGN_SESSION",
    "GC_OVERDUE_FACTOR",
    "GC_SLACK_S",
    "JOIN_RESEND_S",
    "JOIN_TIMEOUT_S",
    "LOCKSTEP_TIMEOUT_S",
    "MASTER_NODE",
    "SESSION_ENV",
    "SESSION_UNSET",
    "SYNC_RESEND_S",
    "TICK_S",
    "WATCHDOG_S",
    "AckKind",
    "BusReport",
    "CanNode",
    "LockstepMaster",
    "LockstepParticipant",
    "Node",
    "RealtimeLoop",
    "RuntimeStats",
    "Schedule",
    "SimState",
    "StepTimes",
    "StopFlag",
    "default_participants",
    "new_session",
    "parse_session",
    "run_inproc",
    "session_from_env",
]
