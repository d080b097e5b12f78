"""One writer per output folder, and one kind of command per folder.

The lock is ``flock`` on ``<folder>/.lock``, so it dies with its process (a crashed or killed run
leaves no stale lock behind); the file holds the owner's pid for the message a second writer gets.
Beside it, ``<folder>/.ragstereo-folder`` names the kind of folder it is (``run folder``, ``stream
folder``, ...): a command of another kind refuses the folder rather than overwrite what is there.
Folders written before the marker existed are recognised by what they hold.
"""

from __future__ import annotations

import contextlib
import json
import fcntl
import os
from pathlib import Path
from typing import Iterator


from ragstereo.core.files import write_text

OWNER = ".ragstereo-folder"
LOCK_FILES = (".lock", OWNER)  # what the lock itself puts in a folder
# What a folder without a marker holds, and the kind of folder that makes it (first match wins).
RECOGNISED = (("pretrain.json", "pretraining folder"),
              ("learn.json", "learn folder"), ("comparison.json", "comparison folder"), ("study.json", "study folder"),
              ("frames.csv", "stream folder"), ("scenes", "run folder"), ("benchmark.json", "benchmark folder"))


class FolderBusy(RuntimeError):
    """Another process writes into the folder."""


class FolderOwned(ValueError):
    """The folder belongs to another kind of command."""


def folder_kind(folder: str | os.PathLike) -> str | None:
    """The kind of output folder ``folder`` is (its marker, else what it holds), or None."""
    folder = Path(folder)
    marker = folder / OWNER
    if marker.is_file() and not marker.is_symlink():
        return marker.read_text().strip() or None
    manifest = folder / "manifest.json"
    if manifest.is_file():  # a model's checkpoint folder, or an ONNX export
        try:
            export = json.loads(manifest.read_text()).get("format") == "ragstereo-onnx"
        except (ValueError, AttributeError, UnicodeDecodeError):
            export = False
        return "export folder" if export else "model folder"
    for name, kind in RECOGNISED:
        if (folder / name).exists():
            return kind
    return None


def check_owner(folder: str | os.PathLike, what: str) -> None:
    """Refuse ``folder`` with :class:`FolderOwned` when it is another kind of folder than a ``what``."""
    kind = folder_kind(folder)
    if kind not in (None, what):
        article = "an" if what[0] in "aeiou" else "a"
        raise FolderOwned(f"{folder} is a {kind}; {article} {what} is not written into it: choose another folder")


def claim_folder(folder: str | os.PathLike, what: str) -> None:
    """Mark ``folder`` (which must exist) as a ``what`` (see :func:`check_owner`)."""
    check_owner(folder, what)
    if not (Path(folder) / OWNER).exists():
        write_text(Path(folder) / OWNER, what + "\n")


@contextlib.contextmanager
def folder_lock(folder: str | os.PathLike, what: str = "run folder") -> Iterator[Path]:
    """Hold the lock of ``folder`` (created if needed) for the ``with`` block, and claim it as a
    ``what`` (:func:`claim_folder`).

    Raises :class:`FolderBusy`, naming the holder's pid, when another process holds it, and
    :class:`FolderOwned` when it is another kind of folder. A folder this call created is removed
    again when the block fails before anything but the lock and marker were written in it (bad
    input leaves nothing behind).
    """
    folder = Path(folder)
    check_owner(folder, what)  # before the lock file: a refused folder is left as it was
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
        claim_folder(folder, what)
        yield folder
    except BaseException:
        if created and {p.name for p in folder.iterdir()} <= set(LOCK_FILES):
            for name in LOCK_FILES:
                (folder / name).unlink(missing_ok=True)
            folder.rmdir()
        raise
    finally:
        os.close(fd)  # closing the descriptor releases the lock
