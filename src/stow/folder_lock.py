"""One writer per output folder. Two `stow generate` runs into one folder interleaved their sequences
(seed-3 frames beside seed-4 masks); now the second (a generate or a `stow data merge`) is refused. The lock is an flock on a file in the
folder, so the kernel releases it when its holder dies, however it dies: a killed run's lock is simply
taken by the next one. The file holds the holder's pid, for the refusal's message, and is removed on
release, so a finished folder holds only its data."""

from __future__ import annotations

import fcntl
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

LOCK_NAME = ".stow.lock"


def _lock(path: Path) -> int:
    """An fd holding the flock of the file now at `path` (a run that just released it may have removed it)."""
    while True:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 32).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise ValueError(f"{path.parent} is being written by another stow process (pid {holder}, lock {path}); "
                             "wait for it to finish, or give another --out") from None
        try:
            if os.stat(path).st_ino == os.fstat(fd).st_ino:
                return fd
        except FileNotFoundError:
            pass
        os.close(fd)  # locked a file its holder removed on release: lock the one there now


@contextmanager
def folder_lock(folder: Path) -> Iterator[None]:
    """Hold `folder`'s lock for the block, or raise ValueError naming the live process that holds it."""
    path = Path(folder) / LOCK_NAME
    fd = _lock(path)
    try:
        os.ftruncate(fd, 0)
        os.write(fd, str(os.getpid()).encode())
        yield
    finally:
        path.unlink(missing_ok=True)  # while still locked, so no one holds a lock on a removed file
        os.close(fd)
