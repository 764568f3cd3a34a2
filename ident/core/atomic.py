"""Atomic file writes: a temporary file in the target's folder, then ``os.replace``.

Nothing already written is overwritten unless asked, and nothing is left half-written: a
reader sees the old file or the complete new one, never a partial one.
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

__all__ = ["atomic_write_bytes", "atomic_write_text", "new_temp_file", "default_file_mode"]


def default_file_mode() -> int:
    """0o666 less the process umask (what ``open(..., "w")`` would give)."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def new_temp_file(target: Path) -> tuple[int, str]:
    """A temp file beside ``target`` with the usual permissions (mkstemp makes it 0600)."""
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    os.chmod(tmp, default_file_mode())
    return fd, tmp


def _exists_error(path: Path) -> FileExistsError:
    return FileExistsError(f"{path}: exists; pass overwrite=True to replace it")


def atomic_write_bytes(path, data: bytes, overwrite: bool = False) -> Path:
    """Write ``data`` to ``path`` atomically; never clobber a file unless ``overwrite``.

    Without ``overwrite`` the temporary file is hard-linked into place, which fails if a
    file of that name appeared meanwhile (a plain existence check followed by a rename would
    race); on a filesystem without hard links it falls back to check-then-rename.

    Raises:
        FileExistsError: ``path`` exists and ``overwrite`` is False.
        FileNotFoundError: the folder of ``path`` does not exist.
    """
    path = Path(path)
    if not overwrite and path.exists():
        raise _exists_error(path)
    if not path.parent.is_dir():
        raise FileNotFoundError(f"{path}: folder {path.parent} does not exist")
    fd, tmp = new_temp_file(path)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        if overwrite:
            os.replace(tmp, path)
        else:
            try:
                os.link(tmp, path)
            except FileExistsError:
                raise _exists_error(path) from None
            except OSError:  # filesystem without hard links
                if path.exists():
                    raise _exists_error(path) from None
                os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    return path


def atomic_write_text(path, text: str, overwrite: bool = False) -> Path:
    """:func:`atomic_write_bytes` for UTF-8 text."""
    return atomic_write_bytes(path, text.encode("utf-8"), overwrite=overwrite)
