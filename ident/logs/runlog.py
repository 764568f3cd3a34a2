"""Run logs: one recorded or simulated run of the rig, as a table plus a JSON sidecar.

:class:`RunLog` (18 float64 columns, :data:`COLUMNS`, plus the sidecar ``meta``, schema
:data:`SCHEMA`), :func:`write_log` and :func:`read_log`, validated by
:mod:`ident.logs.validate`. See docs/log-format.md.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import io
import json
import os
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ident.core.atomic import new_temp_file
from ident.core.errors import input_boundary
from ident.core.jsonfile import read_json
from ident.logs.validate import (
    COLUMNS,
    DEFAULT_LIMITS,
    SCHEMA,
    SIDECAR_KEYS,
    SOURCES,
    UNIT_FACTORS,
    UNITS,
    LogFormatError,
    ValidationLimits,
    check_header,
    check_meta,
    check_values,
    table_hash,
)

__all__ = [
    "COLUMNS",
    "DEFAULT_LIMITS",
    "FORMATS",
    "LogFormatError",
    "RunLog",
    "SCHEMA",
    "SIDECAR_KEYS",
    "SOURCES",
    "UNITS",
    "UNIT_FACTORS",
    "ValidationLimits",
    "make_meta",
    "read_log",
    "sidecar_path",
    "validate_log",
    "write_log",
]

FORMATS = {".csv": "csv", ".parquet": "parquet"}
"""Table file suffixes and the format each one means."""

# (field, index) of each column in RunLog; index is () for (N,) fields
_FIELD_OF: dict[str, tuple[str, tuple[int, ...]]] = {
    "t_s": ("t", ()),
    **{f"theta{i + 1}_rad": ("theta", (i,)) for i in range(3)},
    **{f"tau{i + 1}_Nm": ("tau", (i,)) for i in range(3)},
    "load_N": ("load", ()),
    **{f"{a}{j + 1}_rad": ("attitude", (j, k)) for j in range(2)
       for k, a in enumerate(("fe", "aa", "ier"))},
    **{f"ref_{a}_rad": ("ref_q", (k,)) for k, a in enumerate(("fe", "aa", "ier"))},
    "ref_load_N": ("ref_load", ()),
}
_SHAPES = {"t": (), "theta": (3,), "tau": (3,), "load": (), "attitude": (2, 3),
           "ref_q": (3,), "ref_load": ()}

# A thousandth of a sample interval: far above the rounding of t (1e-12 s for t < 1e4 s),
# far below the sample spacing, so it only decides samples that sit on a cycle boundary.
_CYCLE_EPS = 1e-3


def _json_default(x):
    if isinstance(x, np.ndarray | np.generic):
        return x.tolist()
    if hasattr(x, "__array__"):  # jax arrays
        return np.asarray(x).tolist()
    raise TypeError(f"meta value of type {type(x).__name__} is not JSON-serialisable")


def _canonical_json(obj) -> str:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True,
                      allow_nan=False, default=_json_default)


def make_meta(profile_name: str, period_s: float | None, *, source: str,
              sample_rate_hz: float = 1000.0, seed: int | None = None,
              true_params: dict | None = None, notes: str = "",
              extra: dict | None = None, profile_extra: dict | None = None,
              torque_timing: str | None = None, load_timing: str | None = None) -> dict:
    """The sidecar keys a caller chooses; RunLog fills in the derived ones.

    Args:
        profile_name: name of the motion profile (e.g. ``"iso14242_walking"``).
        period_s: [s] cycle period, or None for a non-periodic run.
        source: ``"synthetic"``, ``"rig"`` or ``"tdms"``.
        sample_rate_hz: [Hz] sampling rate (1000 on the rig).
        seed: random seed of a synthetic run, else None.
        true_params: parameter values a synthetic run was simulated with (SI), else None.
        notes: free text.
        extra: free-form JSON object for tool-specific metadata.
        profile_extra: more keys of the ``profile`` object (e.g. ``{"load_scale": 1.0}``).
        torque_timing: ``"period"`` (row k = mean torque over [t_k, t_k + 1/rate)) or
            ``"instant"`` (sampled at t_k); see ``ident.logs.validate.TORQUE_TIMINGS``.
            Required unless ``source`` is ``"synthetic"`` (hipsim's simulator: default
            ``"period"``).
        load_timing: ``"instant"`` (load cell sampled at t_k) or ``"period"`` (the load held
            over [t_k, t_k + 1/rate)); see ``ident.logs.validate.LOAD_TIMINGS``. Required
            unless ``source`` is ``"synthetic"`` (default ``"instant"``).

    Returns:
        A dict for ``RunLog(meta=...)``.

    Raises:
        LogFormatError: kind ``"sidecar_timing"``, a timing key not given for a log that
            does not come from hipsim's simulator.
    """
    missing = [k for k, v in (("torque_timing", torque_timing), ("load_timing", load_timing))
               if v is None]
    if missing and source != "synthetic":
        raise LogFormatError("make_meta", f"{missing} not given: a log that does not come "
                             "from hipsim's simulator must state when its torques and loads "
                             "were sampled ('period': the mean over the sample interval, "
                             "'instant': sampled at t_k); see docs/log-format.md",
                             kind="sidecar_timing")
    torque_timing = "period" if torque_timing is None else torque_timing
    load_timing = "instant" if load_timing is None else load_timing
    return {
        "sample_rate_hz": float(sample_rate_hz),
        "profile": {**(profile_extra or {}), "name": profile_name,
                    "period_s": None if period_s is None else float(period_s)},
        "source": source,
        "seed": seed,
        "true_params": true_params,
        "notes": notes,
        "extra": dict(extra or {}),
        "torque_timing": torque_timing,
        "load_timing": load_timing,
    }


@dataclass(frozen=True, eq=False)
class RunLog:
    """One run of the rig, sampled at a constant rate. Host (NumPy) data, read-only arrays.

    Attributes:
        t: (N,) [s] sample times, strictly increasing, one every 1/sample_rate.
        theta: (N, 3) [rad] screw angles theta_i = 2 pi L_1i / p (zero with the slider at
            the screw base).
        tau: (N, 3) [N m] measured motor torques, positive = the torque the motor supplies.
        load: (N,) [N] measured axial load of the hydraulic cylinder.
        attitude: (N, 2, 3) [rad] measured gait angles (FE, AA, IER) of platform 1 (index 0)
            and platform 2 (index 1), from the AHRS.
        ref_q: (N, 3) [rad] reference gait angles (FE, AA, IER).
        ref_load: (N,) [N] reference axial load.
        meta: the sidecar (see ``docs/log-format.md``). Construction fills the derived keys
            (``schema``, ``columns``, ``units``, ``n_samples``, ``software``) and optional
            ones, normalises it to plain JSON values and checks it; ``sample_rate_hz``,
            ``profile`` and ``source`` must be given (see :func:`make_meta`).

    Raises:
        ValueError: a field has the wrong shape; LogFormatError (a ValueError) for a
            malformed meta. Values (NaN, timing, units) are checked by :func:`validate_log`,
            which :func:`write_log` and :func:`read_log` run.
    """

    t: np.ndarray
    theta: np.ndarray
    tau: np.ndarray
    load: np.ndarray
    attitude: np.ndarray
    ref_q: np.ndarray
    ref_load: np.ndarray
    meta: dict = dataclasses.field(default_factory=dict)

    def __post_init__(self):
        n = None
        for name, tail in _SHAPES.items():
            a = np.array(getattr(self, name), dtype=np.float64)  # a private copy
            if a.ndim != 1 + len(tail) or a.shape[1:] != tail:
                want = "(N" + "".join(f", {d}" for d in tail) + ("," if not tail else "") + ")"
                raise ValueError(f"RunLog.{name}: expected shape {want}, got {a.shape}")
            if n is None:
                n = a.shape[0]
            elif a.shape[0] != n:
                raise ValueError(f"RunLog.{name}: has {a.shape[0]} samples, t has {n}")
            a.flags.writeable = False
            object.__setattr__(self, name, a)
        if n < 2:
            raise ValueError(f"RunLog: need at least 2 samples, got {n}")
        try:
            meta = json.loads(_canonical_json(dict(self.meta)))
        except (TypeError, ValueError, RecursionError) as err:
            raise LogFormatError("RunLog.meta", f"not plain JSON ({type(err).__name__}: "
                                 f"{str(err)[:200]})", kind="sidecar_invalid") from None
        meta.setdefault("n_samples", int(n))
        meta["table_sha256"] = table_hash(self._columns_view())  # derived, like n_samples
        meta = check_meta(meta, "RunLog.meta", fill=True)
        if meta["n_samples"] != n:
            raise LogFormatError("RunLog.meta", f"n_samples = {meta['n_samples']} but the "
                                 f"arrays have {n} samples", kind="sidecar_n_samples")
        if meta["columns"] != list(COLUMNS):
            raise LogFormatError("RunLog.meta", f"columns must be {list(COLUMNS)} (canonical "
                                 "order)", kind="sidecar_columns")
        object.__setattr__(self, "meta", {k: meta[k] for k in SIDECAR_KEYS})

    # --------------------------------------------------------------------------- columns

    def _columns_view(self) -> dict[str, np.ndarray]:
        return {c: getattr(self, f)[(slice(None), *idx)] for c, (f, idx) in _FIELD_OF.items()}

    def column(self, name: str) -> np.ndarray:
        """One table column, (N,) float64, read-only; ``name`` from :data:`COLUMNS`."""
        if name not in _FIELD_OF:
            raise KeyError(f"unknown column {name!r}; columns are {list(COLUMNS)}")
        field, idx = _FIELD_OF[name]
        return getattr(self, field)[(slice(None), *idx)]

    def to_columns(self) -> dict[str, np.ndarray]:
        """``{column: (N,) float64}`` in canonical order."""
        return {c: self.column(c) for c in COLUMNS}

    @classmethod
    def from_columns(cls, cols: dict, meta: dict) -> RunLog:
        """Build a RunLog from ``{column: (N,) array}`` (every name in :data:`COLUMNS`)."""
        missing = [c for c in COLUMNS if c not in cols]
        if missing:
            raise KeyError(f"from_columns: missing column(s) {missing}")
        n = len(cols["t_s"])
        fields = {k: np.empty((n, *s)) for k, s in _SHAPES.items()}
        for c in COLUMNS:
            field, idx = _FIELD_OF[c]
            fields[field][(slice(None), *idx)] = np.asarray(cols[c], dtype=np.float64)
        return cls(**fields, meta=meta)

    def __eq__(self, other):
        if not isinstance(other, RunLog):
            return NotImplemented
        return self.meta == other.meta and all(
            np.array_equal(getattr(self, f), getattr(other, f)) for f in _SHAPES)

    __hash__ = None  # mutable-looking contents (dict): not hashable; use content_hash()

    # ------------------------------------------------------------------------ properties

    @property
    def n_samples(self) -> int:
        """Number of samples N."""
        return int(self.t.shape[0])

    @property
    def sample_rate(self) -> float:
        """[Hz] the sidecar's sampling rate."""
        return float(self.meta["sample_rate_hz"])

    @property
    def duration(self) -> float:
        """[s] time covered, N / sample_rate (each sample stands for one interval)."""
        return self.n_samples / self.sample_rate

    def _period(self, period):
        if period is None:
            period = self.meta["profile"]["period_s"]
            if period is None:
                raise LogFormatError(
                    "RunLog.meta", "the sidecar's profile.period_s is null (a non-periodic "
                    "run), so the log has no cycles; set profile.period_s [s] in the sidecar "
                    "(for a TDMS import: the mapping's profile.period_s)",
                    kind="sidecar_invalid")
        period = float(period)
        if not (np.isfinite(period) and period > 0):
            raise ValueError(f"period: expected a positive number of seconds, got {period}")
        return period

    def cycles(self, period: float | None = None) -> int:
        """Number of complete cycles of ``period`` [s] (default: the profile's period_s).

        Cycle k covers t - t[0] in [k T, (k + 1) T); it is complete when the log holds
        samples up to (k + 1) T - 1/sample_rate.
        """
        T, h = self._period(period), 1.0 / self.sample_rate
        return int(np.floor((self.t[-1] - self.t[0] + h + _CYCLE_EPS * h) / T))

    def slice_cycles(self, start: int, stop: int, period: float | None = None) -> RunLog:
        """A new RunLog with the samples of cycles [start, stop) (t kept as recorded).

        Args:
            start: first cycle, >= 0.
            stop: one past the last cycle, <= :meth:`cycles`.
            period: [s] cycle period; default the profile's ``period_s``.

        Returns:
            The slice; its ``meta["extra"]["slice"]`` records the cycles, the period and the
            content hash of this log.
        """
        T, h = self._period(period), 1.0 / self.sample_rate
        n_cyc = self.cycles(T)
        if not (isinstance(start, int | np.integer) and isinstance(stop, int | np.integer)):
            raise TypeError(f"slice_cycles: start and stop must be integers, got {start!r}, "
                            f"{stop!r}")
        if not 0 <= start < stop <= n_cyc:
            raise ValueError(f"slice_cycles: need 0 <= start < stop <= {n_cyc} (complete "
                             f"cycles of {T} s in this log), got [{start}, {stop})")
        tau = self.t - self.t[0] + _CYCLE_EPS * h
        keep = (tau >= start * T) & (tau < stop * T)
        meta = dict(self.meta)
        meta["n_samples"] = int(keep.sum())
        meta["extra"] = {**meta["extra"], "slice": {
            "start_cycle": int(start), "stop_cycle": int(stop), "period_s": T,
            "parent_hash": self.content_hash()}}
        return RunLog(**{f: getattr(self, f)[keep] for f in _SHAPES}, meta=meta)

    def content_hash(self) -> str:
        """sha256 (hex) of the columns' float64 bytes and the canonical JSON of meta.

        Canonical JSON: sorted keys, no spaces, ASCII. The hash does not depend on the file
        format, so a log hashes the same after a CSV or a Parquet round trip.
        """
        h = hashlib.sha256(SCHEMA.encode() + b"\n")
        for c in COLUMNS:
            h.update(c.encode() + b"\0")
            h.update(np.ascontiguousarray(self.column(c), dtype="<f8").tobytes())
        h.update(_canonical_json(self.meta).encode())
        return h.hexdigest()


