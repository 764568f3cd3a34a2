"""Import LabVIEW TDMS recordings of the rig as run logs, through a channel-mapping file.

The mapping (JSON or TOML) says which TDMS channel feeds each log column and how to scale it
to SI. See docs/log-format.md, section "TDMS import".
"""

from __future__ import annotations

import hashlib
import json
import math
import tomllib
from pathlib import Path

import numpy as np

from ident.core.errors import input_boundary
from ident.core.jsonfile import check_json_values, read_json
from ident.core.version import software_info
from ident.logs.runlog import RunLog, make_meta, write_log
from ident.logs.validate import (
    COLUMNS,
    DEFAULT_LIMITS,
    LOAD_TIMINGS,
    TORQUE_TIMINGS,
    UNIT_FACTORS,
    UNITS,
    LogFormatError,
    ValidationLimits,
    check_meta,
    check_values,
)

__all__ = ["MAPPING_KEYS", "MAPPING_SCHEMA", "import_tdms", "load_mapping"]

MAPPING_SCHEMA = "hipsim.tdms-map/1"
"""Schema identifier of a channel-mapping file."""

MAPPING_KEYS = ("schema", "group", "channels", "sample_rate_hz", "profile", "time_origin",
                "source", "seed", "notes", "extra", "torque_timing",
                "load_timing")
"""Allowed top-level keys of a mapping."""

_SPEC_KEYS = {"channel", "group", "scale", "unit", "offset", "constant", "waveform"}


def load_mapping(mapping) -> tuple[dict, str]:
    """Read a mapping (path to ``.json`` / ``.toml``, or a dict) -> (dict, name for messages)."""
    if isinstance(mapping, dict):
        with input_boundary(lambda d: LogFormatError("mapping", f"mapping {d}", kind="mapping")):
            return json.loads(json.dumps(mapping)), "mapping"
    p = Path(mapping)
    if p.suffix != ".toml":
        return read_json(p, "TDMS mapping file", lambda detail: LogFormatError(
            p, f"mapping file is {detail}", kind="mapping")), str(p)
    with input_boundary(lambda d: LogFormatError(p, f"mapping file {d}", kind="mapping")):
        try:
            with open(p, "rb") as f:
                doc = tomllib.load(f)
        except FileNotFoundError:
            raise FileNotFoundError(f"{p}: no such TDMS mapping file") from None
        except tomllib.TOMLDecodeError as err:
            raise LogFormatError(p, f"mapping file is not valid TOML ({err})",
                                 kind="mapping") from None
    bad = check_json_values(doc)
    if bad is not None:
        raise LogFormatError(p, f"mapping file: {bad}", kind="mapping")
    return doc, str(p)


def _is_str(v) -> bool:
    return isinstance(v, str) and bool(v)


def _positive(v) -> bool:
    return _number(v) and v > 0


def _c_long_or_null(v) -> bool:
    return v is None or (isinstance(v, int) and not isinstance(v, bool) and abs(v) < 2**63)


# one rule per top-level value: (test, what is expected); absent keys are not tested
_TOP_RULES = {
    "schema": (lambda v: v == MAPPING_SCHEMA, f"{MAPPING_SCHEMA!r}"),
    "group": (_is_str, "a TDMS group name (non-empty string)"),
    "sample_rate_hz": (_positive, "a positive number [Hz]"),
    "time_origin": (lambda v: v in ("first_sample", "as_recorded"),
                    "'first_sample' or 'as_recorded'"),
    "source": (lambda v: v in ("tdms", "rig"), "'tdms' or 'rig'"),
    "seed": (_c_long_or_null, "an integer (C long) or null"),
    "notes": (lambda v: isinstance(v, str), "a string"),
    "extra": (lambda v: isinstance(v, dict), "an object"),
    "torque_timing": (lambda v: v in TORQUE_TIMINGS, f"one of {list(TORQUE_TIMINGS)}"),
    "load_timing": (lambda v: v in LOAD_TIMINGS, f"one of {list(LOAD_TIMINGS)}"),
    "profile": (lambda v: isinstance(v, dict), '{"name": ..., "period_s": ...}'),
}
_PROFILE_RULES = {
    "name": (_is_str, "a non-empty string"),
    "period_s": (lambda v: v is None or _positive(v),
                 "a positive number [s], or null for a non-periodic run (which cannot be "
                 "identified: identification splits a log into cycles)"),
}


