"""Streaming a long test: block logs in order, constant memory, resumable, a per-cycle table.

:func:`track_logs` reads the block logs one at a time (each a run log, ``docs/log-format.md``,
as a rig writes one file per test block), checks that each continues the previous one, turns
it into tracked measurements (:func:`ident.track.data.track_data_from_log`) and feeds the
:class:`ident.track.tracker.Tracker`. Memory is one block plus a short overlap: the last
2 x trim samples of a block's raw log are prepended to the next block, so the derivative
smoother sees continuous data and no sample is lost at a block boundary.

Output folder (``out``):

- ``track.json``: marker (schema ``hipsim.track/1``) with the tracker settings and the
  assumptions (r_h, r_t, m_m, g; c_0 held or tracked);
- ``state.json``: the resumable state (tracker, overlap, blocks done with their content
  hash, and the committed size of ``cycles.csv``), rewritten atomically after each block;
- ``cycles.csv``: one row per completed cycle, appended after each block (flushed and
  synced before the state that commits it); on resume the file is cut back to the size the
  state committed, so an interrupted run never duplicates a row. When every input is done,
  the cycle still open at the end of the last block (its final samples are the smoother's
  end transient, or the test stopped inside it) follows as one *provisional* row with
  ``complete`` 0 and its ``n_rows``: it is not committed, so a run resumed with more blocks
  cuts it off and writes the cycle's final row once the cycle is complete;
- ``cycles.parquet`` (the same table) and ``plots/*.png``, written at the end.

Bad input: a block that does not continue the previous one (another sample rate, profile or
period, a time gap or overlap by its ``extra.block.start_s``, or a jump of the reference
motion at the boundary) raises :class:`BlockError` naming both files; what was done stays
committed and a corrected run resumes. A block that cannot be read or processed (corrupt
table or sidecar, forward kinematics failing) is skipped with a message, the tracker is
told the gap, and every good block is kept.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from ident.core.atomic import atomic_write_bytes, atomic_write_text
from ident.logs.runlog import RunLog, read_log
from ident.model.params import Params
from ident.track.data import (
    DEFAULT_MIN_SCREW_SPEED,
    DEFAULT_TRACK_CUTOFF_HZ,
    check_torque_gain,
    track_data_from_log,
)
from ident.track.tracker import ROW_COLUMNS, Tracker, TrackerConfig

__all__ = ["SCHEMA", "BlockError", "TrackSummary", "track_logs", "expand_inputs",
           "read_cycles", "write_plots"]

SCHEMA = "hipsim.track/1"
_TABLE_SUFFIXES = (".csv", ".parquet")


class BlockError(ValueError):
    """A block log that does not continue the previous one (the message names both)."""


class TrackSummary(dict):
    """What :func:`track_logs` did: ``blocks_done``, ``blocks_skipped`` (list of
    (path, reason)), ``rows`` (total in the table, the provisional one included),
    ``open_rows`` (0 or 1: the provisional row of the cycle still open at the end),
    ``resumed`` (bool), ``finished`` (bool: every input done), ``out`` (Path)."""


def expand_inputs(paths) -> list[Path]:
    """Log tables from files and folders, in order: a folder contributes its ``*.csv`` and
    ``*.parquet`` tables that have a sidecar, sorted by name (zero-padded block numbers
    sort in order). Raises FileNotFoundError for a missing path or an empty folder."""
    out = []
    for p in map(Path, paths):
        if p.is_dir():
            found = sorted(f for f in p.iterdir() if f.suffix in _TABLE_SUFFIXES
                           and f.with_suffix(".json").is_file())
            if not found:
                raise FileNotFoundError(f"{p}: no run logs (*.csv / *.parquet with a .json "
                                        "sidecar) in this folder")
            out += found
        elif p.exists():
            out.append(p)
        else:
            raise FileNotFoundError(f"{p}: no such log file or folder")
    return out


def _profile(log: RunLog):
    pr = log.meta["profile"]
    return pr["name"], pr["period_s"]


def _block_start(log: RunLog):
    b = log.meta.get("extra", {}).get("block")
    if isinstance(b, dict) and isinstance(b.get("start_s"), int | float):
        return float(b["start_s"])
    return None


def _check_continues(prev: dict | None, log: RunLog, path: Path, after_skip: bool):
    """Raise BlockError unless ``log`` continues the previous block ``prev``."""
    if prev is None:
        return
    name = prev["path"]
    if abs(log.sample_rate - prev["rate"]) > 1e-9 * prev["rate"]:
        raise BlockError(f"{path}: sample rate {log.sample_rate:g} Hz differs from the previous "
                         f"block {name} ({prev['rate']:g} Hz); a test's blocks share one rate")
    prof = _profile(log)
    if list(prof) != list(prev["profile"]):
        raise BlockError(f"{path}: profile {prof[0]!r} (period {prof[1]} s) differs from the "
                         f"previous block {name} ({prev['profile'][0]!r}, period "
                         f"{prev['profile'][1]} s)")
    start = _block_start(log)
    h = 1.0 / prev["rate"]
    if start is not None and prev["end_s"] is not None:
        d = start - prev["end_s"]
        if d < -0.5 * h:
            raise BlockError(f"{path}: starts at test time {start:.6g} s, before the previous "
                             f"block {name} ends ({prev['end_s']:.6g} s): blocks overlap or "
                             "are out of order")
        if d > 0.5 * h and not after_skip:
            raise BlockError(f"{path}: starts at test time {start:.6g} s but the previous "
                             f"block {name} ends at {prev['end_s']:.6g} s: a gap of "
                             f"{d:.6g} s (is a block missing?)")
    if not after_skip and start is None:
        # no test time recorded: the reference motion must continue smoothly
        q_prev = np.asarray(prev["ref_tail"])
        guess = 2 * q_prev[-1] - q_prev[-2]
        step = np.abs(q_prev[-1] - q_prev[-2]).max()
        jump = np.abs(np.asarray(log.ref_q[0]) - guess).max()
        if jump > 10 * step + 1e-6:
            raise BlockError(f"{path}: its reference motion does not continue the previous "
                             f"block {name} (jump {math.degrees(jump):.3g} deg at the boundary, "
                             f"expected below {math.degrees(10 * step + 1e-6):.3g} deg): a gap "
                             "or a different profile phase")


def _concat(tail: dict, log: RunLog) -> RunLog:
    """The overlap (raw columns) followed by ``log``, time continuous, ``log``'s meta."""
    cols = log.to_columns()
    h = 1.0 / log.sample_rate
    n_tail = len(tail["t_s"])
    out = {}
    for c, v in cols.items():
        if c == "t_s":
            out[c] = np.concatenate([v[0] + h * np.arange(-n_tail, 0), v])
        else:
            out[c] = np.concatenate([np.asarray(tail[c]), v])
    meta = dict(log.meta)
    meta["n_samples"] = len(out["t_s"])
    return RunLog.from_columns(out, meta)


