"""Atomic file writes: a reader sees the old file or the new one, never a torn one, even after a crash.

The data goes to a temporary file in the target's own folder (same file system, so the rename is
atomic), is flushed and fsync'd, and ``os.replace`` puts it in place; the folder is then fsync'd
(where the platform allows) so the rename itself survives a power cut. On any error the temporary
file is removed and the previous file, if any, is left as it was.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO, Any

__all__ = ["atomic_open", "write_atomic"]


@contextlib.contextmanager
def atomic_open(path: Path | str, mode: str = "wb", **open_kwargs: Any) -> Iterator[IO[Any]]:
    """A file object whose content replaces ``path`` atomically when the ``with`` block ends cleanly.

    ``mode`` is "wb" or "w" (text, ``open_kwargs`` such as ``encoding`` apply); the parent folder
    must exist.
    """
    if mode not in ("w", "wb"):
        raise ValueError(f"atomic_open mode must be 'w' or 'wb', got {mode!r}")
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, mode, **open_kwargs) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    _fsync_folder(path.parent)


def write_atomic(path: Path | str, data: bytes | str) -> None:
    """Write ``data`` (bytes, or text as UTF-8) to ``path`` atomically (see the module docstring)."""
    if isinstance(data, str):
        with atomic_open(path, "w", encoding="utf-8") as fh:
            fh.write(data)
    else:
        with atomic_open(path, "wb") as fh:
            fh.write(data)


def _fsync_folder(folder: Path) -> None:
    """fsync a folder so a rename in it is durable; a no-op where folders cannot be opened (Windows)."""
    flags = os.O_RDONLY | getattr(os, "O_DIRECTORY", 0)
    try:
        fd = os.open(folder, flags)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass  # some file systems refuse fsync on a folder; the data itself is already fsync'd
    finally:
        os.close(fd)
