"""Reading a JSON file that a user hands in, with one error per way it can be wrong."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["read_json"]


def _reject_constant(name: str):
    raise ValueError(f"{name} is not valid JSON (write a number or null)")


def read_json(path, what: str, error: Callable[[str], Exception], *,
              allow_nan: bool = False) -> Any:
    """Read and parse a UTF-8 JSON file.

    Args:
        path: the file.
        what: what the file is, for messages (e.g. ``"parameter file"``).
        error: builds the exception for a file that exists but cannot be read as JSON, from a
            detail such as ``"not valid JSON (...)"``; the caller's error type names the file.
        allow_nan: accept the non-JSON constants NaN and Infinity (for a caller whose own
            checks name the field that holds one).

    Returns:
        The parsed document.

    Raises:
        FileNotFoundError: no such file (naming it and ``what``).
        Exception: ``error(detail)`` for a folder, unreadable bytes, non-UTF-8 text, invalid or
            too deeply nested JSON.
    """
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: no such {what}") from None
    except IsADirectoryError:
        raise error(f"a folder; expected a {what} (a JSON file)") from None
    except OSError as err:
        raise error(f"cannot be read ({err.strerror or err})") from None
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as err:
        raise error(f"not UTF-8 text (byte {err.start})") from None
    try:
        return json.loads(text, parse_constant=None if allow_nan else _reject_constant)
    except RecursionError:
        raise error("not valid JSON (nested too deeply)") from None
    except ValueError as err:
        raise error(f"not valid JSON ({err})") from None
