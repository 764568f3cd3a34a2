"""The project's error types, and the one boundary that keeps stray built-in errors out.

Every failure caused by what a user brings (a log, a sidecar, a parameter file, a config, a
TDMS mapping, an option) raises a subclass of :class:`HipsimError`; each also subclasses the
built-in that fits (``ValueError`` for bad content, ``PermissionError`` for an output that
cannot be written), so ``except ValueError`` keeps working. The CLI turns every
:class:`HipsimError` into one line naming the place and what was expected (exit status 2).

:func:`input_boundary` wraps the reading of one input: a built-in exception that escapes a
loader's own checks (a ``TypeError`` from a value of the wrong JSON type, an
``OverflowError`` from a 400-digit integer, a ``RecursionError``, a ``UnicodeDecodeError``,
an ``IsADirectoryError``, ...) becomes the loader's own error type naming the input, never a
traceback.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

__all__ = [
    "HipsimError",
    "HipsimInputError",
    "OutputLocationError",
    "STRAY_ERRORS",
    "check_output_location",
    "input_boundary",
]


class HipsimError(Exception):
    """Base of every error hipsim raises on purpose about a user's input or output."""


class HipsimInputError(HipsimError, ValueError):
    """Bad user input: the message names the file, key, column, sample or option and what
    was expected. Base of ``LogFormatError``, ``ParamsFileError``, ``ConfigError``,
    ``ProfileError``, ``WorkspaceError``, ``FitFileError``, ``FKError``."""


class OutputLocationError(HipsimError, PermissionError):
    """An output location that cannot be written (read-only folder, a file where a folder is
    needed); raised before any work starts."""


STRAY_ERRORS: tuple[type[BaseException], ...] = (
    TypeError, OverflowError, RecursionError, UnicodeError, KeyError, IndexError,
    AttributeError, ValueError, ZeroDivisionError, IsADirectoryError, NotADirectoryError,
    PermissionError, MemoryError,
)
"""Built-in exceptions that :func:`input_boundary` turns into the loader's error type.
(``FileNotFoundError`` is left alone: it is already the right, named error.)"""


@contextlib.contextmanager
def input_boundary(make: Callable[[str], Exception]) -> Iterator[None]:
    """Turn a stray built-in exception raised inside the block into ``make(detail)``.

    Project errors (:class:`HipsimError`) and ``FileNotFoundError`` pass through unchanged.

    Args:
        make: builds the loader's error from a detail such as ``"unreadable value
            (TypeError: ...)"``; it must name the input (file) itself.

    Raises:
        Exception: ``make(detail)`` in place of any of :data:`STRAY_ERRORS`.
    """
    try:
        yield
    except (HipsimError, FileNotFoundError):
        raise
    except IsADirectoryError as err:
        raise make(f"is a folder ({err.filename or ''}); expected a file") from None
    except PermissionError as err:
        raise make(f"cannot be read: permission denied ({err.filename or ''})") from None
    except RecursionError:
        raise make("is nested too deeply to be read") from None
    except UnicodeError as err:
        raise make(f"holds text that is not UTF-8 ({err})") from None
    except STRAY_ERRORS as err:
        raise make(f"holds a value of an unexpected kind ({type(err).__name__}: "
                   f"{str(err)[:200]})") from None


def check_output_location(path, option: str, *, is_dir: bool | None = None) -> Path:
    """Check, before any work, that ``path`` can be created or replaced.

    The nearest existing ancestor must be a folder that this process may write into (a
    missing folder between them is created later by the writer); an existing ``path`` must
    be of the expected kind.

    Args:
        path: the output file or folder.
        option: how the user named it, for the message (e.g. ``"--out"``).
        is_dir: True for an output folder, False for a file, None for either.

    Returns:
        ``path`` as a Path.

    Raises:
        OutputLocationError: naming ``option`` and the folder that cannot be written.
    """
    p = Path(path)
    if p.exists():
        if is_dir is True and not p.is_dir():
            raise OutputLocationError(f"{option} {p}: exists and is a file; expected a folder")
        if is_dir is False and p.is_dir():
            raise OutputLocationError(f"{option} {p}: is a folder; expected a file name")
    parent = p.parent if str(p.parent) else Path(".")
    anc = parent
    while not anc.exists() and anc != anc.parent:
        anc = anc.parent
    if not anc.is_dir():
        raise OutputLocationError(f"{option} {p}: {anc} is a file, not a folder")
    try:  # a real probe: os.access says yes to root on a read-only mount
        fd, probe = tempfile.mkstemp(dir=anc, prefix=".hipsim-write-probe.")
        os.close(fd)
        os.unlink(probe)
    except OSError as err:
        raise OutputLocationError(f"{option} {p}: the folder {anc} is not writable "
                                  f"({err.strerror or err}); choose another location") from None
    return p
