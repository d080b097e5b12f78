"""One writer per output folder: an OS file lock held for the writer's life.

The lock is ``flock`` on ``<folder>/.lock``, so it dies with its process (a crashed or killed run
leaves no stale lock behind); the file holds the owner's pid for the message a second writer gets.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
from pathlib import Path
from typing import Iterator


class FolderBusy(RuntimeError):
    """Another process writes into the folder."""


@contextlib.contextmanager
def folder_lock(folder: str | os.PathLike, what: str = "run folder") -> Iterator[Path]:
    """Hold the lock of ``folder`` (created if needed) for the ``with`` block.

    Raises :class:`FolderBusy`, naming the holder's pid, when another process holds it. A folder
    this call created is removed again when the block fails before anything but the lock was
    written in it (bad input leaves nothing behind).
    """
    folder = Path(folder)
    created = not folder.exists()
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / ".lock"
    try:  # never through a planted symbolic link: that would truncate whatever it points at
        fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW, 0o666)
    except OSError as exc:
        if path.is_symlink():
            raise FolderBusy(f"{path} is a symbolic link; a lock file is never followed: remove it") from None
        raise exc
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
            raise FolderBusy(f"{folder}: this {what} is in use by process {holder}; wait for it to end "
                             "or choose another folder") from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        yield folder
    except BaseException:
        if created and [p.name for p in folder.iterdir()] == [".lock"]:
            path.unlink(missing_ok=True)
            folder.rmdir()
        raise
    finally:
        os.close(fd)  # closing the descriptor releases the lock
