"""Node runtime: one node code under three clocks (DESIGN.md section 4).

The code is in :mod:`dbc.runtime.lockstep` for now (moved from ``dbc/runtime.py``;
split by concern in the next commit); its names are re-exported here.
"""

from dbc.runtime.lockstep import (
    GC_OVERDUE_FACTOR,
    GC_SLACK_S,
    JOIN_RESEND_S,
    JOIN_TIMEOUT_S,
    LOCKSTEP_TIMEOUT_S,
    MASTER_NODE,
    SYNC_RESEND_S,
    TICK_S,
    WATCHDOG_S,
    AckKind,
    CanNode,
    LockstepMaster,
    LockstepParticipant,
    Node,
    RealtimeLoop,
    RuntimeStats,
    Schedule,
    SimState,
    StopFlag,
    _SimFrames,
    default_participants,
    run_inproc,
)

__all__ = [
    "GC_OVERDUE_FACTOR",
    "GC_SLACK_S",
    "JOIN_RESEND_S",
    "JOIN_TIMEOUT_S",
    "LOCKSTEP_TIMEOUT_S",
    "MASTER_NODE",
    "SYNC_RESEND_S",
    "TICK_S",
    "WATCHDOG_S",
    "AckKind",
    "CanNode",
    "LockstepMaster",
    "LockstepParticipant",
    "Node",
    "RealtimeLoop",
    "RuntimeStats",
    "Schedule",
    "SimState",
    "StopFlag",
    "_SimFrames",
    "default_participants",
    "run_inproc",
]
