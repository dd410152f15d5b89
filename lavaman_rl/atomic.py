"""Atomic file writes: write to a temporary file in the same directory, then rename over the target,
so a crash never leaves a half-written file where a complete one is expected; and :func:`read_json`,
which names the file when it is missing or corrupt. A leaf module (imports nothing of the project),
usable from every layer."""

from __future__ import annotations

import json
import os
import tempfile
from functools import cache
from pathlib import Path
from typing import Callable


@cache
def _umask() -> int:
    """The process's umask, read on the first write (``os.umask`` can only be read by setting it)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write(path: str | os.PathLike, write: Callable[[str], object]) -> Path:
    """Calls ``write(tmp_path)`` (the temporary file keeps ``path``'s suffix, so writers that infer the
    format from it work), then renames it to ``path``; the temporary file is removed on failure. The
    file gets the permissions of any newly created file (``0666`` less the umask), also when ``write``
    replaced the temporary file by one of its own (safetensors' ``save_file`` writes 0600 files)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=path.suffix)
    os.close(fd)
    try:
        write(tmp)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp (and some writers) make the file private (0600)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
    return path


def atomic_write_text(path: str | os.PathLike, text: str) -> Path:
    return atomic_write(path, lambda tmp: Path(tmp).write_text(text))


def save_figure(fig, path: str | os.PathLike, dpi: int = 100) -> Path:
    """Writes the matplotlib figure ``fig`` atomically to ``path`` (format from its suffix) and closes it."""
    from matplotlib import pyplot  # imported here so that the leaf module does not load matplotlib

    written = atomic_write(path, lambda tmp: fig.savefig(tmp, dpi=dpi))
    pyplot.close(fig)
    return written


_REQUIRED = object()


def read_json(path: str | os.PathLike, what: str = "JSON file", missing=_REQUIRED):
    """Parsed JSON of ``path``; ``FileNotFoundError`` / ``ValueError`` naming the file (and ``what``
    it should hold) when it is missing, unreadable or not valid JSON. ``missing``: the value returned
    instead of raising when the file does not exist (a corrupt file still raises)."""
    path = Path(path)
    if not path.is_file():
        if missing is not _REQUIRED:
            return missing
        raise FileNotFoundError(f"{what} {str(path)!r} does not exist")
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"{what} {str(path)!r} is corrupt (not valid JSON: {e})") from e
