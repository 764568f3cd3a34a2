"""Run-log schema constants and host-side validation of logged data.

The schema (columns, units, sidecar keys) and the checks every log passes on the way in and
out, raising :class:`LogFormatError`. See docs/log-format.md, section "Validation rules".
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass

import numpy as np

from ident.core.errors import HipsimInputError
from ident.core.version import software_info

__all__ = [
    "COLUMNS",
    "DEFAULT_LIMITS",
    "LogFormatError",
    "SCHEMA",
    "SIDECAR_KEYS",
    "TORQUE_TIMINGS",
    "LOAD_TIMINGS",
    "SOURCES",
    "TIMING_KEYS",
    "UNITS",
    "UNIT_FACTORS",
    "ValidationLimits",
    "check_header",
    "check_meta",
    "check_values",
    "from_hipsim_simulator",
    "table_hash",
]

SCHEMA = "hipsim.log/1"
"""Schema identifier written to, and required in, every sidecar."""

COLUMNS: tuple[str, ...] = (
    "t_s",
    "theta1_rad", "theta2_rad", "theta3_rad",
    "tau1_Nm", "tau2_Nm", "tau3_Nm",
    "load_N",
    "fe1_rad", "aa1_rad", "ier1_rad",
    "fe2_rad", "aa2_rad", "ier2_rad",
    "ref_fe_rad", "ref_aa_rad", "ref_ier_rad",
    "ref_load_N",
)  # fmt: skip
"""The table's columns in canonical order (the order :func:`ident.logs.runlog.write_log` uses)."""

UNITS: dict[str, str] = {
    c: ("s" if c == "t_s" else "N m" if c.startswith("tau") else "N" if c.endswith("_N")
        else "rad")
    for c in COLUMNS
}
"""Unit of every column, canonical spelling (the sidecar's ``units`` must equal this)."""

SOURCES = ("synthetic", "rig", "tdms")
"""Allowed values of the sidecar's ``source``."""

SIDECAR_KEYS: dict[str, bool] = {
    "schema": True, "columns": True, "units": True, "n_samples": True,
    "sample_rate_hz": True, "profile": True, "source": True, "software": True,
    "seed": False, "true_params": False, "notes": False, "extra": False,
    "torque_timing": False, "load_timing": False, "table_sha256": False,
}  # fmt: skip
"""Top-level sidecar keys, mapped to whether a sidecar file must contain them."""

TORQUE_TIMINGS = ("period", "instant")
"""Allowed values of the sidecar's ``torque_timing``: ``"period"`` (row k is the mean torque
over [t_k, t_k + 1/rate), as a drive averaging its current over the control period reports it
and as the simulator holds it) or ``"instant"`` (sampled at t_k)."""

LOAD_TIMINGS = ("period", "instant")
"""Allowed values of the sidecar's ``load_timing``: ``"instant"`` (the default: row k is the
load cell sampled at t_k, a continuous force) or ``"period"`` (row k is the load applied over
[t_k, t_k + 1/rate), as the simulator's loading system holds it, constant over the period)."""

_OPTIONAL_DEFAULTS = {"seed": None, "true_params": None, "notes": "", "extra": {},
                      "torque_timing": "period", "load_timing": "instant", "table_sha256": None}

TIMING_KEYS = ("torque_timing", "load_timing")
"""Sidecar keys every log not written by hipsim's simulator must state (no silent default:
the wrong torque timing biases the screw inertia by a few %, docs/log-format.md)."""


def from_hipsim_simulator(meta: dict) -> bool:
    """True for a sidecar written by hipsim's simulator (``source`` ``"synthetic"`` and
    ``software.name`` ``"hipsim"``); only such a log may leave the timing keys out."""
    sw = meta.get("software")
    return meta.get("source") == "synthetic" and isinstance(sw, dict) and sw.get("name") == "hipsim"


UNIT_FACTORS: dict[str, dict[str, float]] = {
    # factor that multiplies a value in the key unit to give the canonical (SI) unit
    "rad": {"rad": 1.0, "deg": math.pi / 180.0, "mrad": 1e-3, "rev": 2.0 * math.pi},
    "N m": {"N m": 1.0, "N mm": 1e-3, "mN m": 1e-3, "N cm": 1e-2},
    "N": {"N": 1.0, "kN": 1e3, "daN": 10.0, "lbf": 4.4482216152605},
    "s": {"s": 1.0, "ms": 1e-3, "us": 1e-6},
}
"""Known alternative units per canonical unit, with the factor converting them to SI."""


