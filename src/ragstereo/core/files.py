"""Writing files safely: the mode a new file gets, and a write that lands whole or not at all."""

from __future__ import annotations

import os
import re
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator


def file_mode() -> int:
    """The mode a plain ``open()`` gives a new file under the current umask (``mkstemp`` gives 0600)."""
    mask = os.umask(0)
    os.umask(mask)
    return 0o666 & ~mask


@contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success rename it onto ``path`` (with the
    umask's mode); on failure it is removed."""
    path = Path(path)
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


NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9._+-]{0,63}")


def checked_name(name: str, what: str = "scene name") -> str:
    """``name`` where it is safe as a file name (1-64 letters, digits, ``. _ + -``, not starting with a
    dot or a dash: no path separator, no ``..``); else a ValueError naming it. Names that come from data
    (scenes of a manifest, ``learn --scene``) become file names only through this."""
    if not isinstance(name, str) or not NAME.fullmatch(name):
        raise ValueError(f"{what} {name!r} cannot name a file: use 1-64 letters, digits and . _ + - "
                         "(not starting with . or -)")
    return name
