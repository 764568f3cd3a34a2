"""Property-based tests of the log loader: a mutated log is read back exactly or refused.

Each example writes one valid 300-sample log (CSV or Parquet), mutates the files the way a
bad day does (truncation, byte flips, a cell replaced by NaN, inf, a huge number or a string,
rows deleted or duplicated, sidecar keys deleted or given another type) and reads it back.
The only allowed endings: the log read back equals the original exactly (a mutation that
changes nothing, e.g. ``e`` -> ``E`` in an exponent), or for a sidecar edit that keeps the
table a log with the same arrays that itself round-trips; or a ``LogFormatError`` (the
project's error type). Anything else (another exception, a hang past the deadline) fails.

``derandomize=True``: the examples are a fixed function of the test, so CI is deterministic;
``max_examples`` is kept modest (each example is a few file writes and one read, ~5 ms).
"""

from __future__ import annotations

import json
import tempfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from inputlogs import make_log

from ident.core.errors import HipsimError
from ident.logs.runlog import COLUMNS, read_log, sidecar_path, write_log
from ident.logs.validate import LogFormatError

# hypothesis's failure report touches mypy_extensions.TypedDict, whose DeprecationWarning the
# project's filterwarnings = error would turn into an INTERNALERROR hiding the failing example
pytestmark = pytest.mark.filterwarnings(
    "ignore:mypy_extensions.TypedDict is deprecated:DeprecationWarning")

SETTINGS = settings(derandomize=True, max_examples=60, deadline=2000, database=None,
                    suppress_health_check=[HealthCheck.too_slow])

LOG = make_log()
FILES: dict[str, tuple[bytes, bytes]] = {}
for _fmt in ("csv", "parquet"):
    with tempfile.TemporaryDirectory() as _d:
        _t = write_log(LOG, Path(_d) / f"r.{_fmt}")
        FILES[_fmt] = (_t.read_bytes(), sidecar_path(_t).read_bytes())

CELLS = ["nan", "NaN", "inf", "-inf", "1e308", "1e400", "-1e999", "9" * 400, "abc", "",
         "1.5 kN", "0x10", "\u0661", "1,5", "--1", "1e", ".", "+", " ", "\x00", "1_000"]


def _outcome(table: bytes, side: bytes, fmt: str, *, same_table: bool):
    """Read the mutated files; assert the allowed endings."""
    with tempfile.TemporaryDirectory() as d:
        t = Path(d) / f"r.{fmt}"
        t.write_bytes(table)
        sidecar_path(t).write_bytes(side)
        try:
            got = read_log(t)
        except LogFormatError as err:
            assert isinstance(err, HipsimError)
            assert str(t) in str(err) or "r.json" in str(err), str(err)  # names the file
            return "rejected"
        if same_table:  # only the sidecar changed: same arrays, a valid log of its own
            for f in ("t", "theta", "tau", "load", "attitude", "ref_q", "ref_load"):
                np.testing.assert_array_equal(getattr(got, f), getattr(LOG, f))
            again = write_log(got, Path(d) / "again.csv")
            assert read_log(again) == got
        else:
            assert got == LOG
        return "accepted"


def _csv_rows(fmt_bytes: bytes) -> list[str]:
    return fmt_bytes.decode().splitlines()


@SETTINGS
@given(fmt=st.sampled_from(["csv", "parquet"]), data=st.data())
def test_truncated_tables(fmt, data):
    table, side = FILES[fmt]
    cut = data.draw(st.integers(0, len(table) - 1))
    result = _outcome(table[:cut], side, fmt, same_table=False)
    # only a cut of the final newline leaves the same table
    assert result == "rejected" or (fmt == "csv" and table[:cut] == table.rstrip(b"\n"))


@SETTINGS
@given(fmt=st.sampled_from(["csv", "parquet"]), data=st.data())
def test_flipped_bytes(fmt, data):
    table, side = FILES[fmt]
    raw = bytearray(table)
    for _ in range(data.draw(st.integers(1, 3))):
        i = data.draw(st.integers(0, len(raw) - 1))
        raw[i] ^= data.draw(st.integers(1, 255))
    _outcome(bytes(raw), side, fmt, same_table=False)


@SETTINGS
@given(row=st.integers(1, LOG.n_samples), col=st.integers(0, len(COLUMNS) - 1),
       cell=st.sampled_from(CELLS) | st.floats(allow_nan=True, allow_infinity=True).map(repr)
       | st.text(max_size=6))
def test_replaced_cells(row, col, cell):
    table, side = FILES["csv"]
    lines = _csv_rows(table)
    cells = lines[row].split(",")
    cells[col] = cell.replace("\n", " ").replace("\r", " ")
    lines[row] = ",".join(cells)
    _outcome(("\n".join(lines) + "\n").encode("utf-8", "surrogatepass"), side, "csv",
             same_table=False)


@SETTINGS
@given(data=st.data(), op=st.sampled_from(["delete", "duplicate", "swap"]))
def test_deleted_duplicated_and_swapped_rows(data, op):
    table, side = FILES["csv"]
    lines = _csv_rows(table)
    i = data.draw(st.integers(1, len(lines) - 1))
    k = data.draw(st.integers(1, 5))
    body = lines[1:]
    j = i - 1
    if op == "delete":
        body = body[:j] + body[j + k:]
    elif op == "duplicate":
        body = body[:j + 1] + body[j:j + 1] * k + body[j + 1:]
    else:
        m = min(j + k, len(body) - 1)
        body[j], body[m] = body[m], body[j]
    result = _outcome(("\n".join([lines[0], *body]) + "\n").encode(), side, "csv",
                      same_table=False)
    assert result == "rejected" or (op == "swap" and body == lines[1:])


JSON_VALUES = st.recursive(
    st.none() | st.booleans() | st.integers(-(10**30), 10**30)
    | st.floats(allow_nan=False, allow_infinity=False) | st.text(max_size=5),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=3), inner,
                                                                 max_size=3),
    max_leaves=8)


@SETTINGS
@given(fmt=st.sampled_from(["csv", "parquet"]), data=st.data(),
       op=st.sampled_from(["delete", "retype", "retype_nested"]))
def test_sidecar_keys_deleted_or_retyped(fmt, data, op):
    table, side = FILES[fmt]
    meta = json.loads(side)
    key = data.draw(st.sampled_from(sorted(meta)))
    if op == "delete":
        del meta[key]
    elif op == "retype":
        meta[key] = data.draw(JSON_VALUES)
    else:
        sub = meta[key] if isinstance(meta[key], dict) and meta[key] else {"x": 0}
        k2 = data.draw(st.sampled_from(sorted(sub)))
        sub[k2] = data.draw(JSON_VALUES)
        meta[key] = sub
    _outcome(table, json.dumps(meta).encode(), fmt, same_table=True)


@pytest.mark.parametrize("fmt", ["csv", "parquet"])
def test_the_unmutated_files_read_back_exactly(fmt):
    assert _outcome(*FILES[fmt], fmt, same_table=False) == "accepted"
