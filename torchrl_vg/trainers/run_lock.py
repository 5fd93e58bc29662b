"""One run per folder: an exclusive lock on a run's ``out_dir`` while it trains.

Two runs started on one folder would write each other's checkpoints and config; the second must be
refused at once. The lock is an OS file lock (``fcntl.flock``) on ``<out_dir>/run.lock``, so it is
released when its process ends in any way (a crash or ``kill -9`` included): a lock file left by a
dead process is taken over, with a message naming that process. The file holds the owner's PID and
host for the messages. POSIX only (the library's envs are too).
"""

from __future__ import annotations

import fcntl
import logging
import os
import socket
from pathlib import Path

logger = logging.getLogger(__name__)


class RunLockedError(RuntimeError):
    """Another live process holds the folder's lock."""


class RunLock:
    """An exclusive lock on a run folder, held from :meth:`acquire` (or ``with``) to :meth:`release`.

    Args:
        folder: the run's ``out_dir`` (created if missing).

    Examples:
        >>> import tempfile
        >>> folder = tempfile.mkdtemp()
        >>> with RunLock(folder):
        ...     RunLock(folder).acquire()
        Traceback (most recent call last):
        ...
        torchrl_vg.trainers.run_lock.RunLockedError: out_dir=... is in use by process ... on ...: wait for it to end, stop it, or give another out_dir
        >>> with RunLock(folder) as lock:   # released at the end of the first block: free again
        ...     lock.held
        True
    """

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        self.path = self.folder / "run.lock"
        self._fd: int | None = None

    @property
    def held(self) -> bool:
        return self._fd is not None

    def acquire(self) -> RunLock:
        if self._fd is not None:
            return self
        try:
            self.folder.mkdir(parents=True, exist_ok=True)
            fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as err:
            raise PermissionError(f"out_dir={self.folder} cannot be written ({err.strerror}): give a writable out_dir") from err
        previous = os.read(fd, 256).decode(errors="replace").split()
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            owner = f"process {previous[0]} on {previous[1]}" if len(previous) >= 2 else "another process"
            raise RunLockedError(f"out_dir={self.folder} is in use by {owner}: wait for it to end, stop it, or give another out_dir") from None
        if len(previous) >= 2:  # a lock file whose process is gone: ours now
            logger.warning("%s was left by process %s on %s, which has ended: taking it over", self.path, previous[0], previous[1])
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()} {socket.gethostname()}\n".encode(), 0)
        self._fd = fd
        return self

    def release(self) -> None:
        if self._fd is None:
            return
        try:
            os.ftruncate(self._fd, 0)  # an empty file: nobody to name as its owner
            fcntl.flock(self._fd, fcntl.LOCK_UN)
        finally:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> RunLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()

    def __del__(self) -> None:  # a run that raised in-process frees its folder once its frame is gone
        self.release()