def _number(v) -> bool:
    return isinstance(v, int | float) and not isinstance(v, bool) and math.isfinite(v)


def _check_mapping(m, where) -> dict:
    def bad(detail, column=None):
        return LogFormatError(where, detail, kind="mapping", column=column)

    if not isinstance(m, dict):
        raise bad("mapping must be an object")
    unknown = sorted(set(m) - set(MAPPING_KEYS))
    if unknown:
        raise bad(f"unknown mapping key(s) {unknown}; allowed: {list(MAPPING_KEYS)}")
    required = ("profile", "torque_timing", "load_timing")
    missing = [k for k in required if k not in m]
    if missing:
        raise bad(f"mapping has no {missing}: 'profile' is {{\"name\": ..., \"period_s\": ...}}; "
                  "'torque_timing' and 'load_timing' say when the drive's torque and the load "
                  "cell were sampled ('period': the mean over the sample interval, 'instant': "
                  "sampled at t_k), which a TDMS file does not record and a wrong guess biases "
                  "the fit (docs/log-format.md)")
    for rules, obj, pre in ((_TOP_RULES, m, ""), (_PROFILE_RULES, m["profile"], "profile.")):
        if pre and "period_s" not in obj:
            raise bad("'profile' has no 'period_s' (the cycle period [s], or null)")
        for key, (ok, want) in rules.items():
            if key in obj and not ok(obj[key]):
                raise bad(f"'{pre}{key}' must be {want}, got {type(obj[key]).__name__} "
                          f"{obj[key]!r}")
        if pre and "name" not in obj:
            raise bad("'profile' has no 'name'")
    chans = m.get("channels")
    if not isinstance(chans, dict):
        raise bad("mapping has no 'channels' object {column: channel spec}")
    extra = [c for c in chans if c not in COLUMNS]
    if extra:
        raise bad(f"maps unknown column(s) {extra}; columns are {list(COLUMNS)}", extra[0])
    missing = [c for c in COLUMNS if c not in chans and c != "t_s"]
    if missing:
        raise bad(f"no channel mapped to this column (also unmapped: {missing[1:]})",
                  missing[0])
    out = {}
    for col, spec in chans.items():
        if isinstance(spec, str):
            spec = {"channel": spec}
        if not isinstance(spec, dict) or not spec.keys() <= _SPEC_KEYS:
            raise bad(f"channel spec must be a channel name or an object with keys from "
                      f"{sorted(_SPEC_KEYS)}, got {spec!r}", col)
        kinds = [k for k in ("channel", "constant", "waveform") if k in spec]
        if len(kinds) != 1:
            raise bad("give exactly one of 'channel', 'constant' or (t_s only) 'waveform'", col)
        if "waveform" in spec and col != "t_s":
            raise bad("'waveform' (time from wf_increment) is only for t_s", col)
        if "constant" in spec and not _number(spec["constant"]):
            raise bad(f"'constant' must be a finite number, got {spec['constant']!r}", col)
        if "scale" in spec and "unit" in spec:
            raise bad("give 'scale' or 'unit', not both", col)
        if "unit" in spec and spec["unit"] not in UNIT_FACTORS[UNITS[col]]:
            raise bad(f"unit {spec['unit']!r} is not known for a column in {UNITS[col]!r}; "
                      f"known: {list(UNIT_FACTORS[UNITS[col]])} (or give 'scale')", col)
        for k in ("scale", "offset"):
            if k in spec and not _number(spec[k]):
                raise bad(f"{k!r} must be a finite number, got {spec[k]!r}", col)
        if "scale" in spec and spec["scale"] == 0:
            raise bad("'scale' must not be zero", col)
        if "channel" in spec or "waveform" in spec:
            g = spec.get("group", m.get("group"))
            if not isinstance(g, str):
                raise bad("no TDMS group: set the mapping's 'group' or the spec's 'group'", col)
            spec = {**spec, "group": g}
        out[col] = spec
    return out