class LogFormatError(HipsimInputError):
    """A run log (table, sidecar, TDMS file or mapping) is malformed.

    Attributes:
        path: the file (or a description of the in-memory object) that is wrong.
        kind: short machine-readable code, e.g. ``"nan"``, ``"missing_column"``,
            ``"dropped_samples"``, ``"units"``, ``"sidecar_missing"`` (see
            ``docs/log-format.md`` for the full list).
        column: the offending column, or None when the problem is not in one column.
        sample: 0-based data-row index of the first offending sample, or None.
    """

    def __init__(self, path, detail: str, *, kind: str, column: str | None = None,
                 sample: int | None = None, csv_line: bool = False):
        self.path = str(path)
        self.kind = kind
        self.column = column
        self.sample = None if sample is None else int(sample)
        where = [self.path]
        if column is not None:
            where.append(f"column {column!r}")
        if self.sample is not None:
            where.append(f"sample {self.sample}"
                         + (f" (CSV line {self.sample + 2})" if csv_line else ""))
        super().__init__(", ".join(where) + ": " + detail)


@dataclass(frozen=True)
class ValidationLimits:
    """Thresholds of the value checks (all SI). The defaults suit the 2(3PUS+S) rig.

    Attributes:
        dt_rel_tol: [1] allowed deviation of a sample interval from 1/sample_rate, relative.
            1 % (10 us at 1 kHz): a real-time loop timestamps each tick far more precisely;
            a larger deviation means the sample was not taken on the tick, and
            differentiating theta at 1/fs would then carry a rate error of the same size.
        rate_rel_tol: [1] allowed deviation of the mean sample interval (over the whole log)
            from 1/sample_rate, relative: 5e-5 (50 ppm). The derivatives use the stated rate,
            so a rate error e scales the accelerations by about (1 + e)^2 and biases the
            fitted inertias. Measured on an analytic 4-cycle ISO log (2026-12-18): a 0.5 %
            error moves the screw inertia by 1.28 % (slope 2.6; the simulated rig showed 2 %,
            slope 4), 50 ppm by 0.006 %, against its standard error of 0.57 %: 50 ppm bounds
            the bias to 0.02 %, under a tenth of the standard error of a 20-cycle fit. A quartz
            clock (20-50 ppm) passes; 1000.07 Hz stated as 1000 Hz (70 ppm) does not.
            Timestamps quantised to 1 us get 1 us / span on top.
        screw_lead_m: [m/rev] lead p used to turn theta into a slider height
            L = theta p / (2 pi) (paper Table 1: p = 0.01 m).
        slider_range_m: [m] plausible slider heights (lo, hi). The screws are about 1 m long
            (0..1 m); 5 cm either side leaves room for homing offsets without letting a
            degree-valued column through (degrees read as radians put L above 1.05 m as soon
            as the true L exceeds 2 cm).
        screw_rate_max: [rad/s] fastest plausible screw speed: 2 pi 100 rad/s = 6000 rpm,
            i.e. 1 m/s of slider speed, above any servo on this screw (ISO walking peaks at
            about 0.28 m/s = 173 rad/s) but well below the same motion in deg/s (9900).
        angle_max: [rad] largest plausible |gait angle|. The rig stays within 0.5 rad; 1.5 rad
            (86 deg) leaves a 3x margin, and walking angles written in degrees (peaks of
            18-25 deg) exceed it.
        torque_max: [N m] largest plausible |motor torque|. Typical torques are 0.1-1 N m;
            50 N m would push 31 kN through the screw. The same torques in N mm (100-1000)
            exceed it.
        load_max: [N] largest plausible |axial load|: 20 kN, 6x the cylinder's 3000 N maximum.
        load_kn_below: [N] a loaded run whose whole load column stays below this looks like kN:
            10 N is 30x below the cylinder's 300 N minimum, and a 300-3000 N run in kN reads
            0.3-3.
        load_zero_below: [N] a reference load whose |values| all stay below this is an unloaded
            run (the load column is then load-cell noise, not kN). 0.05 N is the smallest
            value a kN column of a loaded run (>= 50 N) can show.
    """

    dt_rel_tol: float = 0.01
    rate_rel_tol: float = 5e-5
    screw_lead_m: float = 0.01
    slider_range_m: tuple[float, float] = (-0.05, 1.05)
    screw_rate_max: float = 2.0 * math.pi * 100.0
    angle_max: float = 1.5
    torque_max: float = 50.0
    load_max: float = 2.0e4
    load_kn_below: float = 10.0
    load_zero_below: float = 0.05


