"""The sweep's summary: ``summary.md`` (tables per configuration) and plots across the axes.

A configuration is one combination of the axes other than the seed. Per configuration and
fitted quantity: the bias (mean error in % of the truth over the seeds), the spread (std of
the error), the coverage of the 95 % intervals, the spread over the Cramer-Rao bound where the
rows carry it, and the tracking metrics where the compare stage ran. Each axis with more than
one value gets a figure ``plots/vs_<axis>.png``: those statistics against the axis, averaged
over the other axes (bias and coverage against noise level, tracking-error ratio against
cycles, ...).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from experiments.sweep.spec import AXES, SweepSpec
from ident.core.atomic import atomic_write_bytes, atomic_write_text

__all__ = ["write_report", "configuration_stats"]


def _cols(table) -> dict:
    return {c: table.column(c).to_pylist() for c in table.column_names}


def _params(cols) -> list[str]:
    return [c[len("err_pct__"):] for c in cols if c.startswith("err_pct__")]


def _f(v) -> float:
    return math.nan if v is None else float(v)


def configuration_stats(table, by: list[str]) -> list[dict]:
    """Per combination of the axes ``by`` (over the finished "ok" rows): counts and stats.

    Returns:
        One dict per combination: the axis values, ``n_ok``, ``n_error``, and per fitted
        quantity q: ``bias_pct:q``, ``spread_pct:q``, ``coverage:q``, ``spread_over_crb:q``
        (when ``crb__q`` exists); and ``rms_ratio``, ``rms_m2_deg`` and the draw band
        ``draw_rms_ratio_p2_5``, ``draw_rms_ratio_p97_5`` (means over the seeds, when
        present).
    """
    cols = _cols(table)
    n = table.num_rows
    if n == 0:
        return []
    keys = [tuple(cols[a][i] for a in by) for i in range(n)]
    params = _params(cols)
    out = []
    for combo in sorted(set(keys), key=lambda k: tuple(str(x) for x in k)):
        idx = [i for i in range(n) if keys[i] == combo]
        ok = [i for i in idx if cols["status"][i] == "ok"]
        rec = dict(zip(by, combo, strict=True))
        rec.update(n_ok=len(ok), n_error=len(idx) - len(ok))
        for q in params:
            e = np.array([_f(cols[f"err_pct__{q}"][i]) for i in ok])
            e = e[np.isfinite(e)]
            rec[f"bias_pct:{q}"] = float(e.mean()) if e.size else math.nan
            rec[f"spread_pct:{q}"] = float(e.std(ddof=1)) if e.size > 1 else math.nan
            if f"in95__{q}" in cols:
                c = [cols[f"in95__{q}"][i] for i in ok if cols[f"in95__{q}"][i] is not None]
                rec[f"coverage:{q}"] = float(np.mean(c)) if c else math.nan
            if f"crb__{q}" in cols and len(ok) > 1:
                est = np.array([_f(cols[f"est__{q}"][i]) for i in ok])
                crb = np.array([_f(cols[f"crb__{q}"][i]) for i in ok])
                rec[f"spread_over_crb:{q}"] = float(est.std(ddof=1) / crb.mean())
        for m in ("rms_ratio", "rms_m2_deg", "heldout_nrms", "draw_rms_ratio_p2_5",
                  "draw_rms_ratio_p97_5"):
            if m in cols:
                v = np.array([_f(cols[m][i]) for i in ok])
                v = v[np.isfinite(v)]
                rec[m] = float(v.mean()) if v.size else math.nan
        out.append(rec)
    return out


def _varying(table) -> list[str]:
    cols = _cols(table)
    return [a for a in AXES if a != "seed" and a in cols and len(set(cols[a])) > 1]


def _v(x) -> str:
    return f"{x:.4g}" if isinstance(x, float) else str(x)


def _md_table(stats, by, metric, params, fmt) -> list[str]:
    head = [*by, *params] if by else ["all", *params]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in stats:
        cells = [_v(r[a]) for a in by] if by else ["all"]
        cells += [fmt(r.get(f"{metric}:{q}", math.nan)) for q in params]
        lines.append("| " + " | ".join(cells) + " |")
    return lines


def write_report(spec: SweepSpec, table, out: Path, *, wall_s: float, run_s: float,
                 executor: str, n_points: int | None = None) -> Path:
    """Write ``summary.md`` and ``plots/vs_<axis>.png`` into ``out``; returns summary.md.

    ``n_points``: the spec's number of points; when the table holds fewer (a ``--max-points``
    slice, or an interrupted sweep), the summary says it is partial.
    """
    cols = _cols(table)
    n = table.num_rows
    status = cols.get("status", [])
    n_ok = sum(s == "ok" for s in status)
    by = _varying(table)
    stats = configuration_stats(table, by)
    params = _params(cols)
    t_point = [v for v in cols.get("time_point_s", []) if v is not None]
    lines = [f"# Sweep {spec.name!r}", ""]
    if spec.description:
        lines += [spec.description, ""]
    lines += [f"- spec hash `{spec.hash}`; stages {' -> '.join(spec.stages)}; source "
              f"{spec.generate['source']!r}",
              f"- {n} points, {n_ok} ok, {n - n_ok} with errors; executor {executor}",
              *([f"- **partial**: {n} of the spec's {n_points} points; every statistic below "
                 f"is over these {n} only (run the same command again to run the other "
                 f"{n_points - n})"] if n_points is not None and n < n_points else []),
              f"- wall time of this run {wall_s:.1f} s (tasks {run_s:.1f} s)"
              + (f"; per point: median {np.median(t_point):.3g} s, total "
                 f"{np.sum(t_point):.1f} s of compute" if t_point else ""),
              f"- axes varying: {', '.join(by) if by else 'none besides the seed'}", ""]
    pct = (lambda v: f"{v:+.3f}") if params else None
    if params:
        lines += ["## Bias [% of the truth] (mean error over the seeds)", ""]
        lines += _md_table(stats, by, "bias_pct", params, pct) + [""]
        lines += ["## Spread [% of the truth] (std of the error over the seeds)", ""]
        lines += _md_table(stats, by, "spread_pct", params, lambda v: f"{v:.3f}") + [""]
        if any(c.startswith("in95__") for c in cols):
            lines += ["## Coverage of the 95 % intervals", ""]
            lines += _md_table(stats, by, "coverage", params, lambda v: f"{v:.2f}") + [""]
        if any(c.startswith("crb__") for c in cols):
            lines += ["## Spread / Cramer-Rao bound", ""]
            lines += _md_table(stats, by, "spread_over_crb", params,
                               lambda v: f"{v:.3f}") + [""]
    if "rms_ratio" in cols:
        band = "draw_rms_ratio_p2_5" in cols
        head = [*by, "RMS error [deg]", "ratio to reference"] + (
            ["(b) over parameter draws: ratio 2.5-97.5 %"] if band else []) + ["n"]
        lines += ["## Tracking (platform m2, mean over the seeds)", "",
                  "| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
        for r in stats:
            extra = [f"{r.get('draw_rms_ratio_p2_5', math.nan):.3f}-"
                     f"{r.get('draw_rms_ratio_p97_5', math.nan):.3f}"] if band else []
            lines.append("| " + " | ".join([*(_v(r[a]) for a in by),
                                            f"{r.get('rms_m2_deg', math.nan):.4g}",
                                            f"{r.get('rms_ratio', math.nan):.3f}", *extra,
                                            str(r["n_ok"])]) + " |")
        lines.append("")
    errors = [(cols["point"][i], cols["error"][i]) for i in range(n) if status[i] != "ok"]
    if errors:
        lines += ["## Errors", ""] + [f"- point {p}: {e}" for p, e in errors[:20]]
        if len(errors) > 20:
            lines.append(f"- ... and {len(errors) - 20} more (column `error`)")
        lines.append("")
    plots = _plots(table, by, out / "plots")
    if plots:
        lines += ["## Plots", ""] + [f"![{p.stem}](plots/{p.name})" for p in plots] + [""]
    path = out / "summary.md"
    atomic_write_text(path, "\n".join(lines), overwrite=True)
    return path


def _plots(table, by, folder: Path) -> list[Path]:
    if not by or table.num_rows == 0:
        return []
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    cols = _cols(table)
    params = _params(cols)
    folder.mkdir(exist_ok=True)
    paths = []
    for axis in by:
        stats = configuration_stats(table, [axis])
        xs = [r[axis] for r in stats]
        numeric = all(isinstance(x, int | float) for x in xs)
        pos = np.asarray(xs, float) if numeric else np.arange(len(xs))
        panels = []
        if params:
            panels += [("bias_pct", "bias [% of truth]"), ("spread_pct", "spread [% of truth]")]
            if any(c.startswith("in95__") for c in cols):
                panels.append(("coverage", "coverage of the 95 % intervals"))
            if any(c.startswith("crb__") for c in cols):
                panels.append(("spread_over_crb", "spread / CRB"))
        if "rms_ratio" in cols:
            panels.append(("rms_ratio", "RMS error / reference"))
        if not panels:
            continue
        fig, axs = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 3.4),
                                squeeze=False)
        for ax, (metric, label) in zip(axs[0], panels, strict=True):
            if metric == "rms_ratio":
                ax.plot(pos, [r.get(metric, math.nan) for r in stats], "o-")
            else:
                for q in params:
                    ax.plot(pos, [r.get(f"{metric}:{q}", math.nan) for r in stats], "o-",
                            lw=1, ms=3, label=q)
            if metric == "coverage":
                ax.axhline(0.95, color="k", lw=0.8, ls="--")
            if metric == "spread_pct":
                ax.set_yscale("log")
            if metric == "spread_over_crb":
                ax.axhline(1.0, color="k", lw=0.8, ls="--")
            if numeric and axis in ("torque_noise", "torque_gain_error") and min(pos) > 0:
                ax.set_xscale("log")
            if not numeric:
                ax.set_xticks(pos, [str(x) for x in xs], rotation=20)
            ax.set_xlabel({"torque_noise": "torque noise [N m]",
                           "torque_gain_error": "torque gain error [1]"}.get(axis, axis))
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
        if params and len(params) <= 16:
            axs[0][0].legend(fontsize=6, ncol=2)
        n_ok = sum(r["n_ok"] for r in stats)
        fig.suptitle(f"{n_ok} points, mean over the other axes", fontsize=9)
        fig.tight_layout()
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=110)
        plt.close(fig)
        path = folder / f"vs_{axis}.png"
        atomic_write_bytes(path, buf.getvalue(), overwrite=True)
        paths.append(path)
    return paths
