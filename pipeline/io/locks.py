"""Advisory file locks (fcntl) for processes sharing one output folder: two renders started at
once must not both simulate into the same `sim/`, nor lose each other's run-report entries.

POSIX `fcntl` locks are held by the process and released by the kernel when it dies (kill -9
included), so a crashed run never leaves a folder locked. NFS honours them through lockd.
"""

from __future__ import annotations

import fcntl
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


@contextmanager
def file_lock(path: Path) -> Iterator[None]:
    """Hold an exclusive lock on `path` (created if missing, never deleted: deleting a lock file
    another process is waiting on would let a third one take a different file's lock)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        fcntl.lockf(fd, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.lockf(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)