# ----------------------------------------------------------------------------------- paths


def sidecar_path(path) -> Path:
    """The sidecar ``<name>.json`` of a table path ``<name>.csv`` / ``<name>.parquet``."""
    return Path(path).with_suffix(".json")


def _table_path(path, fmt=None) -> tuple[Path, str]:
    p = Path(path)
    if p.suffix in FORMATS:
        if fmt is not None and fmt != FORMATS[p.suffix]:
            raise ValueError(f"{p}: format={fmt!r} contradicts the suffix {p.suffix!r}")
        return p, FORMATS[p.suffix]
    if fmt is None:
        fmt = "csv"
    if fmt not in FORMATS.values():
        raise ValueError(f"format: expected one of {list(FORMATS.values())}, got {fmt!r}")
    if p.suffix == ".json":
        p = p.with_suffix("")
    return p.with_name(p.name + "." + fmt), fmt


# ------------------------------------------------------------------------------- writing


def validate_log(log: RunLog, path="RunLog", *,
                 limits: ValidationLimits = DEFAULT_LIMITS) -> None:
    """Run the value checks of :func:`read_log` on an in-memory log.

    Raises:
        LogFormatError: as :func:`ident.logs.validate.check_values`, naming ``path``.
    """
    check_values(log.to_columns(), log.meta, path, limits=limits)


