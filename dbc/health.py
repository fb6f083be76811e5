"""Message health: per-message reception timeouts with injected time.

A message is *alive* while its last accepted frame is younger than its timeout,
a small multiple of its DBC cycle time, and none of its received streams is
INVALID (:mod:`dbc.e2e_state`: the parser tells, :meth:`MessageHealth.set_invalid`;
an invalid stream is treated like a time-out, counted apart). Time is the node's tick in
milliseconds, passed in by the caller; nothing here reads a clock.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Iterable, Mapping

#: Timeout = TIMEOUT_CYCLES x cycle time, ...
TIMEOUT_CYCLES = 3
#: ... but never less than cycle + TIMEOUT_FLOOR_MS: a Python realtime loop is
#: late by up to ~1.4 ms at p99 on the machines this runs on (docs/design.md 11), so
#: a 1 ms message must not time out on one late tick.
TIMEOUT_FLOOR_MS = 5


def timeout_ms(
    cycle_ms: int, cycles: int = TIMEOUT_CYCLES, floor_ms: int = TIMEOUT_FLOOR_MS
) -> int:
    """Reception timeout of a message with cycle time ``cycle_ms``."""
    return max(cycles * cycle_ms, cycle_ms + floor_ms)


class MessageHealth:
    """Tracks when each watched message was last accepted.

    :param cycles_ms: message name -> DBC cycle time (ms) for every watched message.
    :param timeouts_ms: optional overrides of the derived timeouts.
    """

    def __init__(
        self, cycles_ms: Mapping[str, int], timeouts_ms: Mapping[str, int] | None = None
    ) -> None:
        self.timeout_ms: dict[str, int] = {n: timeout_ms(c) for n, c in cycles_ms.items()}
        if timeouts_ms:
            unknown = set(timeouts_ms) - set(self.timeout_ms)
            if unknown:
                raise KeyError(f"timeouts for unwatched messages: {sorted(unknown)}")
            self.timeout_ms.update(timeouts_ms)
        self._last: dict[str, int | None] = dict.fromkeys(self.timeout_ms)
        self._timed_out: set[str] = set()
        #: messages with an INVALID E2E stream: not alive, whatever their last frame
        self._invalid: set[str] = set()
        #: Number of alive -> timed-out transitions per message (seen by :meth:`check`).
        self.timeouts: Counter[str] = Counter()

    def reset(self) -> None:
        """Forget every reception (all messages become not yet seen)."""
        # in place: the parser writes into this very dict (Parser.parse)
        for name in self._last:
            self._last[name] = None
        self._timed_out.clear()
        self._invalid.clear()

    def set_invalid(self, name: str, invalid: bool) -> None:
        """Mark ``name`` as having an INVALID E2E stream (not alive), or not any more.

        The time-out counter does not count it: the parser counts the stream's fall.
        """
        if invalid:
            self._invalid.add(name)
        else:
            self._invalid.discard(name)

    def invalid(self, name: str) -> bool:
        """True while one of the streams of ``name`` is INVALID."""
        return name in self._invalid

    def seen(self, name: str, now_ms: int) -> None:
        """Record an accepted frame of ``name`` at ``now_ms``."""
        if name in self._last:
            self._last[name] = now_ms

    def last_seen(self, name: str) -> int | None:
        """Tick of the last accepted frame of ``name``, ``None`` if never seen."""
        return self._last[name]

    def alive(self, name: str, now_ms: int) -> bool:
        """True while the last frame of ``name`` is younger than its timeout and its
        streams are valid."""
        last = self._last[name]
        if last is None or now_ms - last > self.timeout_ms[name]:
            return False
        return not (self._invalid and name in self._invalid)

    def check(self, now_ms: int, names: Iterable[str] | None = None) -> tuple[str, ...]:
        """Watched messages (or ``names``) not alive at ``now_ms``.

        A message that was alive and is now missing counts one timeout; one never
        seen is missing but not counted (nothing was lost yet), nor one missing
        because a stream of it is INVALID (the parser counts those).
        """
        missing = []
        invalid = self._invalid
        for name in self.timeout_ms if names is None else names:
            if invalid and name in invalid:
                missing.append(name)
                continue
            last = self._last[name]
            if last is not None and now_ms - last <= self.timeout_ms[name]:
                self._timed_out.discard(name)
                continue
            missing.append(name)
            if last is not None and name not in self._timed_out:
                self._timed_out.add(name)
                self.timeouts[name] += 1
        return tuple(missing)

    def valid(self, now_ms: int, names: Iterable[str] | None = None) -> bool:
        """True when every watched message (or every one of ``names``) is alive."""
        return not self.check(now_ms, names)
