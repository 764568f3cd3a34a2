"""``hipsim design-excitation``: an identification trajectory optimised under the rig's limits.

    hipsim design-excitation --harmonics N --period T --cycles C --out DIR [--starts K]
                             [--seed S] [--criterion d|e|a] [--weight NAME=W ...]
                             [--force] [--no-progress]

Designs a Fourier excitation trajectory (``ident.design``, docs/excitation.md) for the
default identified structure on the calibrated true rig at the default sensor noise and
writes DIR (built beside it and renamed into place; replaced only with ``--force`` and only
if it is an earlier design):

- ``profile.csv``: one period as a profile CSV (``hipsim generate --profile DIR/profile.csv
  --period T`` and the whole pipeline load it);
- ``run.csv``: the whole run at 1 kHz with the ramps from and back to rest (time_s, angles,
  load), as a rig controller loads set points;
- ``design.json`` (schema ``hipsim.design/1``): coefficients, limits, prediction, margins;
- ``report.md``: criterion, condition number and its weakest directions (what sets it),
  predicted stds beside the ISO walking cycle's,
  the constraints with their margins, what stays unidentifiable and why;
- ``trajectory.png``: angles, slider motion, torque and load against their limits.

A design none of whose starts ends feasible is an error (exit 2) and nothing is written.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

NAME = "design-excitation"
HELP = "design an identification trajectory under the rig's limits (D-optimal)"
SCHEMA = "hipsim.design/1"

__all__ = ["NAME", "HELP", "SCHEMA", "add_arguments", "run", "design", "default_problem",
           "iso_prediction",
           "write_design", "report_markdown", "reference_setup", "UNIDENTIFIABLE"]

UNIDENTIFIABLE = (
    ("lever_dI = (I_xx - I_yy)/2 and lever I_zz", "the lever is a slender rod joined by a "
     "universal and a spherical joint: it never spins about its own axis, so its spin inertia "
     "does no work, and the spin-free model sees only the mean transverse inertia "
     "(I_xx + I_yy)/2; no motion of the platforms can reveal the difference or I_zz"),
    ("lever_mass", "a lever with its centre of mass at mid-length moves exactly like half its "
     "mass on the slider, half on the platform joint (whose gravity cancels over three joints "
     "at 120 deg) and a transverse inertia m l^2/4; the torque sees only these sums, so the "
     "mass is lumped into slider mass, platform and lever inertia"),
    ("the two platforms separately", "both platforms share one rotation, so each shared term "
     "(platform inertia, eq. 16 friction) appears only as the two platforms' sum"),
    ("hip_mu, thrust_mu, platform_mass and the radii separately", "eq. 16 enters the torque "
     "only as c_F F_e + c_0 for F_e >= 0; mu_h and mu_t follow from c_F, c_0 given the "
     "assumed radii and platform mass"),
    ("the common torque-calibration factor", "scaling every torque and every parameter "
     "together fits the data equally well; only a torque-constant calibration against a "
     "reference load can fix it (1 % / sqrt 3 = 0.58 % per drive calibrated to 1 %)"),
)
"""What no trajectory can identify, and the physical reason (report.md and the docs)."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--harmonics", type=int, required=True,
                   help="harmonics N of the gait angles (1..12, N / T <= 5 Hz)")
    p.add_argument("--period", type=float, required=True,
                   help="period T [s] (0.5..60, whole milliseconds)")
    p.add_argument("--cycles", type=int, required=True,
                   help="logged cycles C the information is computed for")
    p.add_argument("--out", type=Path, required=True, help="output directory")
    p.add_argument("--starts", type=int, default=8, help="random starts (default 8)")
    p.add_argument("--seed", type=int, default=0, help="seed of the start values (default 0)")
    p.add_argument("--criterion", choices=("d", "e", "a"), default="d",
                   help="d: log det (D-optimal, default); e: smallest eigenvalue; a: sum of "
                        "the relative Cramer-Rao variances (weighted A-optimal, aims at the "
                        "worst parameters)")
    p.add_argument("--weight", action="append", default=None, metavar="NAME=W",
                   help="with --criterion a: only these base parameters, weight W > 0 "
                        "(repeat; e.g. --weight c_0=1 --weight lever_I_t=1)")
    p.add_argument("--force", action="store_true",
                   help="replace an existing output directory of an earlier design")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def reference_setup():
    """(nominal, true rig, spec, reference in the spec, torque noise [N m])."""
    import ident
    from ctrl.rig.sensors import SensorConfig
    from ctrl.rig.true_rig import default_true_params
    from ident.model.regressor import default_spec
    from ident.workflow.identify_run import mapped_truth

    nominal = ident.default_params()
    true = default_true_params()
    spec = default_spec()
    noise = float(SensorConfig.default().torque_noise)
    return nominal, true, spec, mapped_truth(true, spec), noise