def _fmt_csv(log: RunLog, f) -> None:
    f.write(",".join(COLUMNS) + "\n")
    data = np.column_stack([log.column(c) for c in COLUMNS])
    for lo in range(0, data.shape[0], 4096):
        # repr of a Python float is the shortest string that parses back to the same bits
        f.write("".join(",".join(map(repr, row)) + "\n" for row in data[lo:lo + 4096].tolist()))


def _fmt_parquet(log: RunLog, path: str) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.table({c: pa.array(log.column(c), type=pa.float64()) for c in COLUMNS})
    pq.write_table(table, path)


def _write_table(log: RunLog, path: str, fmt: str) -> None:
    if fmt == "csv":
        with open(path, "w", encoding="utf-8", newline="") as f:
            _fmt_csv(log, f)
    else:
        _fmt_parquet(log, path)


def _write_text(path: str, text: str) -> None:
    with open(path, "w", encoding="utf-8", newline="") as f:
        f.write(text)


def _fsync(path) -> None:
    with contextlib.suppress(OSError):  # not every filesystem (or OS) syncs directories
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def write_log(log: RunLog, path, format: str | None = None, overwrite: bool = False, *,
              limits: ValidationLimits = DEFAULT_LIMITS) -> Path:
    """Write ``log`` as a table plus its JSON sidecar, atomically.

    Both files are first written completely to temporary files in the target folder, then
    moved into place with ``os.replace``, the sidecar last: the sidecar marks a complete
    log, so a crash leaves either no log or a table without a sidecar (which
    :func:`read_log` rejects), never a half-written file. On failure the temporary files
    are removed.

    Args:
        log: the run.
        path: ``<name>.csv`` or ``<name>.parquet`` (or ``<name>``, suffixed from ``format``).
        format: ``"csv"`` or ``"parquet"``; default from the suffix, else ``"csv"``.
        overwrite: replace an existing log of that name.
        limits: thresholds of the value checks run before writing.

    Returns:
        The table's path.

    Raises:
        FileExistsError: the table or sidecar exists and overwrite is False, or the other
            format's table of the same name exists (one sidecar per name).
        LogFormatError: the log would not read back (same checks as :func:`read_log`).
    """
    table, fmt = _table_path(path, format)
    side = sidecar_path(table)
    validate_log(log, f"{table} (to be written)", limits=limits)
    for other in FORMATS:
        sib = table.with_suffix(other)
        if sib != table and sib.exists():
            raise FileExistsError(f"{sib} exists and shares the sidecar {side.name} with "
                                  f"{table.name}; a log name holds one table: remove it or "
                                  "choose another name")
    if not overwrite:
        for p in (table, side):
            if p.exists():
                raise FileExistsError(f"{p} already exists; pass overwrite=True to replace it")
    folder = table.parent if str(table.parent) else Path(".")
    if not folder.is_dir():
        raise FileNotFoundError(f"{table}: the folder {folder} does not exist"
                                + (" (it is a file)" if folder.exists() else "")
                                + "; create it first")
    tmps: list[str] = []
    placed = None
    try:
        for target in (table, side):
            fd, tmp = new_temp_file(folder / target.name)
            os.close(fd)
            tmps.append(tmp)
        _write_table(log, tmps[0], fmt)
        _write_text(tmps[1], json.dumps(log.meta, indent=2, allow_nan=False) + "\n")
        for tmp in tmps:
            _fsync(tmp)
        if side.exists():  # an old sidecar must not end up describing the new table
            os.remove(side)
        os.replace(tmps[0], table)
        placed = table
        os.replace(tmps[1], side)
        placed = None
        _fsync(folder)
    except BaseException:
        for tmp in tmps:
            with contextlib.suppress(FileNotFoundError):
                os.remove(tmp)
        if placed is not None:  # the table is in place but its sidecar is not: undo
            with contextlib.suppress(FileNotFoundError):
                os.remove(placed)
        raise
    return table


