"""One experiment per results folder: an exclusive ``flock`` on ``RESULTS_LOCK`` in the folder,
held for the whole run. The kernel releases it when the holder's process ends, however it ends
(SIGKILL, the OOM killer, a closed terminal), so a stale lock never blocks the next run. The
file also says who holds it (pid, host, what), for the message a refused run prints.

ROS-free: the experiment takes the lock; ``analyze --out`` and ``calibrate --out`` refuse a
folder a running experiment holds (``refuse_if_held``).
"""

from __future__ import annotations

import fcntl
import json
import os
import socket
import time
from pathlib import Path

RESULTS_LOCK = '.pneu-rig.lock'


class FolderInUseError(ValueError):
    """A results folder is held by a running experiment (the message names its pid and host)."""


def _holder(path: Path) -> dict:
    try:
        return json.loads(path.read_text() or '{}')
    except (OSError, ValueError):
        return {}


def _describe(folder: Path, holder: dict) -> str:
    what = holder.get('purpose', 'another run')
    return (f'results folder {folder} is in use by {what} (pid {holder.get("pid", "?")} on '
            f'{holder.get("host", "?")}): wait for it to end, stop it, or choose another folder')


class ResultsLock:
    """The exclusive lock of a results folder, as a context manager.

    Parameters
    ----------
    folder : path-like
        The results folder (created if missing).
    purpose : str
        What holds it, in words (``experiment``), for the message others get.
    """

    def __init__(self, folder, purpose: str):
        self.folder = Path(folder)
        self.purpose = purpose
        self._fd = None

    def acquire(self) -> ResultsLock:
        """Take the lock at once; FolderInUseError if another process holds it."""
        self.folder.mkdir(parents=True, exist_ok=True)
        path = self.folder / RESULTS_LOCK
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            raise FolderInUseError(_describe(self.folder, _holder(path))) from None
        os.ftruncate(fd, 0)
        os.write(fd, json.dumps({'pid': os.getpid(), 'host': socket.gethostname(),
                                 'purpose': self.purpose,
                                 'since': time.strftime('%Y-%m-%dT%H:%M:%S%z')}).encode())
        self._fd = fd
        return self

    def release(self) -> None:
        """Give the lock up (the file stays: removing it would race a process taking it)."""
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def __enter__(self) -> ResultsLock:
        return self.acquire()

    def __exit__(self, *exc) -> None:
        self.release()


def refuse_if_held(folder, what: str) -> None:
    """FolderInUseError if a process other than this one holds ``folder``'s lock.

    Parameters
    ----------
    folder : path-like
        A folder a tool is about to write into (it need not exist).
    what : str
        The tool's option, for the message (``analyze --out``).
    """
    path = Path(folder) / RESULTS_LOCK
    if not path.is_file():
        return
    holder = _holder(path)
    if holder.get('pid') == os.getpid():  # the experiment analysing its own folder
        return
    fd = os.open(path, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
    except BlockingIOError:
        raise FolderInUseError(f'{what}: ' + _describe(Path(folder), holder)) from None
    finally:
        os.close(fd)