def _channel(tdms, spec, col, where):
    group, name = spec["group"], spec.get("channel", spec.get("waveform"))
    groups = [g.name for g in tdms.groups()]
    if group not in groups:
        raise LogFormatError(where, f"mapped to group {group!r}, which the TDMS file lacks; "
                             f"groups: {groups}", kind="missing_channel", column=col)
    names = [c.name for c in tdms[group].channels()]
    if name not in names:
        raise LogFormatError(where, f"mapped to channel {name!r}, which group {group!r} lacks; "
                             f"channels: {names}", kind="missing_channel", column=col)
    return tdms[group][name]


def _raw_values(ch, col, where) -> np.ndarray:
    data = ch[:]
    if np.issubdtype(data.dtype, np.datetime64):
        return data
    if not (np.issubdtype(data.dtype, np.number) and not np.iscomplexobj(data)):
        raise LogFormatError(where, f"channel {ch.name!r} holds {data.dtype} data; expected "
                             "real numbers", kind="non_numeric", column=col)
    return np.asarray(data, dtype=np.float64)


def _waveform_time(ch, n, col, where, as_recorded=False):
    props = ch.properties
    if "wf_increment" not in props:
        raise LogFormatError(where, f"channel {ch.name!r} has no wf_increment property, so "
                             "time cannot come from waveform timing; map t_s to a time "
                             "channel", kind="missing_channel", column=col)
    inc = float(props["wf_increment"])
    if not (math.isfinite(inc) and inc > 0):
        raise LogFormatError(where, f"channel {ch.name!r}: wf_increment = {inc!r}; expected a "
                             "positive interval [s]", kind="sample_rate", column=col)
    # i / rate rather than i * inc: the same instants, but 9 / 1000 prints as 0.009 where
    # 9 * 0.001 is 0.009000000000000001 (one ulp); the rate is 1 / inc to 12 digits
    rate = _round_rate(1.0 / inc)
    start = float(props.get("wf_start_offset", 0.0))
    if as_recorded and "wf_start_time" in props:  # absolute start, seconds since 1970
        start += _epoch_seconds(props["wf_start_time"])
    return start + np.arange(n) / rate, inc


def _epoch_seconds(ts) -> float:
    """A TDMS timestamp (numpy datetime64) -> [s] since 1970-01-01 UTC, microsecond ticks."""
    ts = np.datetime64(ts, "us")
    return float((ts - np.datetime64("1970-01-01T00:00:00", "us")) / np.timedelta64(1, "s"))


def _channel_info(ch, group) -> dict:
    """What the sidecar keeps of a mapped channel: name, unit string and waveform timing."""
    props = ch.properties
    keep = ("unit_string", "wf_start_time", "wf_start_offset", "wf_increment", "NI_UnitDescription")
    return {"group": group, "channel": ch.name,
            **{k: _jsonable(props[k]) for k in keep if k in props}}


def _check_rates(chans, stated, where, tol):
    """Every mapped channel with waveform timing at one rate, and that rate the stated one."""
    incs = [(col, ch, float(ch.properties["wf_increment"])) for col, ch in chans.items()
            if "wf_increment" in ch.properties]
    if not incs:
        return
    col0, ch0, inc0 = incs[0]
    # 1e-9: the rounding of a float32/float64 increment, far below any real rate difference
    odd = [(c, ch, i) for c, ch, i in incs if abs(i - inc0) > 1e-9 * inc0]
    if odd:
        c, ch, i = odd[0]
        raise LogFormatError(where, f"channels recorded at different rates: {ch0.name!r} "
                             f"({col0}) at {1 / inc0:.9g} Hz but {ch.name!r} ({c}) at "
                             f"{1 / i:.9g} Hz ({len(odd)} channel(s) differ); a log has one "
                             "rate: resample them onto one grid first", kind="mixed_rates",
                             column=c)
    if stated is not None and abs(stated * inc0 - 1.0) > tol:
        raise LogFormatError(where, f"the mapping states sample_rate_hz = {stated!r} but "
                             f"channel {ch0.name!r} has wf_increment = {inc0!r} s "
                             f"({1 / inc0:.9g} Hz), beyond the {tol:.0e} tolerance",
                             kind="sample_rate", column=col0)