# ------------------------------------------------------------------------------- reading

# ASCII digits only: Python's float() also takes other scripts' digits, which a table must not
_NUMBER = re.compile(r"^\s*[+-]?(?:(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|nan|inf|infinity)\s*$",
                     re.IGNORECASE | re.ASCII)


def _read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as err:
        raise LogFormatError(path, f"not UTF-8 text ({err.reason} at byte {err.start}); "
                             "expected a CSV file", kind="non_numeric") from None
    lines = text.rstrip("\r\n\t ").splitlines()
    if not lines or not lines[0].strip():
        raise LogFormatError(path, "empty file; expected a header row naming the columns",
                             kind="missing_column", column=COLUMNS[0])
    names = [s.strip() for s in lines[0].split(",")]
    check_header(names, path)
    body = lines[1:]
    for i, line in enumerate(body):
        if not line.strip():
            raise LogFormatError(path, "blank line inside the table; expected one sample per "
                                 "line", kind="non_numeric", sample=i, csv_line=True)
    if not body:
        return names, np.empty((0, len(names)))
    try:
        data = np.loadtxt(io.StringIO("\n".join(body)), delimiter=",", dtype=np.float64,
                          comments=None, ndmin=2)
        if data.shape[1] == len(names):
            return names, data
    except ValueError:
        pass
    # slow path, only to say exactly where the fast parser stopped
    for i, line in enumerate(body):
        cells = line.split(",")
        if len(cells) != len(names):
            raise LogFormatError(path, f"has {len(cells)} fields but the header has "
                                 f"{len(names)}", kind="ragged_row", sample=i, csv_line=True)
        for name, cell in zip(names, cells, strict=True):
            if not _NUMBER.match(cell):
                raise LogFormatError(path, f"value {cell.strip()!r} is not a number; expected "
                                     "a decimal float such as 0.125 or -1.5e-3",
                                     kind="non_numeric", column=name, sample=i, csv_line=True)
    raise LogFormatError(path, "could not be parsed as numeric CSV", kind="non_numeric")