DEFAULT_LIMITS = ValidationLimits()


# ----------------------------------------------------------------------------------- sidecar


def _is_number(x) -> bool:
    return isinstance(x, int | float) and not isinstance(x, bool)


def _unit_hint(unit: str, want: str) -> str:
    factor = UNIT_FACTORS.get(want, {}).get(unit)
    if factor is not None:
        return f"; convert the column (multiply by {factor!r}) and declare {want!r}"
    return ""


def check_meta(meta, path, *, fill: bool = False) -> dict:
    """Check a sidecar's structure and return it with optional keys filled in.

    Args:
        meta: the parsed sidecar (a dict of JSON values).
        path: file name (or description) used in error messages.
        fill: also fill the derived keys ``schema``, ``columns``, ``units`` and ``software``
            when absent (for logs built in memory); ``n_samples`` is never filled here.

    Returns:
        A new dict with every key of :data:`SIDECAR_KEYS` present.

    Raises:
        LogFormatError: kind ``"schema"`` for an unknown schema, ``"sidecar_units"`` for a
            unit that differs from :data:`UNITS`, ``"sidecar_columns"`` for a wrong column
            list, ``"sidecar_invalid"`` for anything else (missing/unknown keys, wrong types).
    """

    def bad(detail, kind="sidecar_invalid", column=None):
        return LogFormatError(path, "sidecar " + detail, kind=kind, column=column)

    if not isinstance(meta, dict):
        raise bad(f"must be a JSON object, got {type(meta).__name__}")
    meta = dict(meta)
    if fill:
        meta.setdefault("schema", SCHEMA)
        meta.setdefault("columns", list(COLUMNS))
        meta.setdefault("units", dict(UNITS))
        meta.setdefault("software", software_info())
    if "schema" not in meta:
        raise bad(f"has no 'schema' key; expected \"schema\": {SCHEMA!r}", kind="schema")
    if meta["schema"] != SCHEMA:
        raise bad(f"schema {meta['schema']!r} is unknown; this hipsim reads {SCHEMA!r}",
                  kind="schema")
    unknown = sorted(k for k in meta if k not in SIDECAR_KEYS)
    if unknown:
        raise bad(f"has unknown key(s) {unknown}; allowed keys are {list(SIDECAR_KEYS)} "
                  "(put tool-specific metadata under 'extra')")
    missing = [k for k, req in SIDECAR_KEYS.items() if req and k not in meta]
    if missing:
        raise bad(f"is missing required key(s) {missing}")
    untimed = [k for k in TIMING_KEYS if k not in meta]
    if untimed and not from_hipsim_simulator(meta):
        raise bad(f"does not state {untimed}: a log not written by hipsim's simulator must "
                  "say when its torques and loads were sampled ('torque_timing': 'period' "
                  "= mean over the sample interval, or 'instant' = sampled at t_k; "
                  "'load_timing' likewise); a wrong guess biases the screw inertia by a few "
                  "% (docs/log-format.md)", kind="sidecar_timing")
    for k, v in _OPTIONAL_DEFAULTS.items():
        if k not in meta:
            meta[k] = json.loads(json.dumps(v))

    cols = meta["columns"]
    if not (isinstance(cols, list) and all(isinstance(c, str) for c in cols)):
        raise bad("'columns' must be a list of column names", kind="sidecar_columns")
    if sorted(cols) != sorted(COLUMNS):
        miss = [c for c in COLUMNS if c not in cols]
        extra = [c for c in cols if c not in COLUMNS]
        raise bad(f"'columns' lists {extra or 'no'} unknown and {miss or 'no'} missing "
                  f"names; expected each of {list(COLUMNS)} once", kind="sidecar_columns")
    units = meta["units"]
    if not isinstance(units, dict):
        raise bad("'units' must be an object {column: unit}", kind="sidecar_units")
    for c in COLUMNS:
        if c not in units:
            raise bad(f"'units' has no entry for {c!r}; expected {UNITS[c]!r}",
                      kind="sidecar_units", column=c)
        if not isinstance(units[c], str):
            raise bad(f"'units.{c}' must be a string, got {type(units[c]).__name__} "
                      f"{units[c]!r}; expected {UNITS[c]!r}", kind="sidecar_units", column=c)
        if units[c] != UNITS[c]:
            raise bad(f"declares unit {units[c]!r}, expected {UNITS[c]!r}"
                      + _unit_hint(units[c], UNITS[c]), kind="sidecar_units", column=c)
    extra_units = sorted(set(units) - set(COLUMNS))
    if extra_units:
        raise bad(f"'units' names unknown column(s) {extra_units}", kind="sidecar_units")

    n = meta["n_samples"]
    if not (isinstance(n, int) and not isinstance(n, bool) and n >= 2):
        raise bad(f"'n_samples' must be an integer >= 2, got {n!r}")
    fs = meta["sample_rate_hz"]
    if not (_is_number(fs) and math.isfinite(fs) and fs > 0):
        raise bad(f"'sample_rate_hz' must be a positive number [Hz], got {fs!r}")
    meta["sample_rate_hz"] = float(fs)
    prof = meta["profile"]
    if not (isinstance(prof, dict) and isinstance(prof.get("name"), str) and prof["name"]):
        raise bad(f"'profile' must be an object with a non-empty 'name', got {prof!r}")
    if "period_s" not in prof:
        raise bad("'profile' has no 'period_s' (the cycle period [s], or null)")
    per = prof["period_s"]
    if per is not None:
        if not (_is_number(per) and math.isfinite(per) and per > 0):
            raise bad(f"'profile.period_s' must be a positive number [s] or null, got {per!r}")
        meta["profile"] = {**prof, "period_s": float(per)}
    if meta["torque_timing"] not in TORQUE_TIMINGS:
        raise bad(f"'torque_timing' must be one of {list(TORQUE_TIMINGS)}, got "
                  f"{meta['torque_timing']!r}")
    if meta["load_timing"] not in LOAD_TIMINGS:
        raise bad(f"'load_timing' must be one of {list(LOAD_TIMINGS)}, got "
                  f"{meta['load_timing']!r}")
    if meta["source"] not in SOURCES:
        raise bad(f"'source' must be one of {list(SOURCES)}, got {meta['source']!r}")
    sw = meta["software"]
    if not (isinstance(sw, dict) and isinstance(sw.get("name"), str)
            and isinstance(sw.get("version"), str)):
        raise bad(f"'software' must be an object with string 'name' and 'version', got {sw!r}")
    seed = meta["seed"]
    if seed is not None and not (isinstance(seed, int) and not isinstance(seed, bool)):
        raise bad(f"'seed' must be an integer or null, got {seed!r}")
    if meta["true_params"] is not None and not isinstance(meta["true_params"], dict):
        raise bad("'true_params' must be an object {name: value} or null")
    if not isinstance(meta["notes"], str):
        raise bad("'notes' must be a string")
    if not isinstance(meta["extra"], dict):
        raise bad("'extra' must be an object")
    th = meta["table_sha256"]
    if th is not None and not (isinstance(th, str) and len(th) == 64
                               and all(ch in "0123456789abcdef" for ch in th)):
        raise bad(f"'table_sha256' must be 64 lowercase hex digits or null, got {th!r}")
    return meta