def _round_rate(fs: float) -> float:
    # 12 significant digits remove the rounding of 1 / interval (~1e-16 relative) without
    # hiding any real rate difference
    return float(f"{fs:.12g}")


def _jsonable(v):
    if isinstance(v, bool | int | float | str) or v is None:
        return v if not (isinstance(v, float) and not math.isfinite(v)) else str(v)
    if isinstance(v, np.generic):
        return _jsonable(v.item())
    return str(v)


def import_tdms(tdms_path, mapping, out=None, *, overwrite: bool = False,
                limits: ValidationLimits = DEFAULT_LIMITS):
    """Read a TDMS file into a validated :class:`ident.logs.runlog.RunLog`.

    Args:
        tdms_path: the ``.tdms`` file.
        mapping: path of a ``.json`` / ``.toml`` mapping file, or the mapping as a dict.
        out: if given, also write the log there (:func:`ident.logs.runlog.write_log`).
        overwrite: passed to write_log.
        limits: thresholds of the value checks.

    Returns:
        The run, ``source`` from the mapping (default ``"tdms"``); ``meta["extra"]["tdms"]``
        records the TDMS file name and sha256, the root properties and the mapping.

    Raises:
        LogFormatError: bad mapping (kind ``"mapping"``), a mapped group or channel missing
            (``"missing_channel"``, naming it and listing what is there), channels of unequal
            length, and every check of :func:`ident.logs.runlog.read_log` on the imported values.
    """
    tdms_path = Path(tdms_path)
    with input_boundary(lambda d: LogFormatError(tdms_path, d, kind="unreadable")):
        return _import_tdms(tdms_path, mapping, out, overwrite, limits)