def _read_parquet(path: Path) -> tuple[list[str], np.ndarray]:
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        table = pq.read_table(path)
        names = list(table.column_names)
    except UnicodeDecodeError as err:
        raise LogFormatError(path, f"a column name is not UTF-8 text (byte {err.start}: "
                             f"{err.object[max(0, err.start - 8):err.end + 8]!r}); expected the "
                             "column names of docs/log-format.md", kind="non_numeric") from None
    except (pa.ArrowException, OSError) as err:
        raise LogFormatError(path, f"not a readable Parquet file ({err})",
                             kind="non_numeric") from None
    check_header(names, path)
    data = np.empty((table.num_rows, len(names)))
    for j, name in enumerate(names):
        col = table.column(name)
        if col.null_count:
            i = int(np.flatnonzero(col.is_null().to_numpy(zero_copy_only=False))[0])
            raise LogFormatError(path, "value is null (missing); expected a number",
                                 kind="non_numeric", column=name, sample=i)
        typ = col.type
        if pa.types.is_floating(typ) or pa.types.is_integer(typ):
            data[:, j] = col.to_numpy().astype(np.float64)
            continue
        values = col.to_pylist()
        for i, v in enumerate(values):
            if not (isinstance(v, str) and _NUMBER.match(v)):
                raise LogFormatError(path, f"value {v!r} is not a number (column type {typ}); "
                                     "expected float64", kind="non_numeric", column=name,
                                     sample=i)
        data[:, j] = np.asarray(values, dtype=np.float64)
    return names, data


