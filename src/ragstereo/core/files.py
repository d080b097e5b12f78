"""Writing files safely: every file a command writes goes through this module.

A write stays inside the folder it was given and never goes through a symbolic link (one planted
at the target or between the folder and the target is refused, not followed); it lands whole or not
at all (a temporary beside the target, then a rename) and gets the umask's mode.
"""

from __future__ import annotations

import os
import re
import shutil
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterator


def file_mode() -> int:
    """The mode a plain ``open()`` gives a new file under the current umask (``mkstemp`` gives 0600)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


def folder_mode() -> int:
    """The mode a plain ``mkdir()`` gives a new folder under the current umask (``mkdtemp`` gives 0700)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o777 & ~mask


class UnsafePath(ValueError):
    """A write that would leave its folder or go through a symbolic link."""


def checked_target(path: str | os.PathLike, root: str | os.PathLike | None = None) -> Path:
    """``path`` where writing it stays inside ``root`` (default: ``path``'s own folder) and follows no
    symbolic link: the target and every existing entry between ``root`` and it must not be links,
    and ``path`` must name something below ``root`` (no ``..``). Else :class:`UnsafePath`. ``root``
    itself is the user's choice and may be reached through links."""
    path = Path(path)
    root = path.parent if root is None else Path(root)
    try:
        parts = path.relative_to(root).parts
    except ValueError:
        raise UnsafePath(f"{path} is outside the folder {root}; nothing is written there") from None
    if not parts or ".." in parts:
        raise UnsafePath(f"{path} does not name a file inside {root}; nothing is written there")
    current = root
    for part in parts:
        current = current / part
        if current.is_symlink():
            raise UnsafePath(f"{current} is a symbolic link; ragstereo never writes through one: "
                             "remove it or choose another folder")
    return path


@contextmanager
def atomic_path(path: str | os.PathLike, root: str | os.PathLike | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success rename it onto ``path`` (with the
    umask's mode); on failure it is removed. The target is checked by :func:`checked_target`
    (inside ``root``, through no link) and folders are made only below ``root``."""
    path = checked_target(path, root)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
    os.fchmod(fd, file_mode())
    os.close(fd)
    tmp_path = Path(tmp)
    try:
        yield tmp_path
        os.replace(tmp_path, path)
    finally:
        if tmp_path.exists():
            tmp_path.unlink()


def make_folder(path: str | os.PathLike, root: str | os.PathLike) -> Path:
    """The folder ``path`` below ``root``, made if absent; a symbolic link there (or between) is refused."""
    path = checked_target(path, root)
    path.mkdir(parents=True, exist_ok=True)
    return path


@contextmanager
def staged_directory(path: str | os.PathLike, replace: bool = False,
                     finished: Callable[[Path], bool] | None = None,
                     owned: Callable[[Path], set[str]] | None = None) -> Iterator[Path]:
    """Yield a fresh temporary folder beside ``path``; on success it takes ``path``'s place.

    ``path`` may be absent or an empty folder; with ``replace`` an existing folder is removed
    first, but only when every file in it is one the new folder holds too or one ``owned`` lists (the
    relative paths an earlier version of the same output wrote, read from that folder): a file of
    anyone else's in it is never deleted (``FileExistsError`` naming it). On
    failure the temporary folder goes and ``path`` is left as it was. ``finished``
    tells whether ``path`` already holds what we wrote: when another process writing the same
    content put its copy in place first, ours is dropped and theirs kept.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.partial-", dir=path.parent))
    os.chmod(tmp, folder_mode())  # mkdtemp's 0700 -> what the umask gives a new folder
    try:
        yield tmp
        if finished is not None and finished(path):
            return
        try:
            if path.exists():
                if replace:
                    _check_replaceable(path, tmp, owned(path) if owned is not None else set())
                shutil.rmtree(path) if replace else path.rmdir()
            os.replace(tmp, path)
        except OSError:
            if finished is None or not finished(path):  # not a concurrent writer's finished copy
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _check_replaceable(old: Path, new: Path, owned: set[str]) -> None:
    """Refuse to replace ``old`` when it holds a file (or link) that neither ``new`` holds nor ``owned``
    names: not ours to delete."""
    if old.is_symlink() or not old.is_dir():
        raise FileExistsError(f"{old} is not a folder ragstereo wrote; move it or choose another folder")
    theirs = sorted(p.relative_to(old) for p in old.rglob("*")
                    if (p.is_symlink() or not p.is_dir()) and not (new / p.relative_to(old)).exists()
                    and p.relative_to(old).as_posix() not in owned)
    if theirs:
        raise FileExistsError(f"{old} holds {theirs[0]} (and {len(theirs) - 1} more), which ragstereo did not "
                              "write; it is not deleted: move it or choose another folder")


def write_text(path: str | os.PathLike, text: str, root: str | os.PathLike | None = None) -> Path:
    """Write ``text`` to ``path`` atomically (see :func:`atomic_path`)."""
    with atomic_path(path, root) as tmp:
        tmp.write_text(text)
    return Path(path)


def open_append(path: str | os.PathLike, root: str | os.PathLike | None = None):
    """``path`` opened for appending text (created with the umask's mode if absent), never through a
    symbolic link (see :func:`checked_target`); folders are made only below ``root``."""
    path = checked_target(path, root)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT | os.O_NOFOLLOW, file_mode())
    return os.fdopen(fd, "a")


NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._+-]{0,63}")


def checked_name(name: str, what: str = "scene name") -> str:
    """``name`` where it is safe as a file name (1-64 letters, digits, ``. _ + -``, not starting with a
    dot or a dash: no path separator, no ``..``); else a ValueError naming it. Names that come from data
    (scenes of a manifest, ``learn --scene``) become file names only through this."""
    if not isinstance(name, str) or not NAME.fullmatch(name):
        raise ValueError(f"{what} {name!r} cannot name a file: use 1-64 letters, digits and . _ + - "
                         "(not starting with . or -)")
    return name