def table_hash(cols) -> str:
    """sha256 (hex) of the table alone: each column's name and float64 little-endian bytes,
    in canonical order. The same for a CSV and a Parquet file of one log; the sidecar records
    it as ``table_sha256`` and :func:`ident.logs.runlog.read_log` verifies it."""
    h = hashlib.sha256(b"hipsim.log.table/1\n")
    for c in COLUMNS:
        h.update(c.encode() + b"\0")
        h.update(np.ascontiguousarray(cols[c], dtype="<f8").tobytes())
    return h.hexdigest()


# ------------------------------------------------------------------------------------ header

_INDEX_NAMES = {"", "Unnamed: 0", "index", "__index_level_0__"}


def check_header(names, path) -> None:
    """Check a table's column names: each of :data:`COLUMNS` exactly once, nothing else.

    Raises:
        LogFormatError: kinds ``"duplicate_column"``, ``"missing_column"``,
            ``"extra_column"``; the message names the column.
    """
    seen = set()
    for name in names:
        if name in seen:
            raise LogFormatError(path, "appears twice in the header; expected once",
                                 kind="duplicate_column", column=name)
        seen.add(name)
    missing = [c for c in COLUMNS if c not in seen]
    if missing:
        raise LogFormatError(
            path, "missing from the table"
            + (f" (also missing: {missing[1:]})" if missing[1:] else "")
            + f"; the header has {list(names)}", kind="missing_column", column=missing[0])
    extra = [c for c in names if c not in COLUMNS]
    if extra:
        hint = (" (looks like a pandas index: write with index=False)"
                if extra[0] in _INDEX_NAMES else "")
        raise LogFormatError(
            path, f"unknown column{hint}; a log holds exactly {list(COLUMNS)} "
            f"(unknown: {extra})", kind="extra_column", column=extra[0])