def parse_weights(items) -> tuple[tuple[str, float], ...] | None:
    """``--weight NAME=W`` values -> ``((name, w), ...)`` (None for none given).

    Raises:
        ValueError: an item that is not NAME=number (the item is named).
    """
    if not items:
        return None
    out = []
    for it in items:
        name, sep, val = str(it).partition("=")
        try:
            w = float(val)
        except ValueError:
            w = None
        if not sep or not name.strip() or w is None:
            raise ValueError(f"--weight {it!r}: expected NAME=W, a base parameter name and a "
                             "number, e.g. c_0=1")
        out.append((name.strip(), w))
    return tuple(out)


def design(harmonics: int, period: float, cycles: int, starts: int = 8, seed: int = 0,
           criterion: str = "d", limits=None, progress=None, **cfg_options):
    """Design on the default rig; returns ``(DesignResult, DesignProblem)``.

    Raises:
        ValueError: bad options (LimitsError, DesignInputError), or DesignInfeasibleError.
    """
    from ident.design.limits import RigLimits
    from ident.design.optimise import DesignConfig, design_excitation

    cfg = DesignConfig(n_harmonics=harmonics, period=period, cycles=cycles, starts=starts,
                       seed=seed, criterion=criterion, **cfg_options)  # checks first
    limits = RigLimits() if limits is None else limits
    setup = reference_setup()
    prob = default_problem(limits, setup)
    return design_excitation(setup[0], setup[1], prob, limits, cfg, progress=progress), prob


def default_problem(limits=None, setup=None):
    """The :class:`ident.design.criterion.DesignProblem` of the default rig (nominal
    parameters, calibrated true rig, default structure and sensor noise) under ``limits``
    (default :class:`ident.design.limits.RigLimits`); ``setup``: :func:`reference_setup`'s
    tuple when the caller has it."""
    from ident.design.criterion import NoiseModel, make_problem
    from ident.design.limits import RigLimits

    nominal, true, spec, ref, noise = reference_setup() if setup is None else setup
    return make_problem(nominal, spec, ref, true, RigLimits() if limits is None else limits,
                        NoiseModel(torque_noise=noise))


def iso_prediction(prob, cycles: int):
    """The ISO 14242-1 walking cycle's prediction (same problem, 1 kHz samples, C cycles)."""
    import ident
    from ident.design.criterion import predict

    prof = ident.iso14242_walking()
    q, qd, qdd, f = prof(prof.sample(1000))
    return predict(prob, q, qd, qdd, f, cycles, 1.0)


def _generate_command(out: Path, res) -> str:
    """The run the design is for: C fitted cycles + the 2 that ``hipsim identify`` holds out."""
    return (f"hipsim generate --profile {out / 'profile.csv'} --period "
            f"{res.config.period!r} --cycles {res.config.cycles + 2} --out DIR")