def _resolve_existing(path) -> Path:
    p = Path(path)
    if p.suffix in FORMATS:
        if p.is_dir():
            raise LogFormatError(p, "is a folder; expected a log table file (.csv or "
                                 ".parquet)", kind="not_a_file")
        if not p.exists():
            raise FileNotFoundError(f"{p}: no such log table")
        others = [p.with_suffix(s) for s in FORMATS if s != p.suffix
                  and p.with_suffix(s).exists()]
        if others:
            raise LogFormatError(p, f"{others[0].name} lies beside it and shares its sidecar "
                                 f"{sidecar_path(p).name}; a log name holds one table, so "
                                 "the sidecar cannot tell which one it describes: remove the "
                                 "stale one (or rename it with its own sidecar)",
                                 kind="ambiguous_table")
        return p
    if p.is_dir():
        raise LogFormatError(p, "is a folder; expected a log table (<name>.csv or "
                             "<name>.parquet) or its name", kind="not_a_file")
    stem = p.with_suffix("") if p.suffix == ".json" else p
    found = [stem.with_name(stem.name + s) for s in FORMATS
             if stem.with_name(stem.name + s).exists()]
    if len(found) != 1:
        if found:
            raise LogFormatError(stem, f"both {[f.name for f in found]} exist and share one "
                                 "sidecar; a log name holds one table: remove the stale one",
                                 kind="ambiguous_table")
        raise FileNotFoundError(f"{p}: expected exactly one of "
                                f"{[stem.name + s for s in FORMATS]}, found none")
    return found[0]


