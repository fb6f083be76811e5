"""The ``inproc`` clock: every node in this process, in lockstep order (:func:`run_inproc`)."""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence

import can

from dbc.database import Contract
from dbc.enums import AckKind, SimState
from dbc.runtime.node import Node
from dbc.runtime.sim_protocol import SESSION_UNSET, SimFrames
from dbc.runtime.stats import RuntimeStats
from dbc.runtime.stop_flag import StopFlag


def run_inproc(
    contract: Contract,
    master: Node,
    participants: Sequence[tuple[Node, int]],
    max_ticks: int | None = None,
    stop: StopFlag | None = None,
    session: int = SESSION_UNSET,
    on_tick: Callable[[int], None] | None = None,
    tick_every: int = 100,
) -> dict[str, RuntimeStats]:
    """Run master and participants in this process, in lockstep order, no threads.

    :param participants: ``(node, period_ms)`` pairs, in the order they step.
    :param max_ticks: stop after this many ticks even if the master goes on.
    :param session: the run's session value, in every SIM frame (the same frames as
        a lockstep run's over a bus; no foreign frame can reach a node here).
    :param on_tick: called with the tick every ``tick_every`` ticks (progress; the
        loop is hot, so not on every tick).
    :returns: stats per node identity.
    """
    master_sim = SimFrames(contract, master.identities[0], session)
    sims = [
        (SimFrames(contract, node.identities[0], session), node, period)
        for node, period in participants
    ]
    stats = {
        n.identities[0]: RuntimeStats(n.identities[0], "inproc")
        for n in [master, *[p for p, _ in participants]]
    }
    master_stats = stats[master.identities[0]]
    #: per participant: its receive, its stats, the others' (receive, stats), bound once
    node_stats = [stats[node.identities[0]] for _, node, _ in sims]
    receivers = [(node.receive, st) for (_, node, _), st in zip(sims, node_stats, strict=True)]
    others = [
        [(other.receive, st) for (_, other, _), st in zip(sims, node_stats, strict=True)
         if other is not node]
        for _, node, _ in sims
    ]
    master_receive = master.receive
    wall0, cpu0 = time.perf_counter(), time.process_time()
    tick = 0
    next_report = tick_every if on_tick is not None else -1
    try:
        while True:
            out = master.step(tick)
            out.append(master_sim.sync(tick, SimState.RUN))
            master_stats.frames_sent += len(out)
            heard_at = tick - 1
            for receive, st in receivers:
                st.frames_received += len(out)
                for msg in out:
                    receive(msg, heard_at)
            produced: list[tuple[int, list[can.Message]]] = []
            for index, (sim, node, period) in enumerate(sims):
                if tick % period:
                    continue
                frames = node.step(tick)
                frames.append(sim.ack(tick, AckKind.TICK_DONE))
                st = node_stats[index]
                st.frames_sent += len(frames)
                st.steps += 1
                produced.append((index, frames))
            for index, frames in produced:
                master_stats.frames_received += len(frames)
                for msg in frames:
                    master_receive(msg, tick)
                for receive, st in others[index]:
                    st.frames_received += len(frames)
                    for msg in frames:
                        receive(msg, tick)
            master_stats.steps += 1
            tick += 1
            if tick == next_report:
                assert on_tick is not None
                on_tick(tick)
                next_report += tick_every
            for s in stats.values():
                s.ticks = tick
            if stop:
                master_stats.interrupted = True
            if master.finished or stop or (max_ticks is not None and tick >= max_ticks):
                # every frame of the last tick is out: tell the participants it is over
                end = master_sim.sync(tick, SimState.END)
                master_stats.frames_sent += 1
                for receive, _ in receivers:
                    receive(end, tick - 1)
                break
    finally:
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
        for s in stats.values():
            s.wall_s, s.cpu_s = wall, cpu
    return stats
