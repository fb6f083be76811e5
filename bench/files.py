"""Files the bench writes: whole or not at all, in folders no other run shares.

A reader (a test engineer, a CI job, ``bench report``) never sees half a
``metrics.json``: every file is written to a temporary name in its folder and
renamed over the old one (``os.replace`` is atomic on one file system), so a
full disk or a kill leaves the previous version, never a truncated one.
"""

from __future__ import annotations

import itertools
import os
from pathlib import Path


class OutputError(OSError):
    """An output cannot be written; the message is one line naming the path."""


def write_atomic(path: Path, data: str | bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and a rename.

    :raises OutputError: the file cannot be written (the old ``path`` is kept).
    """
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    payload = data.encode() if isinstance(data, str) else data
    try:
        with open(tmp, "wb") as out:
            out.write(payload)
            out.flush()
            os.fsync(out.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise OutputError(f"cannot write {path}: {exc.strerror or exc}") from None


def new_run_folder(root: Path, stamp: str) -> Path:
    """A folder ``root/stamp`` that no other run has: ``stamp-2``, ``stamp-3`` ... when
    taken (``mkdir`` without ``exist_ok`` is atomic, so two runs started in the same
    second get different folders).

    :raises OutputError: ``root`` cannot hold a new folder.
    """
    for n in itertools.count(1):
        path = root / (stamp if n == 1 else f"{stamp}-{n}")
        try:
            path.mkdir(parents=True)
            return path
        except FileExistsError:
            continue
        except OSError as exc:
            raise OutputError(f"cannot create {path}: {exc.strerror or exc}") from None
    raise AssertionError("unreachable")  # pragma: no cover


def prepare_folder(path: Path) -> Path:
    """``path`` as an output folder: created if missing, refused if it is a file or
    cannot be written to.

    :raises OutputError: one line naming the path and the reason.
    """
    if path.exists() and not path.is_dir():
        raise OutputError(f"--out {path} is a file, not a folder")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create {path}: {exc.strerror or exc}") from None
    if not os.access(path, os.W_OK | os.X_OK):
        raise OutputError(f"cannot write to {path}: permission denied")
    return path