def _import_tdms(tdms_path, mapping, out, overwrite, limits):
    from nptdms import TdmsFile  # imported here: only TDMS users pay for it

    if tdms_path.is_dir():
        raise LogFormatError(tdms_path, "is a folder; expected a .tdms file", kind="not_a_file")
    m, mname = load_mapping(mapping)
    specs = _check_mapping(m, mname)
    where = f"{tdms_path} (mapped by {Path(mname).name})"
    try:
        tdms = TdmsFile.read(tdms_path)
    except FileNotFoundError:
        raise
    except Exception as err:  # nptdms raises bare ValueError/KeyError on corrupt files
        raise LogFormatError(tdms_path, f"not a readable TDMS file ({err})",
                             kind="non_numeric") from None

    raw, lengths, chans = {}, {}, {}
    for col in COLUMNS:
        spec = specs.get(col)
        if spec is None or "constant" in spec or "waveform" in spec:
            continue
        ch = _channel(tdms, spec, col, where)
        chans[col] = ch
        raw[col] = _raw_values(ch, col, where)
        lengths[col] = (f"{spec['group']}/{spec['channel']}", len(raw[col]))
    if not lengths:
        raise LogFormatError(where, "no column is mapped to a TDMS channel", kind="mapping")
    n = max(k for _, k in lengths.values())
    short = [(c, nm, k) for c, (nm, k) in lengths.items() if k != n]
    if short:
        c, nm, k = short[0]
        raise LogFormatError(where, f"channel {nm!r} has {k} values but the longest mapped "
                             f"channel has {n}; expected equal lengths", kind="ragged_row",
                             column=c)

    as_recorded = m.get("time_origin", "first_sample") == "as_recorded"
    _check_rates(chans, m.get("sample_rate_hz"), where, limits.rate_rel_tol)
    chan_groups = {c: (ch, specs[c]["group"]) for c, ch in chans.items()}
    cols, inc = {}, None
    tspec = specs.get("t_s")
    if tspec is None or "waveform" in tspec:
        if tspec is None:  # waveform timing of the first mapped channel that has one
            cands = [c for c in COLUMNS if c in raw]
            chs = [_channel(tdms, specs[c], c, where) for c in cands]
            with_wf = [ch for ch in chs if "wf_increment" in ch.properties]
            if not with_wf:
                raise LogFormatError(where, "t_s is not mapped and no mapped channel has "
                                     "wf_increment; map t_s to a time channel",
                                     kind="missing_channel", column="t_s")
            ch = with_wf[0]
        else:
            ch = _channel(tdms, tspec, "t_s", where)
        cols["t_s"], inc = _waveform_time(ch, n, "t_s", where, as_recorded)
        chan_groups["t_s"] = (ch, ch.group_name)
    for col in COLUMNS:
        spec = specs.get(col)
        if col in cols:
            continue
        if "constant" in spec:
            cols[col] = np.full(n, float(spec["constant"]))
            continue
        x = raw[col]
        if np.issubdtype(x.dtype, np.datetime64):
            if col != "t_s":
                raise LogFormatError(where, "channel holds timestamps; only t_s may",
                                     kind="non_numeric", column=col)
            # differences first, in integer ticks, so 1 ms steps stay exact; the absolute
            # start (seconds since 1970) is added only for time_origin = "as_recorded"
            start = (x[0] - np.datetime64("1970-01-01T00:00:00", "us")) / np.timedelta64(1, "s")
            x = (x - x[0]) / np.timedelta64(1, "s")
            if m.get("time_origin", "first_sample") == "as_recorded":
                x = x + start
        factor = spec.get("scale", UNIT_FACTORS[UNITS[col]].get(spec.get("unit"), 1.0))
        cols[col] = x * float(factor) + float(spec.get("offset", 0.0))
    if m.get("time_origin", "first_sample") == "first_sample":
        cols["t_s"] = cols["t_s"] - cols["t_s"][0]

    fs = m.get("sample_rate_hz")
    if fs is None:
        if inc is None and n >= 2:
            inc = float(np.median(np.diff(cols["t_s"])))
        fs = _round_rate(1.0 / inc) if inc else None  # or give sample_rate_hz in the mapping
    digest = hashlib.sha256(tdms_path.read_bytes()).hexdigest()
    tdms_info = {
        "file": tdms_path.name, "sha256": digest,
        "properties": {str(k): _jsonable(v) for k, v in tdms.properties.items()},
        "mapping": json.loads(json.dumps(m, default=str)),
        "channels": {c: _channel_info(ch, g) for c, (ch, g) in chan_groups.items()},
        "start_s": float(cols["t_s"][0]) if as_recorded else None,
    }
    prof = m["profile"]
    meta = make_meta(prof.get("name"), prof.get("period_s"),
                     source=m.get("source", "tdms"), sample_rate_hz=fs if fs else math.nan,
                     seed=m.get("seed"), notes=m.get("notes", ""),
                     torque_timing=m["torque_timing"], load_timing=m["load_timing"],
                     extra={**m.get("extra", {}), "tdms": tdms_info},
                     profile_extra={k: v for k, v in prof.items()
                                    if k not in ("name", "period_s")})
    if m.get("source", "tdms") not in ("tdms", "rig"):
        raise LogFormatError(mname, "'source' of an imported log must be 'tdms' or 'rig'",
                             kind="mapping")
    meta = check_meta({**meta, "n_samples": n, "software": software_info()}, mname, fill=True)
    check_values(cols, meta, where, limits=limits)
    log = RunLog.from_columns(cols, meta)
    if out is not None:
        write_log(log, out, overwrite=overwrite, limits=limits)
    return log
