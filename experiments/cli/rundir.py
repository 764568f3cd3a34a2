"""Run directories: refuse to replace what is not ours, build aside, rename into place.

Every command that writes a directory (``generate``, ``identify``, ``pipeline``) marks it
with a JSON file holding a ``schema`` string. An existing directory is replaced only with
``--force`` and only if it is empty or carries the same marker; the new one is built under a
temporary name beside the target and renamed into place, so a reader never sees a
half-written run, and a failure puts the previous run back.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import tempfile
from collections.abc import Callable
from pathlib import Path

__all__ = ["check_run_dir", "build_run_dir"]


def check_run_dir(out, force: bool, marker: str, schema: str, command: str) -> None:
    """Refuse an existing ``out`` unless ``force`` and it is empty or a run of ``command``.

    Args:
        out: the run directory.
        force: the user asked to replace an existing run.
        marker: name of the JSON file inside a run that holds ``{"schema": schema}``.
        schema: the schema string of this kind of run.
        command: the command's name, for the message (e.g. "hipsim generate").

    Raises:
        FileExistsError: naming the directory and what to do.
    """
    out = Path(out)
    if not out.exists():
        return
    if not out.is_dir():
        raise FileExistsError(f"{out} exists and is not a directory")
    if not force:
        raise FileExistsError(f"{out} already exists; pass --force to replace it")
    if not any(out.iterdir()):
        return
    try:
        ok = json.loads((out / marker).read_text(encoding="utf-8")).get("schema") == schema
    except (OSError, ValueError, AttributeError):
        ok = False
    if not ok:
        raise FileExistsError(
            f"{out} exists and is not the output of '{command}' (no {marker} with schema "
            f"{schema!r}); refusing to replace it even with --force")


def build_run_dir(out, fill: Callable[[Path], object], recheck: Callable[[], None]):
    """Create ``out`` atomically: ``fill(tmp)`` writes into a temporary sibling directory.

    Args:
        out: the target directory (its parent must exist).
        fill: writes the run into the given temporary directory; its return value is
            returned.
        recheck: called just before the rename (the target may have appeared meanwhile;
            normally a :func:`check_run_dir` closure).

    Raises:
        FileNotFoundError: the parent folder does not exist.
        Whatever ``fill`` or ``recheck`` raise (the temporary directory is removed and a
        replaced run is put back).
    """
    out = Path(out)
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise FileNotFoundError(f"{parent}: the parent folder of {out.name} does not exist")
    tmp = Path(tempfile.mkdtemp(dir=parent, prefix=f".{out.name}.", suffix=".tmp"))
    old = None
    try:
        result = fill(tmp)
        os.chmod(tmp, 0o777 & ~_umask())
        recheck()
        if out.exists():
            old = Path(tempfile.mkdtemp(dir=parent, prefix=f".{out.name}.", suffix=".old"))
            os.replace(out, old / "run")
        os.replace(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        if old is not None and (old / "run").exists() and not out.exists():
            os.replace(old / "run", out)  # put the previous run back
        raise
    finally:
        if old is not None:
            with contextlib.suppress(OSError):
                shutil.rmtree(old)
    return result


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask
