"""The files of a controller comparison: table (CSV), full record (JSON), report and figures.

:func:`write_comparison` writes :data:`FILES` for a :class:`ctrl.compare.ComparisonResult`,
each through a temporary file renamed into place; ``hipsim compare`` and the pipeline call it.
``report.md`` opens with the headline in the variants' own names, then Markdown tables of
the tracking error and the motor torque; ``tracking_error.png`` puts every variant on one
log-scale RMS bar chart (with the uncertainty band of the parameter draws) above the time
traces of the error norm; ``torque.png`` draws a variant whose torque is far above the
others' (the workspace PD's AHRS-noise chatter) in a panel of its own.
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
from ctrl.compare.summary import comparison_table, headline
from ctrl.compare.variants import IDENTIFIED, PLATFORM

__all__ = ["FILES", "SCHEMA", "write_comparison", "comparison_tables"]

FILES = ("comparison.csv", "comparison.json", "tracking_error.png", "torque.png", "report.md")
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


def _loud(result) -> set:
    """Variants whose mean RMS torque is over twice the median (drawn in their own panel)."""
    level = {v: float(np.mean(result.metrics[v].tau_rms)) for v in result.variants}
    med = float(np.median(list(level.values())))
    return {v for v in level if level[v] > 2 * med}


def _plots(result, err_path, tau_path):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    variants = list(result.variants)
    colors = {v: f"C{k % 10}" for k, v in enumerate(variants)}
    rms = {v: float(result.metrics[v].rms_norm_deg[PLATFORM]) for v in variants}
    u = result.uncertainty
    # --- tracking error: RMS bars (log scale) with the draws' band, then the traces
    fig = Figure(figsize=(9.0, 8.0), constrained_layout=True)
    FigureCanvasAgg(fig)
    ax_bar, ax_t = fig.subplots(2, 1, gridspec_kw={"height_ratios": [1.0, 1.3]})
    y = np.arange(len(variants))[::-1]
    ax_bar.barh(y, [rms[v] for v in variants], color=[colors[v] for v in variants],
                height=0.6)
    band_hi = {}
    if u is not None and u.summary and IDENTIFIED in variants:
        band_hi[IDENTIFIED] = float(u.summary["p97.5"])
    for yy, v in zip(y, variants, strict=True):  # the value right of the bar (and band)
        ax_bar.text(max(rms[v], band_hi.get(v, 0.0)) * 1.12, yy, f"{rms[v]:.3g} deg",
                    va="center", fontsize=8)
    if u is not None and u.summary and IDENTIFIED in variants:
        lo, hi = u.summary["p2.5"], u.summary["p97.5"]
        yb = y[variants.index(IDENTIFIED)]
        ax_bar.fill_betweenx([yb - 0.42, yb + 0.42], lo, hi, color="k", alpha=0.18, lw=0,
                             label=f"{IDENTIFIED}: 95 % range over {int((~u.failed).sum())} "
                                   "parameter draws")
        ax_bar.plot([lo, hi], [yb, yb], color="k", lw=1.2)
        ax_bar.legend(fontsize=8, loc="lower right", framealpha=0.9)
    ax_bar.set_yticks(y, variants, fontsize=8)
    ax_bar.set_xscale("log")
    top = max(rms.values())
    ax_bar.set_xlim(min(rms.values()) / 3, top * 6)  # room for the value labels
    ax_bar.set_xlabel(f"RMS attitude error norm over FE, AA, IER [deg], platform "
                      f"m{PLATFORM + 1} (log scale)")
    ax_bar.set_title("tracking error of every variant (same rig, reference, noise and seed)",
                     fontsize=10)
    ax_bar.grid(True, axis="x", which="both", alpha=0.3)
    for v in variants:
        s = result.sims[v]
        x, keep = _last_cycle(result, s)
        e = np.rad2deg(np.asarray(s.ref.q - s.q))[keep]
        ax_t.plot(x, np.maximum(np.linalg.norm(e, axis=1), 1e-7), lw=0.7, color=colors[v],
                  label=v)
    ax_t.set_yscale("log")
    ax_t.set_ylabel("|e| [deg] (log scale)")
    ax_t.set_xlabel("time in the last cycle [s]")
    ax_t.grid(True, which="both", alpha=0.3)
    ax_t.legend(fontsize=7, ncol=3, loc="upper center", bbox_to_anchor=(0.5, -0.16),
                frameon=False)
    fig.savefig(err_path, dpi=110, format="png")

    # --- torque: the calm variants on shared axes, a chattering one in its own column
    loud = [v for v in variants if v in _loud(result)]
    calm = [v for v in variants if v not in loud]
    ncol = 2 if loud else 1
    fig = Figure(figsize=(8.0 + 4.5 * (ncol - 1), 7.5), constrained_layout=True)
    FigureCanvasAgg(fig)
    axs = fig.subplots(3, ncol, sharex=True, squeeze=False)
    for col, group in enumerate([calm] + ([loud] if loud else [])):
        for v in group:
            s = result.sims[v]
            x, keep = _last_cycle(result, s)
            tau = np.asarray(s.tau)[keep]
            for i in range(3):
                axs[i, col].plot(x, tau[:, i], lw=0.8, color=colors[v], label=v)
        for i in range(3):
            axs[i, col].set_ylabel(f"screw {i + 1} torque [N m]")
            axs[i, col].grid(True, alpha=0.3)
        axs[2, col].set_xlabel("time in the last cycle [s]")
        axs[2, col].legend(fontsize=7, ncol=2 if col == 0 else 1, loc="upper center",
                           bbox_to_anchor=(0.5, -0.28), frameon=False)
    lim = float(np.max(result.torque_limit))
    axs[0, 0].set_title(f"applied motor torque (limit \u00b1{lim:g} N m)", fontsize=9)
    if loud:
        axs[0, 1].set_title("own scale: RMS torque over twice the median\n"
                            "(AHRS-noise chatter)", fontsize=9)
    fig.savefig(tau_path, dpi=110, format="png")


def _md_report(result, rows) -> str:
    """report.md: the headline, then the tables (platform m2), figures and uncertainty."""
    head = headline(result)
    lines = ["# hipsim compare", "", "## Headline", ""]
    lines += [f"- {s}" for s in head["sentences"]] + [""]
    cfg = result.config
    src = cfg.get("identified_source")
    lines += [f"Every variant ran on the same simulated rig, reference, sensor noise and seed; "
              f"errors over {result.t_start:g}-{result.t_end:g} s"
              + (f"; identified parameters from `{src}`" if src else "") + ".", ""]
    lines += comparison_tables(result)
    lines += ["", "Figures: `tracking_error.png` (log-scale RMS bars with the draws' 95 % range, "
              "and the error norm over the last cycle), `torque.png` (applied motor torques; a "
              "chattering variant on its own scale). Every row: `comparison.csv`, "
              "`comparison.json`.", ""]
    return "\n".join(lines)


def comparison_tables(result) -> list[str]:
    """Markdown tables (platform m2): tracking error, motor torque, uncertainty of the draws."""
    j = PLATFORM
    lines = [f"## Tracking error [deg], platform m{j + 1}", "",
              "| variant | RMS FE | RMS AA | RMS IER | RMS norm | max FE | max AA | max IER | "
              "at reversals FE | AA | IER |", "|---|" + "---|" * 10]
    for v in result.variants:
        m = result.metrics[v]
        vals = [*m.rms_deg[j], m.rms_norm_deg[j], *m.max_deg[j], *m.reversal_deg[j]]
        lines.append(f"| {v} | " + " | ".join(_cell(x) for x in vals) + " |")
    lines += ["", "## Motor torque [N m] and time at the limit [s]", "",
              "| variant | RMS 1 | RMS 2 | RMS 3 | max 1 | max 2 | max 3 | at limit 1 | 2 | 3 |",
              "|---|" + "---|" * 9]
    for v in result.variants:
        m = result.metrics[v]
        vals = [*m.tau_rms, *m.tau_max, *m.saturation_s]
        lines.append(f"| {v} | " + " | ".join(_cell(x) for x in vals) + " |")
    u = result.uncertainty
    if u is not None and u.summary:
        s = u.summary
        lines += ["", "## Uncertainty", "",
                  f"{IDENTIFIED} re-run with {int(u.failed.size)} parameter draws from the "
                  "identification's covariance (same rig, reference and seed):", "",
                  "| draws | failed | mean RMS norm [deg] | std | 2.5 % | 97.5 % |",
                  "|---|---|---|---|---|---|",
                  f"| {int(u.failed.size)} | {int(u.failed.sum())} | {s['mean']:.4g} | "
                  f"{s['std']:.3g} | {s['p2.5']:.4g} | {s['p97.5']:.4g} |"]
    return lines


def _cell(x) -> str:
    x = float(x)
    return "n/a" if math.isnan(x) else f"{x:.4g}"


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
        with open(tmps[paths[4]], "w", encoding="utf-8") as f:
            f.write(_md_report(result, rows))
        for p, tmp in tmps.items():
            os.chmod(tmp, 0o644)
            os.replace(tmp, p)
    finally:
        for tmp in tmps.values():
            if os.path.exists(tmp):
                os.remove(tmp)
    return paths
