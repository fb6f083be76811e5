"""Where a run's results come from: the code version, the DBC and the files loaded.

Every run records them (metrics.json), so a figure can be traced to the code and
the bus contract that produced it.
"""

from __future__ import annotations

import datetime
import functools
import hashlib
import subprocess
from importlib import metadata
from pathlib import Path

from dbc.database import DBC_PATH

DISTRIBUTION = "hev-amt-bench"


@functools.cache
def code_version() -> str:
    """``git describe --always --dirty`` of the checkout the code runs from, else the
    installed distribution's version (a wheel has no git history)."""
    here = Path(__file__).resolve().parent
    try:
        described = subprocess.run(
            ["git", "describe", "--always", "--dirty", "--tags"],
            cwd=here,
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        ).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        described = ""
    if described:
        return f"git:{described}"
    try:
        return metadata.version(DISTRIBUTION)
    except metadata.PackageNotFoundError:
        return "unknown"


def file_sha256(path: Path) -> str:
    """SHA-256 of a file's bytes, hex."""
    return hashlib.sha256(path.read_bytes()).hexdigest()


@functools.cache
def dbc_sha256() -> str:
    """SHA-256 of the DBC the nodes load."""
    return file_sha256(DBC_PATH)


def utc_now() -> str:
    """The current date and time, UTC, ISO 8601 to the second."""
    return datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
