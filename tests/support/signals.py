"""Child processes that a test stops with SIGINT."""

from __future__ import annotations

import contextlib
import signal
from collections.abc import Iterator


@contextlib.contextmanager
def sigint_reaches_children() -> Iterator[None]:
    """Children started inside get SIGINT's default action, so Python installs its
    KeyboardInterrupt handler there. A non-interactive shell starts a background job
    (``cmd &``, some CI runners) with SIGINT ignored, children inherit an ignored
    signal through exec, and a Python started that way never sees the test's SIGINT.
    A handled signal is reset to its default at exec, so the test process handles it
    (Python's own handler) while it starts them, and ignores it again after."""
    ignored = signal.getsignal(signal.SIGINT) is signal.SIG_IGN
    if ignored:
        signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        yield
    finally:
        if ignored:
            signal.signal(signal.SIGINT, signal.SIG_IGN)
