"""The realtime loop's garbage-collection policy: Python's cyclic collector runs
only in a tick's slack.

Left to itself, the collector starts wherever an allocation trips its threshold,
in the middle of a read or a step, and can make the next tick late. Under
:func:`automatic_gc_off` it never starts by itself (objects alive at the start
are frozen, never traversed again, unless the caller froze them already); after
each tick's work :meth:`SlackCollector.collect` runs the oldest generation over
gc's own threshold (not CPython's extra rule that holds a full collection back
until a quarter of the long-lived objects are new) when at least
:data:`GC_SLACK_S` is left before the next tick, and without that slack only a
generation :data:`GC_OVERDUE_FACTOR` times over its threshold (an overloaded
node must not grow its garbage without bound). openpilot's realtime processes
switch the collector off altogether.
"""

from __future__ import annotations

import gc
from collections.abc import Callable, Iterator
from contextlib import contextmanager

from dbc.runtime.stats import RuntimeStats

#: realtime: a cyclic garbage collection starts after the node's work only with at
#: least this much of the tick left (a young-generation pass: tens of us, a few
#: hundred with three processes on two cores; a full one can take longer); started
#: by the allocator in the middle of a read or a step it could make the next tick late
GC_SLACK_S = 0.0004
GC_OVERDUE_FACTOR = 10  # x gc's threshold: then collected even without the slack


@contextmanager
def automatic_gc_off(manage: bool) -> Iterator[bool]:
    """Collect once, freeze what is alive and switch automatic collection off for
    the block; on again (and unfrozen) after it. Yields whether gc is managed:
    not if ``manage`` is false, nor if gc is off already (e.g. inside another
    managed loop), which then leaves gc alone; a caller's ``gc.freeze()`` is kept.
    """
    managed = manage and gc.isenabled()
    freeze = managed and gc.get_freeze_count() == 0  # not undoing a caller's freeze
    try:
        if managed:
            gc.collect()
            if freeze:  # the node's set-up (contract, tables) is never traversed again
                gc.freeze()
            gc.disable()
        yield managed
    finally:
        if freeze:
            gc.unfreeze()
        if managed:
            gc.enable()


class SlackCollector:
    """Runs the collector after a tick's work, counted in the node's stats
    (``gc_collections``, ``gc_max_s``).

    :param clock: the loop's wall clock, s.
    :param collect: ``gc.collect`` (a test hook).
    """

    def __init__(
        self,
        stats: RuntimeStats,
        clock: Callable[[], float],
        collect: Callable[[int], int] = gc.collect,
    ) -> None:
        self.stats = stats
        self.clock = clock
        self._collect = collect

    def collect(self, next_due: float) -> None:
        """Collect the oldest generation over its threshold (as gc picks it), if the
        tick has :data:`GC_SLACK_S` left before ``next_due``; without the slack only
        a generation :data:`GC_OVERDUE_FACTOR` times over its threshold."""
        counts, thresholds = gc.get_count(), gc.get_threshold()
        factor = 1 if next_due - self.clock() >= GC_SLACK_S else GC_OVERDUE_FACTOR
        generation = next(
            (g for g in (2, 1, 0) if thresholds[g] and counts[g] > factor * thresholds[g]),
            None,
        )
        if generation is None:
            return
        started = self.clock()
        self._collect(generation)
        took = self.clock() - started
        stats = self.stats
        stats.gc_collections += 1
        if took > stats.gc_max_s:
            stats.gc_max_s = took
