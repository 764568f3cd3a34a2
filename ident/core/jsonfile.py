"""Reading a JSON file that a user hands in, with one error per way it can be wrong."""

from __future__ import annotations

import json
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["INT_LIMIT", "MAX_DEPTH", "check_json_values", "read_json"]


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
        doc = json.loads(text, parse_constant=None if allow_nan else _reject_constant)
    except RecursionError:
        raise error("not valid JSON (nested too deeply)") from None
    except ValueError as err:
        raise error(f"not valid JSON ({err})") from None
    bad = check_json_values(doc, allow_nan=allow_nan)
    if bad is not None:
        raise error(bad)
    return doc


MAX_DEPTH = 32
"""Deepest nesting of objects and arrays :func:`read_json` accepts (hipsim's own files nest
at most 5 deep; a limit far below Python's recursion limit keeps every later walk safe)."""

INT_LIMIT = 2**63 - 1
"""Largest |integer| accepted: a C long (seeds, counts); anything larger cannot reach NumPy
or JAX and is no physical value."""


def check_json_values(doc, *, allow_nan: bool = False) -> str | None:
    """The first problem of a parsed JSON document that its loaders could trip over.

    Walks the document without recursion: nesting deeper than :data:`MAX_DEPTH`, an integer
    beyond :data:`INT_LIMIT`, a number that overflowed to infinity (``1e400``) or a
    NaN/Infinity constant unless ``allow_nan``.

    Returns:
        None when fine, else a detail naming the JSON path (e.g. ``"value at
        $.fields.gravity.value is the integer 1e+30 ..."``).
    """
    stack = [(doc, "$", 0)]
    while stack:
        v, where, depth = stack.pop()
        if isinstance(v, dict | list):
            if depth >= MAX_DEPTH:
                return f"nested more than {MAX_DEPTH} levels deep at {where}"
            items = v.items() if isinstance(v, dict) else enumerate(v)
            for k, x in items:
                sub = f"{where}.{k}" if isinstance(v, dict) else f"{where}[{k}]"
                stack.append((x, sub, depth + 1))
        elif isinstance(v, bool):
            continue
        elif isinstance(v, int):
            if abs(v) > INT_LIMIT:
                return (f"value at {where} is an integer of {len(str(abs(v)))} digits, beyond "
                        f"+-{INT_LIMIT} (a C long); expected a smaller number")
        elif isinstance(v, float) and not allow_nan and not math.isfinite(v):
            return (f"value at {where} is {v!r} (a number too large for float64, or a "
                    "non-JSON constant); expected a finite number")
    return None