# ------------------------------------------------------------------------------------ values


def _first(mask) -> tuple[int, int]:
    idx = np.flatnonzero(mask)
    return int(idx[0]), int(idx.size)


def _check_finite(cols, path, csv_line):
    for c in COLUMNS:
        x = cols[c]
        for bad_mask, what in ((np.isnan(x), "NaN"), (np.isinf(x), "infinite")):
            if bad_mask.any():
                i, k = _first(bad_mask)
                v = float(x[i])
                raise LogFormatError(
                    path, f"value is {v!r} ({k} {what} sample(s) in this column); expected "
                    "finite numbers (cut gaps out of a recording, never fill them with NaN)",
                    kind="nan" if what == "NaN" else "inf", column=c, sample=i,
                    csv_line=csv_line)


TIMESTAMP_RESOLUTION_S = 1e-6
"""[s] timestamp quantisation allowed for in the mean-rate check (LabVIEW and most loggers
tick in microseconds)."""


def _check_mean_rate(t, fs, path, rate_tol):
    span = float(t[-1] - t[0])
    n_int = t.shape[0] - 1
    mean = span / n_int
    rel = mean * fs - 1.0
    allowed = rate_tol + TIMESTAMP_RESOLUTION_S / span
    if abs(rel) > allowed:
        raise LogFormatError(
            path, f"the time stamps give a mean rate of {1.0 / mean:.9g} Hz ({n_int} intervals "
            f"over {span:.9g} s) but the sidecar's sample_rate_hz = {fs!r}: they differ by "
            f"{abs(rel) * 1e6:.3g} ppm, more than the {allowed * 1e6:.3g} ppm allowed (a rate "
            "error e biases the fitted inertias by about 4 e); state the rate the time stamps "
            "give, or fix the time column", kind="sample_rate", column="t_s")