def design_json(res, iso, command: str, out: Path) -> dict:
    import numpy as np

    from ident.design.constraints import CONSTRAINT_NAMES

    tr = res.trajectory
    cfg = res.config
    return {
        "schema": SCHEMA,
        "config": {k: getattr(cfg, k) for k in cfg.__dataclass_fields__},
        "n_grid": cfg.grid, "check_grid": cfg.grid * cfg.check_factor,
        "n_load_harmonics": res.n_load_harmonics,
        "limits": res.limits.to_dict(),
        "trajectory": {"period_s": tr.period, "a0_rad": np.asarray(tr.a0).tolist(),
                       "a_rad": np.asarray(tr.a).tolist(), "b_rad": np.asarray(tr.b).tolist(),
                       "f0_n": float(tr.f0), "fa_n": np.asarray(tr.fa).tolist(),
                       "fb_n": np.asarray(tr.fb).tolist()},
        "prediction": res.prediction.to_dict(), "iso14242_walking": iso.to_dict(),
        "constraints": {"names": list(CONSTRAINT_NAMES), "worst": res.check.worst.tolist(),
                        "margins": res.check.group_margins()},
        "starts": [{"index": s.index,
                    "criterion": s.criterion if np.isfinite(s.criterion) else None,
                    "feasible": s.feasible,
                    "worst_constraint": float(s.check.worst.max())} for s in res.starts],
        "best_start": res.best, "n_feasible": res.n_feasible, "timings_s": res.timings,
        "generate_command": _generate_command(out, res),
        "command": command,
    }


_CRITERION_TEXT = {"d": "D-optimal (log det of the information)",
                   "e": "E-optimal (its smallest eigenvalue)",
                   "a": "weighted A-optimal (sum of the relative Cramer-Rao variances)"}


def report_markdown(res, iso, command: str, out: Path, noise: float) -> str:
    """report.md of a design (``noise``: the torque noise std [N m] it was designed for)."""
    from ident.design.constraints import CONSTRAINT_GROUPS

    p, cfg = res.prediction, res.config
    wn, wv = p.worst
    iwn, iwv = iso.worst
    lines = [
        f"# Excitation design: {cfg.n_harmonics} harmonics, period {cfg.period:g} s, "
        f"{cfg.cycles} cycles", "",
        f"Criterion {_CRITERION_TEXT[cfg.criterion]}"
        + ("" if cfg.weights is None else " (weights: " + ", ".join(
            f"{n} {w:g}" for n, w in cfg.weights) + "; the other base parameters 0)")
        + f". Log det of the scaled base-parameter information {p.log_det:.2f} (ISO 14242-1 "
        f"walking, same cycles: {iso.log_det:.2f}).",
        f"Condition number of the scaled base regressor (samples the fit uses): "
        f"**{p.condition_number:.1f}** (ISO walking: {iso.condition_number:.0f}).",
        "Its weakest directions (sqrt(lambda_max / lambda): the eigenvector's largest "
        "entries; the column norm of the first entry's parameter against the longest "
        "column): " + "; ".join(
            f"{d['ratio']:.1f}: " + ", ".join(f"{n} {v:+.3f}" for n, v in d["components"])
            + f" ({100 * d['column_norm']:.1f} %)" for d in p.weakest) + ". A direction "
        "that is one parameter with a short column is a small torque, not a collinearity.",
        f"Condition number with unit-norm columns (collinearity alone): "
        f"{p.unit_norm_condition_number:.1f} (ISO walking: "
        f"{iso.unit_norm_condition_number:.1f}).",
        f"Worst relative Cramer-Rao std: **{100 * wv:.3f} %** ({wn}); ISO walking: "
        f"{100 * iwv:.2f} % ({iwn}).",
        f"Samples with every screw above {res.limits.min_screw_speed:g} rad/s: "
        f"{100 * p.moving_fraction:.1f} % (ISO: {100 * iso.moving_fraction:.1f} %).",
        f"{res.n_feasible} of {len(res.starts)} starts feasible on a {cfg.check_factor}x denser "
        f"grid ({cfg.grid * cfg.check_factor} points per period and per ramp); start "
        f"{res.best} kept. Optimisation {res.timings.get('optimise', float('nan')):.1f} s "
        f"after a {res.timings.get('compile', float('nan')):.1f} s compile.", "",
        "Run it on the simulated rig (the 2 extra cycles are the ones `hipsim identify` holds "
        "out for validation):", "", "```", _generate_command(out, res), "```", "",
        "## Predicted standard deviations (torque noise "
        f"{1e3 * noise:.3g} mN m per sample, 1 kHz, torque gains fitted)", "",
        "| base parameter | reference | std (design) | rel. std design % | rel. std ISO % |",
        "|---|---|---|---|---|"]
    for k, n in enumerate(p.names):
        lines.append(f"| {n} | {p.reference[k]:.6g} | {p.std[k]:.3g} | "
                     f"{100 * p.rel_std[k]:.3f} | {100 * iso.rel_std[k]:.3f} |")
    lines += ["", "The stds are from the sensor noise (the Cramer-Rao bound of the weighted fit "
              "with the relative torque gains); the common torque-calibration factor "
              "(0.58 %) adds to every torque-proportional parameter and no trajectory can "
              "reduce it.", "", "## Constraints (dense grid, untightened)", "",
              "| limit | smallest margin (fraction of the limit) | active |", "|---|---|---|"]
    margins = res.check.group_margins()
    for g in CONSTRAINT_GROUPS:
        m = margins[g]
        lines.append(f"| {g} | {m:.4f} | {'yes' if m < 2 * res.limits.safety else ''} |")
    lines += ["", f"A limit is *active* when its margin is below twice the optimiser's safety "
              f"tightening ({res.limits.safety:g}).", "", "## Limits", "", "```",
              json.dumps(res.limits.to_dict(), indent=1), "```", "",
              "## What no trajectory can identify, and why", ""]
    lines += [f"- **{a}**: {b}." for a, b in UNIDENTIFIABLE]
    lines += ["", f"Command: `{command}`", ""]
    return "\n".join(lines)