def _csv_rows(rows) -> bytes:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    for r in rows:
        w.writerow([_fmt(r[c]) for c in ROW_COLUMNS])
    return buf.getvalue().encode("ascii")


def _fmt(v):
    if isinstance(v, bool):
        return int(v)
    if isinstance(v, float):
        return repr(v)
    return v


def read_cycles(path) -> dict[str, np.ndarray]:
    """The per-cycle table ``cycles.csv`` as {column: (n,) array} (float, int or bool)."""
    path = Path(path)
    with open(path, encoding="ascii", newline="") as f:
        r = list(csv.reader(f))
    if not r or r[0] != list(ROW_COLUMNS):
        raise ValueError(f"{path}: expected the header {list(ROW_COLUMNS)}")
    body = np.array(r[1:], dtype=object).reshape(-1, len(ROW_COLUMNS))
    out = {}
    for j, c in enumerate(ROW_COLUMNS):
        col = body[:, j]
        if c in ("cycle", "n_rows"):
            out[c] = col.astype(np.int64)
        elif c in ("complete", "alarm"):
            out[c] = col.astype(np.int64).astype(bool)
        else:
            out[c] = col.astype(np.float64)
    return out


def _write_parquet(table: dict, path: Path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    buf = pa.BufferOutputStream()
    pq.write_table(pa.table({c: table[c] for c in ROW_COLUMNS}), buf)
    atomic_write_bytes(path, buf.getvalue().to_pybytes(), overwrite=True)


def write_plots(table: dict, folder, params: Params | None = None) -> list[Path]:
    """PNG plots of the per-cycle table: mu_h and c_F with 2-sigma bands (per cycle and the
    filter; a row with ``complete`` 0, such as the provisional open cycle at the end, as a
    hollow circle), the screw Coulomb and viscous terms. Returns the paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    cyc = table["cycle"]
    paths = []
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for ax, n, unit in ((axes[0], "mu_h", "1"), (axes[1], "c_F", "m")):
        v, s = table[n], table[f"{n}_std"]
        ax.fill_between(cyc, v - 2 * s, v + 2 * s, facecolor="C0", lw=0, alpha=0.25,
                        label="per cycle, 2 sigma")
        done = np.asarray(table["complete"], dtype=bool)
        ax.plot(cyc[done], v[done], ".", color="C0", ms=3, label="per cycle")
        if not done.all():  # an open cycle (the provisional last row, a cut first one)
            ax.plot(cyc[~done], v[~done], "o", ms=5, mfc="none", mec="k", mew=0.8,
                    label="incomplete cycle")
        kv, ks = table[f"kf_{n}"], table[f"kf_{n}_std"]
        ax.plot(cyc, kv, "-", color="C1", lw=1.2, label="Kalman filter")
        ax.fill_between(cyc, kv - 2 * ks, kv + 2 * ks, facecolor="C1", lw=0, alpha=0.25,
                        label="Kalman filter, 2 sigma")
        ax.set_ylabel(f"{n} [{unit}]")
        ax.grid(alpha=0.3)
    # the legend in one row above the axes, off the bands
    axes[0].legend(fontsize=8, ncol=3, loc="lower left", bbox_to_anchor=(0.0, 1.0),
                   frameon=False)
    axes[1].set_xlabel("cycle")
    axes[1].xaxis.set_major_locator(MaxNLocator(integer=True))
    fig.suptitle("hip specimen friction per cycle")
    paths.append(_save(fig, folder / "specimen_friction.png"))
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for i in range(3):
        axes[0].plot(cyc, table[f"kf_fc{i}"], label=f"screw {i + 1}")
        axes[1].plot(cyc, table[f"kf_b{i}"], label=f"screw {i + 1}")
    axes[0].set_ylabel("screw Coulomb [N m]")
    axes[1].set_ylabel("screw viscous [N m s/rad]")
    axes[1].set_xlabel("cycle")
    axes[1].xaxis.set_major_locator(MaxNLocator(integer=True))
    axes[0].legend(fontsize=8)
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].set_title("screw friction (Kalman filter)")
    paths.append(_save(fig, folder / "screw_friction.png"))
    plt.close("all")
    return paths


def _save(fig, path: Path) -> Path:
    buf = io.BytesIO()
    fig.tight_layout()
    fig.savefig(buf, format="png", dpi=110)
    return atomic_write_bytes(path, buf.getvalue(), overwrite=True)


def _assumptions(params: Params, config: TrackerConfig) -> dict:
    p = params
    return {"hip_radius_m": float(p.hip_radius), "thrust_radius_m": float(p.thrust_radius),
            "platform_mass_kg": float(p.platform_mass), "gravity_m_s2": float(p.gravity),
            "c_0": "held at the offline fit" if config.hold_c0 else "tracked",
            "mu_h": "(c_F - c_0 / (m_m g)) / r_h"}


def track_logs(paths, out, params: Params, *, config: TrackerConfig | None = None,
               force: bool = False, cutoff_hz: float = DEFAULT_TRACK_CUTOFF_HZ,
               min_screw_speed: float = DEFAULT_MIN_SCREW_SPEED,
               progress: Callable[[int, int, str], None] | None = None,
               warn: Callable[[str], None] | None = None, plots: bool = True,
               stop_after: int | None = None, torque_gain=None,
               torque_gain_source: str | None = None, prefetch: bool = True) -> TrackSummary:
    """Track the friction through a sequence of block logs; resume an interrupted run.

    Args:
        paths: log tables and/or folders (:func:`expand_inputs`), in test order.
        out: output folder (created). If it holds a run of the same logs it is resumed;
            ``force`` starts it over.
        params: the offline fit (inertias, the held terms, initial values, assumptions).
        config: tracker settings (default :class:`TrackerConfig` with the logs' rate).
        force: discard an existing run in ``out`` (only a ``hipsim.track/1`` folder).
        cutoff_hz, min_screw_speed: the measurement's smoothing bandwidth [Hz] and gate
            [rad/s] (:func:`ident.track.data.track_data_from_log`).
        progress: ``progress(done, total, name)`` after each block.
        warn: receives one message per skipped block (default: ignored; they are also in
            the summary and in ``state.json``).
        plots: write ``plots/*.png`` at the end.
        stop_after: process at most this many new blocks, then stop as if interrupted
            (tests of the resume).
        torque_gain: (3,) [1] the torque measurement's gain per motor; every block's
            torques are divided by it (:func:`ident.track.data.track_data_from_log`).
            None: 1. Part of the run's settings: a resume with other gains is refused.
        torque_gain_source: where the gains come from, recorded in ``track.json``.
        prefetch: prepare the next block in a worker thread while the tracker filters this
            one (the same rows either way; False: one block after another, the baseline of
            ``benchmarks/bench_track.py``).

    Returns:
        :class:`TrackSummary`.

    Raises:
        BlockError: a block does not continue the previous one.
        FileExistsError: ``out`` exists and is not a track run, or holds a run of other
            settings or logs and ``force`` is not given.
        FileNotFoundError: a missing input.
    """
    files = expand_inputs(paths)
    out = Path(out)
    marker_path, state_path, csv_path = out / "track.json", out / "state.json", out / "cycles.csv"
    trim = 4.0 / cutoff_hz
    settings = {"cutoff_hz": float(cutoff_hz), "min_screw_speed": float(min_screw_speed)}
    if torque_gain is not None:
        settings["torque_gain"] = check_torque_gain(torque_gain).tolist()
    state = None
    if out.exists():
        if not out.is_dir():
            raise FileExistsError(f"{out} exists and is not a folder")
        marker = None
        if marker_path.is_file():
            try:
                marker = json.loads(marker_path.read_text(encoding="utf-8"))
            except ValueError:
                marker = None
        if any(out.iterdir()) and (not isinstance(marker, dict)
                                   or marker.get("schema") != SCHEMA):
            raise FileExistsError(f"{out} exists and is not a hipsim track run (no track.json "
                                  f"with schema {SCHEMA!r}); refusing to write into it")
        if force:
            for f in (state_path, csv_path, out / "cycles.parquet", marker_path):
                if f.exists():
                    f.unlink()
        elif state_path.is_file():
            state = json.loads(state_path.read_text(encoding="utf-8"))
            if state.get("settings") != settings:
                raise FileExistsError(f"{out}: holds a run with other settings "
                                      f"({state.get('settings')}); pass --force to start over")
    out.mkdir(parents=True, exist_ok=True)
    first_rate = None
    if state is None:
        if config is None:
            log0 = read_log(files[0])
            first_rate = log0.sample_rate
            period = log0.meta["profile"]["period_s"]
            spc = round(period * first_rate) if period else 1000
            config = TrackerConfig(samples_per_cycle=int(spc), sample_rate_hz=first_rate)
        tracker = Tracker(params, config)
        state = {"schema": SCHEMA, "settings": settings, "blocks": [], "csv_bytes": None,
                 "prev": None, "tail": None, "skipped_since_good": False, "tracker": None}
        atomic_write_text(marker_path, json.dumps({
            "schema": SCHEMA, "tracker": config.to_dict(), "settings": settings,
            "torque_gain_source": (None if torque_gain is None else torque_gain_source),
            "assumptions": _assumptions(params, config)}, indent=2) + "\n", overwrite=True)
        header = (",".join(ROW_COLUMNS) + "\n").encode("ascii")
        atomic_write_bytes(csv_path, header, overwrite=True)
        state["csv_bytes"] = len(header)
        resumed = False
    else:
        config = TrackerConfig.from_dict(state["tracker"]["config"])
        tracker = Tracker(params, config, state["tracker"])
        resumed = True
        with open(csv_path, "r+b") as f:  # cut back to what the state committed
            f.truncate(int(state["csv_bytes"]))
    done = state["blocks"]
    for i, b in enumerate(done):
        if i >= len(files) or str(files[i]) != b["path"]:
            raise FileExistsError(
                f"{out}: the run there processed {b['path']} as block {i}, but the inputs "
                f"now have {files[i] if i < len(files) else 'no block'} there; pass the same "
                "logs (more may follow) or --force to start over")
    skipped = [(b["path"], b["reason"]) for b in done if b["status"] == "skipped"]
    n_new = 0
    # Block i + 1 is read and turned into tracked measurements in a worker thread while the
    # tracker filters block i (the two use both cores; JAX and the readers release the GIL).
    # Its preparation assumes block i succeeds: the overlap and the block index come from
    # block i's log (_view_after); when block i is skipped instead, the prepared result no
    # longer matches the state and block i + 1 is prepared again. At most one block ahead,
    # so memory stays that of two blocks.
    prep = _Prep(trim, cutoff_hz, min_screw_speed, settings.get("torque_gain"), tracker.params)
    with ThreadPoolExecutor(max_workers=1) as pool:
        ahead = None  # (block index, the state view it assumed, future)
        for i in range(len(done), len(files)):
            if stop_after is not None and n_new >= stop_after:
                break
            path = files[i]
            view = _view(state)
            if ahead is not None and ahead[0] == i and ahead[1] == view:
                res = ahead[2].result()
            else:
                if ahead is not None:
                    ahead[2].result()
                res = prep(path, view)
            ahead = None
            log, reason = res["log"], res["reason"]
            if log is not None:
                _check_continues(state["prev"], log, path, state["skipped_since_good"])
            # the state after this block: the next block's preparation starts from it
            after = None if reason is not None else _view_after(log, path, res["k_block"], trim)
            if prefetch and after is not None and i + 1 < len(files) and (
                    stop_after is None or n_new + 1 < stop_after):
                ahead = (i + 1, after, pool.submit(prep, files[i + 1], after))
            rows = []
            if after is not None:
                data = res["data"]
                if tracker.k_next is not None and int(data.k[0]) != tracker.k_next:
                    rows += tracker.gap(int(data.k[0]))
                rows += tracker.process(data)
                state.update(after)
            else:
                state["gap_samples"] = int(state.get("gap_samples", 0)) + _samples_of(path,
                                                                                      state)
                skipped.append((str(path), reason))
                if warn is not None:
                    warn(f"{path}: skipped ({reason})")
                state["skipped_since_good"] = True
                state["tail"] = None
            if rows:
                data_bytes = _csv_rows(rows)
                with open(csv_path, "ab") as f:
                    f.write(data_bytes)
                    f.flush()
                    os.fsync(f.fileno())
                state["csv_bytes"] = int(state["csv_bytes"]) + len(data_bytes)
            done.append({"path": str(path), "status": "skipped" if reason else "ok",
                         "reason": reason, "rows": len(rows),
                         "hash": None if reason else log.content_hash()})
            state["tracker"] = tracker.state_dict()
            atomic_write_text(state_path, json.dumps(state) + "\n", overwrite=True)
            n_new += 1
            if progress is not None:
                progress(i + 1, len(files), path.name)
    if state["tracker"] is None:
        state["tracker"] = tracker.state_dict()
        atomic_write_text(state_path, json.dumps(state) + "\n", overwrite=True)
    finished = len(done) == len(files)
    open_rows = tracker.finish() if finished else []
    if open_rows:  # provisional: after the committed size, cut off by any resume
        with open(csv_path, "r+b") as f:
            f.truncate(int(state["csv_bytes"]))
            f.seek(0, os.SEEK_END)
            f.write(_csv_rows(open_rows))
            f.flush()
            os.fsync(f.fileno())
    table = read_cycles(csv_path)
    n_rows = len(table["cycle"])
    if finished and n_rows:
        _write_parquet(table, out / "cycles.parquet")
        if plots:
            write_plots(table, out / "plots", params)
    return TrackSummary(blocks_done=len(done), blocks_skipped=skipped, rows=n_rows,
                        open_rows=len(open_rows), resumed=resumed, finished=finished, out=out)


_VIEW_KEYS = ("prev", "tail", "skipped_since_good", "gap_samples")


def _view(state: dict) -> dict:
    """The part of the run's state a block's preparation depends on."""
    return {k: state.get(k) for k in _VIEW_KEYS}


def _view_after(log: RunLog, path: Path, k_block: int, trim: float) -> dict:
    """The view after ``log`` (block ``path`` starting at test sample ``k_block``) was
    processed: its last 2 x ``trim`` [s] raw samples as the next block's overlap, its rate, profile
    and end (the next block's continuity check), nothing skipped since."""
    fs = log.sample_rate
    n_keep = min(2 * int(math.ceil(trim * fs - 1e-9)), log.n_samples)
    cols = log.to_columns()
    start = _block_start(log)
    return {"tail": {c: np.asarray(v[-n_keep:]).tolist() for c, v in cols.items()},
            "prev": {"path": str(path), "rate": fs, "profile": list(_profile(log)),
                     "end_s": None if start is None else start + log.n_samples / fs,
                     "k_end": k_block + log.n_samples, "n": log.n_samples,
                     "ref_tail": np.asarray(log.ref_q[-2:]).tolist()},
            "skipped_since_good": False, "gap_samples": 0}


class _Prep:
    """Read one block and turn it (after the overlap) into tracked measurements:
    ``prep(path, view)`` -> {"log", "data", "k_block", "reason"} (``reason`` None, or why the
    block is skipped; ``log`` None when it cannot be read). Pure in the view: it runs in the
    worker thread one block ahead."""

    def __init__(self, trim, cutoff_hz, min_screw_speed, torque_gain, params):
        self.trim, self.cutoff_hz, self.min_speed = trim, cutoff_hz, min_screw_speed
        self.torque_gain, self.params = torque_gain, params

    def __call__(self, path: Path, view: dict) -> dict:
        try:
            log = read_log(path)
        except (ValueError, OSError) as err:
            return {"log": None, "data": None, "k_block": None, "reason": f"unreadable: {err}"}
        fs = log.sample_rate
        start = _block_start(log)
        prev = view["prev"]
        if start is not None:
            k_block = int(round(start * fs))
        elif prev is not None:  # no test time: the skipped blocks' sizes are the gap
            k_block = int(prev["k_end"]) + int(view.get("gap_samples") or 0)
        else:
            k_block = 0
        tail = view["tail"]
        if tail is not None and not view["skipped_since_good"]:
            joined, k0 = _concat(tail, log), k_block - len(tail["t_s"])
        else:
            joined, k0 = log, k_block
        try:
            data = track_data_from_log(joined, self.params, k0=k0, trim_s=self.trim,
                                       cutoff_hz=self.cutoff_hz,
                                       min_screw_speed=self.min_speed,
                                       torque_gain=self.torque_gain)
        except ValueError as err:  # FKError and bad-signal errors are ValueErrors
            return {"log": log, "data": None, "k_block": k_block,
                    "reason": f"cannot be processed: {err}"}
        return {"log": log, "data": data, "k_block": k_block, "reason": None}


def _samples_of(path: Path, state: dict) -> int:
    """Samples of a skipped block: its sidecar's n_samples if readable, else the previous
    good block's (what a rig writing equal blocks would have recorded)."""
    try:
        n = json.loads(Path(path).with_suffix(".json").read_text(encoding="utf-8"))["n_samples"]
        if isinstance(n, int) and n > 0:
            return n
    except (OSError, ValueError, KeyError, TypeError):
        pass
    prev = state.get("prev")
    return int(prev["n"]) if prev else 0
