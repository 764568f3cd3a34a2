"""The files of a controller comparison: table (CSV), full record (JSON) and two figures.

:func:`write_comparison` writes :data:`FILES` for a :class:`ctrl.compare.ComparisonResult`,
each through a temporary file renamed into place; ``hipsim compare`` and the pipeline call it.
"""

from __future__ import annotations

import csv
import json
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from ctrl.compare.comparison import ComparisonResult
from ctrl.compare.summary import AXES, comparison_table, headline
from ctrl.compare.variants import PLATFORM

__all__ = ["FILES", "SCHEMA", "write_comparison"]

FILES = ("comparison.csv", "comparison.json", "tracking_error.png", "torque.png")
SCHEMA = "hipsim.compare/1"


def _num(x):
    x = float(x)
    return None if math.isnan(x) else x


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, list | tuple):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, bool | np.bool_):
        return bool(x)
    if isinstance(x, int | np.integer):
        return int(x)
    if isinstance(x, float | np.floating):
        return _num(x)
    return x


def _last_cycle(result, s):
    t = np.asarray(s.t)
    keep = t >= result.t_end - result.period - 0.5 / result.config["control_rate_hz"]
    return t[keep] - t[keep][0], keep


def _plots(result, err_path, tau_path):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    nv = len(result.variants)
    fig = Figure(figsize=(8.0, 1.9 * nv + 0.6), constrained_layout=True)
    FigureCanvasAgg(fig)
    axs = fig.subplots(nv, 1, sharex=True, squeeze=False)[:, 0]
    for ax, v in zip(axs, result.variants, strict=True):
        s = result.sims[v]
        x, keep = _last_cycle(result, s)
        e = np.rad2deg(np.asarray(s.ref.q - s.q))[keep]
        for i, name in enumerate(AXES):
            ax.plot(x, e[:, i], lw=0.8, label=name)
        ax.set_title(f"{v}: RMS |e| {result.metrics[v].rms_norm_deg[PLATFORM]:.3g} deg",
                     fontsize=9)
        ax.set_ylabel("error [deg]")
    axs[0].legend(fontsize=8, ncol=3)
    axs[-1].set_xlabel("time in the last cycle [s]")
    fig.savefig(err_path, dpi=110, format="png")
    fig = Figure(figsize=(8.0, 7.0), constrained_layout=True)
    FigureCanvasAgg(fig)
    axs = fig.subplots(3, 1, sharex=True)
    # a variant whose RMS torque is over twice the median (the workspace PD's AHRS noise)
    # is drawn faint behind the others, and the axes are scaled to the others
    level = {v: float(np.mean(result.metrics[v].tau_rms)) for v in result.variants}
    loud = {v for v in level if level[v] > 2 * np.median(list(level.values()))}
    top = np.zeros(3)
    for v in result.variants:
        s = result.sims[v]
        x, keep = _last_cycle(result, s)
        tau = np.asarray(s.tau)[keep]
        if v not in loud:
            top = np.maximum(top, np.abs(tau).max(axis=0))
        for i in range(3):
            axs[i].plot(x, tau[:, i], lw=0.7, label=v + (" (beyond the axes)" if v in loud
                                                          else ""),
                        alpha=0.3 if v in loud else 1.0, zorder=0 if v in loud else 2)
    for i in range(3):
        axs[i].set_ylabel(f"screw {i + 1} torque [N m]")
        if loud and top[i] > 0:
            axs[i].set_ylim(-1.15 * top[i], 1.15 * top[i])
    axs[0].set_title(f"applied motor torque (limit +-{float(np.max(result.torque_limit)):g} "
                     "N m)", fontsize=9)
    axs[0].legend(fontsize=7, ncol=2)
    axs[-1].set_xlabel("time in the last cycle [s]")
    fig.savefig(tau_path, dpi=110, format="png")


def write_comparison(result: ComparisonResult, out_dir, overwrite: bool = False) -> list:
    """Write :data:`FILES` into ``out_dir`` (created if missing; its parent must exist).

    Each file is written to a temporary file in ``out_dir`` and moved into place with
    ``os.replace``. Nothing is written if any of them exists and ``overwrite`` is False.

    Returns:
        The written paths.

    Raises:
        FileExistsError: an output exists and ``overwrite`` is False, or ``out_dir`` is a file.
        FileNotFoundError: the parent of ``out_dir`` does not exist.
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise FileExistsError(f"{out} exists and is not a directory")
    if not out.parent.is_dir():
        raise FileNotFoundError(f"{out.parent}: the parent folder of the output does not exist")
    paths = [out / f for f in FILES]
    there = [str(p) for p in paths if p.exists()]
    if there and not overwrite:
        raise FileExistsError(f"{', '.join(there)} already exist(s); pass --force "
                              "(overwrite=True) to replace")
    out.mkdir(exist_ok=True)
    rows = comparison_table(result)
    u = result.uncertainty
    doc = {"schema": SCHEMA, "config": result.config, "headline": headline(result),
           "rows": rows, "mismatch": result.mismatch, "timing": result.timing,
           "uncertainty": None if u is None else {
               "n_samples": int(u.failed.size), "n_failed": int(u.failed.sum()),
               "summary_rms_norm_deg": u.summary,
               "rms_norm_deg": u.metrics.rms_norm_deg[:, PLATFORM],
               "rms_deg": u.metrics.rms_deg[:, PLATFORM], "failed": u.failed}}
    tmps = {}
    try:
        for p in paths:
            fd, tmp = tempfile.mkstemp(dir=out, prefix=f".{p.name}.", suffix=".tmp")
            os.close(fd)
            tmps[p] = tmp
        with open(tmps[paths[0]], "w", encoding="utf-8", newline="") as f:
            w = csv.DictWriter(f, fieldnames=list(rows[0]))
            w.writeheader()
            w.writerows([{k: ("" if v is None else v) for k, v in r.items()} for r in rows])
        with open(tmps[paths[1]], "w", encoding="utf-8", newline="") as f:
            f.write(json.dumps(_jsonable(doc), indent=2, allow_nan=False) + "\n")
        _plots(result, tmps[paths[2]], tmps[paths[3]])
        for p, tmp in tmps.items():
            os.chmod(tmp, 0o644)
            os.replace(tmp, p)
    finally:
        for tmp in tmps.values():
            if os.path.exists(tmp):
                os.remove(tmp)
    return paths