def plot_design(res, params, true_params, path: Path) -> None:
    """trajectory.png: angles, slider speed, motor torque and load with their limits."""
    import matplotlib

    matplotlib.use("Agg")
    import jax
    import jax.numpy as jnp
    import matplotlib.pyplot as plt
    import numpy as np

    from ident.design.constraints import home_sliders
    from ident.design.trajectory import run_table
    from ident.model.dynamics import torque
    from ident.model.leg_kinematics import kinematics

    lim = res.limits
    t, q, qd, qdd, f = run_table(res.trajectory, 2, rate_hz=200.0)
    # compiled (op by op these two dispatch hundreds of small programs: 10 s cold)
    k = jax.jit(kinematics)(params, jnp.asarray(q), jnp.asarray(qd), jnp.asarray(qdd))
    tau = np.asarray(jax.jit(torque)(true_params, jnp.asarray(q), jnp.asarray(qd),
                                     jnp.asarray(qdd), jnp.asarray(f)))
    fig, ax = plt.subplots(5, 1, figsize=(9, 12), sharex=True)
    rng = np.degrees(lim.angle_ranges)
    for i, nm in enumerate(("FE", "AA", "IER")):
        line, = ax[0].plot(t, np.degrees(q[:, i]), label=nm)
        ax[0].axhline(rng[i, 0], color=line.get_color(), ls=":", lw=0.8)
        ax[0].axhline(rng[i, 1], color=line.get_color(), ls=":", lw=0.8)
    ax[0].set_ylabel("angle [deg]")
    leg = {"loc": "center left", "bbox_to_anchor": (1.01, 0.5), "fontsize": 8}  # off the data
    ax[0].legend(**leg)
    dL = (np.asarray(k.L) - np.asarray(home_sliders(params)))[:, 0, :] * 1e3
    # sliders and motors 1-3 in grey tones, not the gait axes' colours of the top panel
    tones = ("0.0", "0.45", "0.7")
    for i in range(3):
        ax[1].plot(t, dL[:, i], color=tones[i], label=f"slider {i + 1}\n(platform m1)")
        ax[2].plot(t, np.asarray(k.Ld)[:, i], color=tones[i], label=f"slider {i + 1}")
        ax[3].plot(t, tau[:, i], color=tones[i], label=f"motor {i + 1}")
    for s in (-1, 1):
        ax[1].axhline(s * lim.stroke * 1e3, color="k", ls=":")
    ax[1].set_ylabel("slider travel [mm]")
    ax[1].legend(**leg)
    for s in (-1, 1):
        ax[2].axhline(s * lim.slider_speed, color="k", ls=":")
    ax[2].set_ylabel("slider speed [m/s]")
    for s in (-1, 1):
        ax[3].axhline(s * lim.torque_limit, color="k", ls=":",
                      label="feedforward share" if s > 0 else None)
        ax[3].axhline(s * lim.torque_peak, color="r", ls=":",
                      label="motor peak" if s > 0 else None)
    ax[3].set_ylabel("motor torque [N m]")
    ax[3].legend(**leg)
    ax[4].plot(t, f)
    for v in lim.load_range:
        ax[4].axhline(v, color="k", ls=":")
    ax[4].set_ylabel("load [N]")
    ax[4].set_xlabel("time [s] (ramp in, 2 cycles, ramp out)")
    fig.tight_layout()
    fig.savefig(path, dpi=90, bbox_inches="tight")  # the legends right of the axes included
    plt.close(fig)