def read_log(path, *, limits: ValidationLimits = DEFAULT_LIMITS,
             accept_edited_table: bool = False) -> RunLog:
    """Read and validate a log written by :func:`write_log` or by a converter.

    Args:
        path: ``<name>.csv`` or ``<name>.parquet`` (format from the suffix); ``<name>`` or
            ``<name>.json`` find the one table of that name.
        limits: thresholds of the value checks.
        accept_edited_table: read a table whose content no longer matches the sidecar's
            ``table_sha256`` (an edited table); the log's ``meta.extra.edited_table`` then
            records the hash the sidecar held. Default: such a table is an error.

    Returns:
        The run; ``meta`` is the sidecar (with optional keys filled in, ``columns`` in
        canonical order and ``table_sha256`` that of the table read).

    Raises:
        FileNotFoundError: no table.
        LogFormatError: anything wrong in the sidecar, the table or the values; the message
            names the file, the column and the sample (see ``docs/log-format.md``). Kind
            ``"table_hash"``: the table differs from the one the sidecar describes
            (truncated, corrupted or edited); ``"ambiguous_table"``: a CSV and a Parquet
            table share the sidecar.
    """
    table = _resolve_existing(path)
    side = sidecar_path(table)
    with input_boundary(lambda detail: LogFormatError(table, detail, kind="unreadable")):
        return _read_log(table, side, limits, accept_edited_table)


def _read_log(table: Path, side: Path, limits, accept_edited_table: bool) -> RunLog:
    if not side.exists():
        raise LogFormatError(table, f"sidecar {side.name} is missing; every log needs its JSON "
                             f"sidecar beside the table (a table without one is also what an "
                             "interrupted write leaves)", kind="sidecar_missing")

    raw = read_json(side, "sidecar", lambda detail: LogFormatError(
        side, f"sidecar is {detail}", kind="sidecar_invalid"))
    with input_boundary(lambda detail: LogFormatError(side, f"sidecar {detail}",
                                                      kind="sidecar_invalid")):
        meta = check_meta(raw, side)
    fmt = FORMATS[table.suffix]
    names, data = _read_csv(table) if fmt == "csv" else _read_parquet(table)
    if meta["columns"] != names:
        raise LogFormatError(side, f"sidecar 'columns' {meta['columns']} differ from the "
                             f"table header {names} (order matters)", kind="sidecar_columns")
    cols = {name: np.ascontiguousarray(data[:, j]) for j, name in enumerate(names)}
    check_values(cols, meta, table, limits=limits, csv_line=fmt == "csv")
    recorded, actual = meta["table_sha256"], table_hash(cols)
    if recorded is not None and recorded != actual:
        if not accept_edited_table:
            raise LogFormatError(
                table, f"the table's content (sha256 {actual[:12]}...) differs from the one "
                f"its sidecar {side.name} describes (table_sha256 {recorded[:12]}...): the file "
                "was truncated, corrupted or edited after it was written; restore it, or read "
                "it on purpose with accept_edited_table=True (hipsim identify "
                "--accept-edited-log)", kind="table_hash")
        meta["extra"] = {**meta["extra"], "edited_table": {"recorded_table_sha256": recorded}}
    meta["columns"] = list(COLUMNS)
    return RunLog.from_columns(cols, meta)