def _check_time(t, fs, path, tol, csv_line, rate_tol=5e-5):
    dt = np.diff(t)
    nonpos = dt <= 0
    if nonpos.any():
        j, k = _first(nonpos)
        a, b = float(t[j]), float(t[j + 1])
        raise LogFormatError(
            path, f"time goes from {a!r} s at sample {j} to {b!r} s; expected "
            f"strictly increasing time ({k} such step(s))", kind="non_monotonic_time",
            column="t_s", sample=j + 1, csv_line=csv_line)
    h = 1.0 / fs
    med = float(np.median(dt))
    if abs(med - h) > tol * h:
        hint = ""
        if abs(med - 1e3 * h) <= tol * 1e3 * h:
            hint = "; the time column looks like milliseconds: divide it by 1000"
        else:
            hint = (f"; either the sidecar's rate is wrong (the table suggests "
                    f"{1.0 / med:.6g} Hz) or the time column is not in seconds")
        raise LogFormatError(
            path, f"median sample interval is {med:.6g} s but the sidecar's sample_rate_hz "
            f"= {fs!r} means {h:.6g} s{hint}", kind="sample_rate", column="t_s")
    r = dt / h
    k = np.rint(r)
    regular = (k == 1) & (np.abs(r - 1) <= tol)
    # a gap is an (almost) whole number of intervals, with the same timing tolerance
    gap = (k >= 2) & (np.abs(r - k) <= tol)
    irregular = ~regular & ~gap
    if not (gap.any() or irregular.any()):
        _check_mean_rate(t, fs, path, rate_tol)
        return
    i_gap = int(np.argmax(gap)) if gap.any() else len(dt)
    i_irr = int(np.argmax(irregular)) if irregular.any() else len(dt)
    if i_gap < i_irr:
        missing = int(k[i_gap]) - 1
        a, b = float(t[i_gap]), float(t[i_gap + 1])
        raise LogFormatError(
            path, f"{missing} sample(s) missing after sample {i_gap}: time jumps from "
            f"{a!r} s to {b!r} s ({missing + 1} intervals of {h:.6g} s; "
            f"{int(gap.sum())} gap(s) in all); expected one sample every {h:.6g} s",
            kind="dropped_samples", column="t_s", sample=i_gap, csv_line=csv_line)
    raise LogFormatError(
        path, f"sample interval {dt[i_irr]:.9g} s (from sample {i_irr} to {i_irr + 1}) deviates "
        f"from 1/sample_rate = {h:.6g} s by {abs(r[i_irr] - 1):.3%}, more than the "
        f"{tol:.0%} allowed ({int(irregular.sum())} irregular interval(s) in all); expected "
        "regular sampling (resample the log onto a uniform grid)",
        kind="irregular_time", column="t_s", sample=i_irr + 1, csv_line=csv_line)


def _units_error(path, c, i, detail, csv_line):
    return LogFormatError(path, detail, kind="units", column=c, sample=i, csv_line=csv_line)


def _check_screw(c, x, fs, lim: ValidationLimits, path, csv_line):
    lo, hi = lim.slider_range_m
    to_L = lim.screw_lead_m / (2.0 * math.pi)  # theta [rad] -> slider height [m]
    L = x * to_L
    out = (L < lo) | (L > hi)
    if out.any():
        i, _ = _first(out)
        guesses = []
        xmin, xmax = float(x.min()), float(x.max())
        if lo <= xmin * math.pi / 180 * to_L and xmax * math.pi / 180 * to_L <= hi:
            guesses.append("degrees (convert with np.deg2rad)")
        if lo <= xmin * 1e-3 and xmax * 1e-3 <= hi:
            guesses.append("the slider height L_1 in millimetres (theta = 2 pi L_1 / p with "
                           f"L_1 in m and p = {lim.screw_lead_m} m)")
        guess = ("; the column looks like " + " or like ".join(guesses)) if guesses else ""
        v = float(x[i])
        raise _units_error(
            path, c, i, f"screw angle {v!r} rad puts the slider at L = theta p / (2 pi) = "
            f"{L[i]:.4g} m, outside the plausible {lo}..{hi} m; expected theta in rad (zero "
            f"with the slider at the screw base){guess}", csv_line)
    step = np.abs(np.diff(x))
    fast = step * fs > lim.screw_rate_max
    if fast.any():
        j, k = _first(fast)
        s = float(step[j])
        if abs(s - 2 * math.pi) < 0.2 * 2 * math.pi:  # a whole turn, give or take 20 %
            guess = "a single-turn angle wrapping at 2 pi: unwrap it (np.unwrap)"
        elif abs(s - 360.0) < 0.2 * 360.0:
            guess = "a single-turn angle in degrees wrapping at 360: unwrap and convert it"
        elif s * fs * math.pi / 180 <= lim.screw_rate_max:
            guess = "degrees (convert with np.deg2rad)"
        else:
            guess = "a glitch or a reset of the encoder"
        raise _units_error(
            path, c, j + 1, f"screw angle jumps by {s:.4g} rad in one sample, a speed of "
            f"{s * fs:.4g} rad/s ({k} such step(s)); expected at most {lim.screw_rate_max:.4g} "
            f"rad/s (6000 rpm); this looks like {guess}", csv_line)