def write_design(folder: Path, res, iso, params, true_params, command: str, out: Path,
                 noise: float) -> None:
    """Write every output file into the existing ``folder``."""
    from ident.design.trajectory import run_table, to_profile
    from ident.model.profiles import write_profile_csv

    write_profile_csv(to_profile(res.trajectory, name="excitation"), folder / "profile.csv")
    t, q, _, _, f = run_table(res.trajectory, res.config.cycles)  # numpy arrays
    rows = ["time_s,fe_rad,aa_rad,ier_rad,load_n"]
    rows += [f"{t[i]:.3f},{q[i, 0]:.12g},{q[i, 1]:.12g},{q[i, 2]:.12g},{f[i]:.6f}"
             for i in range(t.size)]
    (folder / "run.csv").write_text("\n".join(rows) + "\n", encoding="utf-8")
    (folder / "design.json").write_text(json.dumps(design_json(res, iso, command, out),
                                                   indent=1, allow_nan=False) + "\n",
                                        encoding="utf-8")
    (folder / "report.md").write_text(report_markdown(res, iso, command, out, noise),
                                      encoding="utf-8")
    plot_design(res, params, true_params, folder / "trajectory.png")


def _check_target(out: Path, force: bool) -> None:
    from experiments.cli.rundir import check_run_dir

    check_run_dir(out, force, "design.json", SCHEMA, "hipsim design-excitation")


def run(args) -> int:
    from experiments.cli.rundir import build_run_dir

    out = Path(args.out)
    _check_target(out, args.force)
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise FileNotFoundError(f"{parent}: the parent folder of --out does not exist")
    for name in ("starts",):
        if getattr(args, name) < 1:
            raise ValueError(f"--{name}: expected an integer >= 1, got {getattr(args, name)}")
    weights = parse_weights(args.weight)
    if weights is not None and args.criterion != "a":
        raise ValueError(f"--weight: only --criterion a takes weights (got --criterion "
                         f"{args.criterion})")
    show = not args.no_progress and sys.stderr.isatty()
    bar = None
    if show:
        from tqdm import tqdm

        bar = tqdm(total=3, desc="hipsim design-excitation", unit="stage", file=sys.stderr)

    def progress(label: str) -> None:
        if bar is not None:
            bar.set_postfix_str(label)
            bar.update(1)

    t0 = time.perf_counter()
    try:
        res, prob = design(args.harmonics, args.period, args.cycles, args.starts, args.seed,
                           args.criterion, progress=progress, weights=weights)
        iso = iso_prediction(prob, args.cycles)
    finally:
        if bar is not None:
            bar.close()
    command = "hipsim design-excitation " + " ".join(
        [f"--harmonics {args.harmonics}", f"--period {args.period!r}",
         f"--cycles {args.cycles}", f"--starts {args.starts}", f"--seed {args.seed}",
         f"--criterion {args.criterion}",
         *[f"--weight {n}={w:g}" for n, w in (weights or ())], "--out DIR"])
    params, true = prob.params, reference_setup()[1]
    build_run_dir(out, lambda tmp: write_design(tmp, res, iso, params, true, command, out,
                                             float(prob.noise.torque_noise)),
                  lambda: _check_target(out, args.force))
    p = res.prediction
    wn, wv = p.worst
    print(f"wrote {out}/profile.csv, run.csv, design.json, report.md, trajectory.png "
          f"({time.perf_counter() - t0:.0f} s)")
    print(f"condition number {p.condition_number:.1f} (ISO walking {iso.condition_number:.0f});"
          f" worst relative std {100 * wv:.3f} % ({wn}; ISO {100 * iso.worst[1]:.2f} %); "
          f"{res.n_feasible}/{len(res.starts)} starts feasible")
    print("simulate it: " + _generate_command(out, res))
    return 0
