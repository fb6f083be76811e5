"""Child processes of a run: spawned together, never orphaned.

Each child gets ``PR_SET_PDEATHSIG`` (Linux) so it receives SIGTERM if the
bench dies without cleaning up, and :class:`ChildSet` terminates, then kills,
whatever is still running when the ``with`` block ends, whatever the reason.
"""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import IO

_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:  # pragma: no cover - runs in the child
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)
    except (OSError, AttributeError):
        pass


@dataclass
class Child:
    """One spawned node process."""

    name: str
    process: subprocess.Popen[bytes]
    log_path: Path | None

    def returncode(self) -> int | None:
        return self.process.poll()

    def last_error_line(self) -> str:
        """The last non-empty line the child wrote to its log (stderr and stdout)."""
        if self.log_path is None or not self.log_path.exists():
            return ""
        lines = [ln for ln in self.log_path.read_text(errors="replace").splitlines() if ln.strip()]
        return lines[-1] if lines else ""


class ChildSet:
    """Spawns node processes and guarantees they are gone when the block ends.

    :param log_dir: each child's stdout and stderr go to ``log_dir/<name>.log``.
    """

    def __init__(self, log_dir: Path | None = None) -> None:
        self.log_dir = log_dir
        self.children: list[Child] = []
        self._logs: list[IO[bytes]] = []

    def spawn(self, name: str, argv: Sequence[str], env: Mapping[str, str] | None = None) -> Child:
        """Start ``argv`` as child ``name``."""
        log_path = None
        out: int | IO[bytes] = subprocess.DEVNULL
        if self.log_dir is not None:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            log_path = self.log_dir / f"{name}.log"
            handle = log_path.open("wb")
            self._logs.append(handle)
            out = handle
        full_env = dict(os.environ)
        if env:
            full_env.update(env)
        process = subprocess.Popen(
            list(argv),
            stdout=out,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=full_env,
            preexec_fn=_die_with_parent if sys.platform == "linux" else None,  # noqa: PLW1509 - spawned before any thread
        )
        child = Child(name, process, log_path)
        self.children.append(child)
        return child

    def first_dead(self) -> Child | None:
        """A child that exited non-zero, if any."""
        for child in self.children:
            code = child.returncode()
            if code is not None and code != 0:
                return child
        return None

    def death_reason(self) -> str | None:
        """One line naming the first child that exited non-zero, ``None`` if none did."""
        dead = self.first_dead()
        if dead is None:
            return None
        return f"{dead.name} exited with status {dead.returncode()}: {dead.last_error_line()}"

    def death_reason_within(self, timeout_s: float, poll_s: float = 0.05) -> str | None:
        """:meth:`death_reason`, waiting up to ``timeout_s`` for a child to exit (a node
        that aborted the run names the culprit on its way out)."""
        deadline = time.monotonic() + timeout_s
        while True:
            reason = self.death_reason()
            if reason is not None or time.monotonic() >= deadline:
                return reason
            time.sleep(poll_s)

    def wait(self, timeout_s: float) -> bool:
        """Wait for every child to exit; ``False`` if some still run at the deadline."""
        deadline = time.monotonic() + timeout_s
        for child in self.children:
            remaining = deadline - time.monotonic()
            try:
                child.process.wait(timeout=max(remaining, 0.0))
            except subprocess.TimeoutExpired:
                return False
        return True

    def stop(self, grace_s: float = 3.0) -> None:
        """SIGTERM every running child, then SIGKILL what is left after ``grace_s``."""
        for child in self.children:
            if child.process.poll() is None:
                child.process.terminate()
        deadline = time.monotonic() + grace_s
        for child in self.children:
            remaining = max(deadline - time.monotonic(), 0.0)
            try:
                child.process.wait(timeout=remaining)
            except subprocess.TimeoutExpired:
                child.process.kill()
                child.process.wait()
        for handle in self._logs:
            handle.close()
        self._logs.clear()

    def __enter__(self) -> ChildSet:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.stop()