def _check_abs(c, x, vmax, unit, alt_unit, alt_factor, why, path, csv_line):
    ax = np.abs(x)
    over = ax > vmax
    if over.any():
        i, k = _first(over)
        guess = ""
        if alt_unit is None:
            guess = "; a raw (unscaled) channel or a wrong scale factor?"
        elif float(ax.max()) * alt_factor <= vmax:
            guess = (f"; the column looks like {alt_unit}: multiply by {alt_factor!r} "
                     f"to get {unit}")
        raise _units_error(
            path, c, i, f"|value| = {ax[i]:.6g} {unit} exceeds {vmax:g} {unit} ({why}; "
            f"{k} sample(s) over){guess}", csv_line)


def _check_load(cols, lim: ValidationLimits, path, csv_line):
    for c in ("load_N", "ref_load_N"):
        _check_abs(c, cols[c], lim.load_max, "N", None, None,
                   "6x the cylinder's 3000 N maximum", path, csv_line)
    ref_max = float(np.max(np.abs(cols["ref_load_N"])))
    unloaded = ref_max < lim.load_zero_below
    for c in ("load_N", "ref_load_N"):
        x = np.abs(cols[c])
        xmax = float(x.max())
        if not unloaded and xmax < lim.load_kn_below:
            i = int(np.argmax(x))
            raise _units_error(
                path, c, i, f"the largest |load| is {xmax:.6g} N, below {lim.load_kn_below:g} N "
                f"in a loaded run (the reference load reaches {ref_max:.6g} N); the hydraulic "
                "cylinder applies 300-3000 N, so the column looks like kN: multiply by 1000",
                csv_line)


def check_values(cols, meta, path, *, limits: ValidationLimits = DEFAULT_LIMITS,
                 csv_line: bool = False) -> None:
    """Check the numbers of a log: finite, regular time, plausible units.

    Args:
        cols: {column: (N,) float64 array} for every name in :data:`COLUMNS`.
        meta: the checked sidecar (see :func:`check_meta`).
        path: file name used in messages.
        limits: thresholds of the checks.
        csv_line: also quote the CSV line number (sample + 2) in messages.

    Raises:
        LogFormatError: kinds ``"sidecar_n_samples"``, ``"nan"``, ``"inf"``,
            ``"non_monotonic_time"``, ``"sample_rate"``, ``"dropped_samples"``,
            ``"irregular_time"``, ``"units"``; the first problem found, in that order.
    """
    n = {c: int(np.shape(cols[c])[0]) for c in COLUMNS}
    n_tab = n["t_s"]
    uneven = [c for c in COLUMNS if n[c] != n_tab]
    if uneven:
        raise LogFormatError(path, f"has {n[uneven[0]]} samples but t_s has {n_tab}",
                             kind="ragged_row", column=uneven[0])
    if meta["n_samples"] != n_tab:
        raise LogFormatError(
            path, f"the sidecar says n_samples = {meta['n_samples']} but the table has "
            f"{n_tab} samples (truncated or appended file, or a stale sidecar)",
            kind="sidecar_n_samples")
    _check_finite(cols, path, csv_line)
    fs = meta["sample_rate_hz"]
    _check_time(cols["t_s"], fs, path, limits.dt_rel_tol, csv_line, limits.rate_rel_tol)
    for c in ("theta1_rad", "theta2_rad", "theta3_rad"):
        _check_screw(c, cols[c], fs, limits, path, csv_line)
    for c in ("tau1_Nm", "tau2_Nm", "tau3_Nm"):
        _check_abs(c, cols[c], limits.torque_max, "N m", "N mm", 1e-3,
                   "motor torques are 0.1-1 N m", path, csv_line)
    _check_load(cols, limits, path, csv_line)
    for c in COLUMNS:
        if c.endswith("_rad") and not c.startswith("theta"):
            _check_abs(c, cols[c], limits.angle_max, "rad", "degrees", math.pi / 180,
                       "gait angles stay within 0.5 rad", path, csv_line)
