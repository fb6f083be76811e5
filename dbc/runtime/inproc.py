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
    wall0, cpu0 = time.perf_counter(), time.process_time()
    tick = 0
    next_report = tick_every if on_tick is not None else -1
    try:
        while True:
            out = master.step(tick)
            out.append(master_sim.sync(tick, SimState.RUN))
            stats[master.identities[0]].frames_sent += len(out)
            for _, node, _ in sims:
                stats[node.identities[0]].frames_received += len(out)
                for msg in out:
                    node.receive(msg, tick - 1)
            produced: list[tuple[Node, list[can.Message]]] = []
            for sim, node, period in sims:
                if tick % period:
                    continue
                frames = node.step(tick)
                frames.append(sim.ack(tick, AckKind.TICK_DONE))
                stats[node.identities[0]].frames_sent += len(frames)
                stats[node.identities[0]].steps += 1
                produced.append((node, frames))
            for sender, frames in produced:
                stats[master.identities[0]].frames_received += len(frames)
                for msg in frames:
                    master.receive(msg, tick)
                for _, node, _ in sims:
                    if node is not sender:
                        stats[node.identities[0]].frames_received += len(frames)
                        for msg in frames:
                            node.receive(msg, tick)
            stats[master.identities[0]].steps += 1
            tick += 1
            if tick == next_report:
                assert on_tick is not None
                on_tick(tick)
                next_report += tick_every
            for s in stats.values():
                s.ticks = tick
            if stop:
                stats[master.identities[0]].interrupted = True
            if master.finished or stop or (max_ticks is not None and tick >= max_ticks):
                # every frame of the last tick is out: tell the participants it is over
                end = master_sim.sync(tick, SimState.END)
                stats[master.identities[0]].frames_sent += 1
                for _, node, _ in sims:
                    node.receive(end, tick - 1)
                break
    finally:
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
        for s in stats.values():
            s.wall_s, s.cpu_s = wall, cpu
    return stats
