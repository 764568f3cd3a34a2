"""Study: Butterworth vs Kalman/RTS (vs Savitzky-Golay) derivatives of encoder screw angles.

Synthetic truth: a profile gives exact q, qd, qdd; theta = 2 pi L_1(q) / p with its exact
derivatives (``ident.workflow.signal.profile_screw_angles``). The measurement is
quantise(theta + sigma * white noise) at ``--counts`` counts/rev, at several noise levels
sigma (in counts). Each method smooths the measured theta at the same bandwidth (gain 0.5
at each of ``--cutoffs``); gait angles come from FK and gait rates from the kinematic map,
exactly as in ``ident.workflow.signal.ident_data_from_log``. Two reference rows per level:
gait rates by differentiating FK angles of the raw theta ("fk-then-butter"), and by
differentiating the AHRS attitude (truth + ``--ahrs-deg`` white noise, "ahrs-butter").

Errors are RMS over the samples that remain after trimming ``--trim`` seconds at each end,
relative to the RMS of the true signal, in percent. A second table gives the error near the
ends (bins of 1/cutoff from each end) relative to the interior error, which is what sets the
trim.

Usage::

    python -m experiments.studies.derivatives --out runs/derivatives [--force]

Writes ``derivatives.csv``, ``edges.csv`` and ``config.json`` into ``--out``.
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

import ident
from ident.workflow import signal as sg

COLUMNS = ["noise_counts", "noise_rad", "cutoff_hz", "method", "thd_rms_pct", "thdd_rms_pct",
           "qd_rms_pct", "qdd_rms_pct", "qd_max_pct", "qdd_max_pct", "seconds"]
SMOOTHERS = ("butter", "kalman-ca", "kalman-cj", "savgol")
REFERENCES = ("fk-then-butter", "ahrs-butter")  # run at the first cutoff only


def _write_atomic(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    with os.fdopen(fd, "w") as f:
        f.write(text)
    os.replace(tmp, path)


def _smooth(method, x, fs, fc, meas_std):
    if method in ("butter", "fk-then-butter", "ahrs-butter"):
        return sg.butter_derivatives(x, fs, fc)
    if method.startswith("kalman"):
        return sg.kalman_derivatives(x, fs, meas_std, cutoff_hz=fc, model=method.split("-")[1])
    return sg.savgol_derivatives(x, fs, fc)


def _pct(err, truth, reduce="rms"):
    if reduce == "rms":
        return 100 * math.sqrt(np.mean(err**2) / np.mean(truth**2))
    return 100 * np.max(np.abs(err)) / np.max(np.abs(truth))


def run_study(args) -> tuple[list[dict], list[dict]]:
    params = ident.default_params()
    prof = ident.builtin_profile(args.profile, period=args.period)
    n = int(round(args.cycles * args.period * args.fs))
    t = np.arange(n) / args.fs
    th, thd, thdd = sg.profile_screw_angles(params, prof, t)
    q, qd, qdd = (np.asarray(v) for v in prof.angles(t))
    n0 = int(math.ceil(args.trim * args.fs))
    keep = slice(n0, n - n0)
    rng = np.random.default_rng(args.seed)
    step = 2 * math.pi / args.counts
    rows, edges = [], []
    sg.screw_to_gait(params, th[:10])  # compile FK and the rate map outside the timings
    sg.gait_rates(params, q[:10], thd[:10], thdd[:10])
    for level in args.noise_counts:
        sigma = level * step
        meas = sg.encoder_quantise(th + sigma * rng.standard_normal(th.shape), args.counts)
        meas_std = math.sqrt(sg.quantisation_std(args.counts) ** 2 + sigma**2)
        ahrs = q + math.radians(args.ahrs_deg) * rng.standard_normal(q.shape)
        runs = [(fc, m) for fc in args.cutoffs for m in SMOOTHERS]
        runs += [(args.cutoffs[0], m) for m in REFERENCES]
        for fc, method in runs:
            t0 = time.perf_counter()
            if method == "fk-then-butter":
                q_raw, _ = sg.screw_to_gait(params, meas, q)
                _, qd_e, qdd_e = sg.butter_derivatives(q_raw, args.fs, fc)
                e_thd = e_thdd = None
            elif method == "ahrs-butter":
                _, qd_e, qdd_e = sg.butter_derivatives(ahrs, args.fs, fc)
                e_thd = e_thdd = None
            else:
                th_f, thd_e, thdd_e = _smooth(method, meas, args.fs, fc, meas_std)
                q_e, _ = sg.screw_to_gait(params, th_f[keep], ahrs[keep], first_sample=n0)
                qd_k, qdd_k = sg.gait_rates(params, q_e, thd_e[keep], thdd_e[keep])
                qd_e, qdd_e = np.empty_like(qd), np.empty_like(qdd)
                qd_e[keep], qdd_e[keep] = qd_k, qdd_k
                e_thd, e_thdd = thd_e - thd, thdd_e - thdd
                # end errors of the screw acceleration, per 1/cutoff bin from both ends
                e_int = _pct(e_thdd[keep], thdd[keep])
                w = max(1, int(round(args.fs / fc)))
                for b in range(6):
                    sl = np.r_[b * w:(b + 1) * w, n - (b + 1) * w:n - b * w]
                    edges.append({"noise_counts": level, "cutoff_hz": fc, "method": method,
                                  "from_s": b * w / args.fs, "to_s": (b + 1) * w / args.fs,
                                  "thdd_rms_pct": _pct(e_thdd[sl], thdd[keep]),
                                  "ratio_to_interior": _pct(e_thdd[sl], thdd[keep]) / e_int})
            secs = time.perf_counter() - t0
            rows.append({
                "noise_counts": level, "noise_rad": sigma, "cutoff_hz": fc, "method": method,
                "thd_rms_pct": np.nan if e_thd is None else _pct(e_thd[keep], thd[keep]),
                "thdd_rms_pct": np.nan if e_thdd is None else _pct(e_thdd[keep], thdd[keep]),
                "qd_rms_pct": _pct(qd_e[keep] - qd[keep], qd[keep]),
                "qdd_rms_pct": _pct(qdd_e[keep] - qdd[keep], qdd[keep]),
                "qd_max_pct": _pct(qd_e[keep] - qd[keep], qd[keep], "max"),
                "qdd_max_pct": _pct(qdd_e[keep] - qdd[keep], qdd[keep], "max"),
                "seconds": secs,
            })
    return rows, edges


def bench_kalman(n: int, fs: float, fc: float, seed: int) -> str:
    """Time filterpy (one axis, n / 5 samples) against the vectorised smoother (3 axes, n),
    in this process; report seconds per 1e5 samples and axis and their ratio."""
    rng = np.random.default_rng(seed)
    x = np.cumsum(rng.standard_normal((n, 3)), axis=0) * 1e-3
    m = max(n // 5, 100)
    t0 = time.perf_counter()
    sg.kalman_derivatives_filterpy(x[:m, :1], fs, 1e-3, cutoff_hz=fc)
    t1 = time.perf_counter()
    sg.kalman_derivatives(x, fs, 1e-3, cutoff_hz=fc)
    t2 = time.perf_counter()
    ref, fast = (t1 - t0) / m * 1e5, (t2 - t1) / (3 * n) * 1e5
    return (f"Kalman/RTS, s per 1e5 samples per axis: filterpy {ref:.3g} ({m} samples x 1 "
            f"axis), vectorised {fast:.3g} ({n} x 3 axes); ratio {ref / fast:.3g}")


def _csv(rows, cols) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=cols, lineterminator="\n")
    w.writeheader()
    for r in rows:
        w.writerow({c: (f"{r[c]:.6g}" if isinstance(r[c], float) else r[c]) for c in cols})
    return buf.getvalue()


def format_table(rows) -> str:
    head = (f"{'noise':>6} {'fc':>4} {'method':<15} {'thd %':>9} {'thdd %':>9} {'qd %':>9}"
            f" {'qdd %':>9} {'qd max%':>9} {'qdd max%':>9} {'s':>6}")
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r['noise_counts']:>6g} {r['cutoff_hz']:>4g} {r['method']:<15} "
                     f"{r['thd_rms_pct']:>9.3g} {r['thdd_rms_pct']:>9.3g} "
                     f"{r['qd_rms_pct']:>9.3g} {r['qdd_rms_pct']:>9.3g}"
                     f" {r['qd_max_pct']:>9.3g} {r['qdd_max_pct']:>9.3g} {r['seconds']:>6.2f}")
    return "\n".join(lines)


def _floats(text: str) -> list[float]:
    try:
        return [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected a comma list of numbers, got {text!r}") from None


def summary(rows) -> str:
    """Per noise level, the smoother and cutoff with the lowest gait-acceleration error."""
    lines = []
    for level in sorted({r["noise_counts"] for r in rows}):
        cand = [r for r in rows if r["noise_counts"] == level and r["method"] in SMOOTHERS]
        for key in ("qd_rms_pct", "qdd_rms_pct"):
            b = min(cand, key=lambda r, key=key: r[key])
            lines.append(f"noise {level:g} counts: lowest {key} = {b[key]:.3g} % with "
                         f"{b['method']} at {b['cutoff_hz']:g} Hz")
    return "\n".join(lines)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m experiments.studies.derivatives",
                                description=__doc__.split("\n")[0])
    p.add_argument("--out", required=True, type=Path, help="output directory")
    p.add_argument("--force", action="store_true", help="replace existing outputs")
    p.add_argument("--profile", default="iso14242-walking", help="built-in profile or CSV")
    p.add_argument("--period", type=float, default=1.0, help="cycle period [s]")
    p.add_argument("--cycles", type=float, default=5.0, help="cycles simulated")
    p.add_argument("--fs", type=float, default=1000.0, help="sample rate [Hz]")
    p.add_argument("--cutoffs", type=_floats, default=[sg.DEFAULT_CUTOFF_HZ, 10.0, 40.0],
                   help="bandwidths [Hz], comma list; the references use the first")
    p.add_argument("--trim", type=float, default=None,
                   help="trim per end [s] (default 4 / the lowest cutoff)")
    p.add_argument("--counts", type=float, default=sg.DEFAULT_ENCODER_COUNTS,
                   help="encoder counts per revolution")
    p.add_argument("--noise-counts", type=_floats,
                   default=[0.0, 10.0, 100.0], help="white noise std levels [counts], comma list")
    p.add_argument("--ahrs-deg", type=float, default=math.degrees(sg.DEFAULT_AHRS_STD),
                   help="AHRS noise std [deg]")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--bench-samples", type=int, default=0,
                   help="also time filterpy against the vectorised Kalman/RTS on this many "
                        "samples (0: skip)")
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    if args.trim is None:
        args.trim = 4.0 / min(args.cutoffs)
    out = args.out
    targets = [out / "derivatives.csv", out / "edges.csv", out / "config.json"]
    if any(f.exists() for f in targets) and not args.force:
        print(f"study_derivatives: error: {out} already holds results; pass --force",
              file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    rows, edges = run_study(args)
    text = format_table(rows) + "\n\n" + summary(rows)
    if args.bench_samples:
        text += "\n" + bench_kalman(args.bench_samples, args.fs, args.cutoffs[0], args.seed)
    print(text)
    cfg = {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}
    _write_atomic(targets[0], _csv(rows, COLUMNS))
    _write_atomic(targets[1], _csv(edges, ["noise_counts", "cutoff_hz", "method", "from_s", "to_s",
                                           "thdd_rms_pct", "ratio_to_interior"]))
    _write_atomic(targets[2], json.dumps(cfg, indent=2, sort_keys=True) + "\n")
    print(f"wrote {', '.join(str(f) for f in targets)}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
