"""The CLI side of ``hipsim identify``: the rig-based extras and the run directory.

:func:`identify_rig_log` is :func:`ident.workflow.identify_run.identify_log` plus what needs
``ctrl``: a validation run of the log's rig on another profile, the true torque scales drawn
by the log's seed, and the structural values of the truth table. :func:`write_identify_run`
writes ``params.json`` (the first method's export), ``fit_<method>.json``, ``report.md``,
``validation.png`` and ``config.json`` atomically.
"""

from __future__ import annotations

import dataclasses
import json
import time
from collections.abc import Callable, Sequence
from pathlib import Path

import numpy as np

from experiments.cli.rundir import build_run_dir
from experiments.cli.rundir import check_run_dir as _check_run_dir
from ident.workflow.identify_run import SCHEMA, IdentifyRun, truth_rows

__all__ = [
    "SCHEMA",
    "identify_rig_log",
    "validation_log",
    "write_identify_run",
    "check_run_dir",
]


def _plant_of(meta, true):
    """(PlantConfig, SensorConfig) of a synthetic log's sidecar (defaults where absent)."""
    from ctrl.rig.sensors import SensorConfig
    from ctrl.rig.true_rig import default_plant_config

    extra = meta.get("extra") or {}
    pd = extra.get("plant") or {}
    plant = default_plant_config(true, friction_law=pd.get("friction_law", "stribeck"),
                                 delay=int(pd.get("delay", 1)),
                                 substeps=int(pd.get("substeps", 6)),
                                 coarse_substeps=int(pd.get("coarse_substeps", 0)))
    for k in ("sign_width", "torque_limit", "hydraulic_tau", "hydraulic_noise", "lugre_sigma0",
              "lugre_sigma1", "coarse_speed", "coarse_omega"):
        if k in pd:
            plant = plant.replace(**{k: pd[k]})
    sensors = SensorConfig.make(**extra["sensors"]) if "sensors" in extra else \
        SensorConfig.default()
    return plant, sensors


def _true_torque_scales(meta, true) -> np.ndarray:
    """(3,) mean-one scales s_i = (1 / (1 + g_i)) / mean(1 / (1 + g)) of a synthetic log's
    drawn torque gain errors g_i (``ctrl.rig.closed_loop.run_sensor_errors`` with its seed)."""
    import jax

    from ctrl.rig.closed_loop import run_sensor_errors

    _, sensors = _plant_of(meta, true)
    g = np.asarray(run_sensor_errors(sensors, jax.random.PRNGKey(int(meta["seed"]))).torque_gain)
    s = 1.0 / (1.0 + g)
    return s / s.mean()


def validation_log(meta: dict, true, profile_name: str, period: float, cycles: int,
                   seed: int):
    """A RunLog of ``cycles`` cycles (after one warm-up) of a log's rig on a profile.

    Args:
        meta: the log's sidecar (plant and sensor configuration).
        true: the rig's true :class:`~ident.model.params.Params`.
        profile_name: a built-in profile.
        period: [s] its period.
        cycles: cycles logged after the warm-up cycle.
        seed: PRNG seed of the run.

    Returns:
        :class:`~ident.logs.runlog.RunLog`.

    Raises:
        ValueError: the run diverged or left the workspace (naming the profile).
    """
    import ident
    from ctrl.rig.generate import generate_log

    profile = ident.builtin_profile(profile_name, period=period)
    plant, sensors = _plant_of(meta, true)
    try:
        return generate_log(plant, sensors, profile, cycles, seed, skip_cycles=1,
                            notes="validation run of hipsim identify")
    except ValueError as err:
        raise ValueError(f"validation run on profile {profile_name!r}: {err}") from None


def identify_rig_log(log, *, solvers: Sequence | None = None, prep=None,
                     model: str = "default", prior_rel_std: float | None = None,
                     nominal=None, validation_profile: str | None = "sinusoid",
                     validation_cycles: int = 2, validation_seed: int = 1,
                     structure: str = "smooth",
                     progress: Callable[[str], None] | None = None) -> IdentifyRun:
    """:func:`ident.workflow.identify_run.identify_log` with the simulator's extras.

    Args:
        log: a RunLog or the path of a log.
        solvers, prep, model, prior_rel_std, nominal: as for ``identify_log``.
        validation_profile: built-in profile of a simulated validation run of the log's rig
            (its sidecar's ``true_params``, plant and sensors), or None; skipped with a note
            for a log without true parameters.
        validation_cycles: cycles of that run (after one warm-up cycle).
        validation_seed: PRNG seed of that run.
        structure: friction structure (:data:`ctrl.sysid.reversal.STRUCTURES`): "smooth"
            (the inverse model alone) or "stribeck" / "lugre" (then
            :func:`ctrl.sysid.reversal.identify_reversals`: the inverse model on the torques
            divided by the replayed gains, then output error at the reversals; the main
            fit's ``params`` become the identified ones and ``reversal`` holds the stage), or
            "auto": "stribeck" when the sidecar records the collection PD, else "smooth".
        progress: called with a short label before each stage.

    Returns:
        :class:`~ident.workflow.identify_run.IdentifyRun` with the validation run last in
        every method's validation list, ``gains_truth`` (a seeded synthetic log with torque
        gains) and the structural truth values.

    Raises:
        as ``identify_log``; ValueError: the validation run diverged.
    """
    import ident
    from ctrl.rig.plant import model_params
    from ident.fit.driver import identify
    from ident.fit.solvers import LeastSquares
    from ident.logs.runlog import RunLog, read_log
    from ident.model.params_io import params_from_json_dict
    from ident.model.regressor import predict_torque
    from ident.workflow.prepare import PrepConfig

    say = progress or (lambda _label: None)
    prep = PrepConfig() if prep is None else prep  # the options are checked before the read
    source = None
    if not isinstance(log, RunLog):
        say("reading log")
        source = str(log)
        log = read_log(log)
    true = None
    if log.meta.get("true_params"):
        true = params_from_json_dict(log.meta["true_params"],
                                     source=f"{source or 'RunLog'}: true_params")
    notes, extra, t_sim = [], [], 0.0
    if validation_profile is not None and true is None:
        notes.append(f"different-profile validation ({validation_profile}) skipped: the log has "
                     "no true_params to simulate the rig with")
    elif validation_profile is not None:
        t0 = time.perf_counter()
        say(f"validation: simulate {validation_cycles} cycle(s) of {validation_profile}")
        extra.append((f"profile:{validation_profile}", validation_log(
            log.meta, true, validation_profile, float(log.meta["profile"]["period_s"] or 1.0),
            validation_cycles, validation_seed)))
        t_sim = time.perf_counter() - t0
    if structure == "auto":
        has_pd = isinstance((log.meta.get("extra") or {}).get("collector"), dict)
        structure = "stribeck" if has_pd else "smooth"
        if not has_pd:
            notes.append("model 'auto': the sidecar has no 'extra.collector' (the collection "
                         "PD), so output error cannot replay the run: the smooth inverse model "
                         "was fitted")
    reversal = None
    if structure == "smooth":
        run = ident.identify_log(log, nominal=nominal, model=model, solvers=solvers,
                                 prep=prep, prior_rel_std=prior_rel_std,
                                 extra_validation=extra, progress=say, source=source)
    else:
        from ctrl.sysid.reversal import identify_reversals

        reversal = identify_reversals(
            log, structure=structure, nominal=nominal, prep=prep, solvers=solvers,
            inverse_options={"model": model, "prior_rel_std": prior_rel_std,
                             "extra_validation": extra}, progress=say,
            source=source or "RunLog")
        if true is not None:
            try:
                tplant, _ = _plant_of(log.meta, true)
            except (ValueError, KeyError, TypeError):
                tplant = None
            reversal = reversal._replace(true_params=true, true_plant=tplant)
        run = reversal.inverse
        m0 = run.methods[0]
        fits = dict(run.fits)
        fits[m0] = dataclasses.replace(fits[m0], params=reversal.params)
        run = dataclasses.replace(run, fits=fits, reversal=reversal,
                                  timings={**run.timings, **{f"reversal_{k}": v for k, v in
                                                             reversal.timings.items()}},
                                  notes=run.notes + reversal.notes)
    timings = dict(run.timings)
    if extra:
        timings["validation_simulation"] = t_sim
    gains_truth = None
    truth = run.truth
    if true is not None:
        if run.gains is not None and log.meta.get("seed") is not None:
            gains_truth = _true_torque_scales(log.meta, true)
        say("truth comparison")
        spec = run.fits[run.methods[0]].spec
        if not spec.nonlinear:
            plant, _ = _plant_of(log.meta, true)
            if plant.friction_law == "lugre":
                notes.append("structural values not computed: the plant's LuGre friction has "
                             "no Params torque")
            else:
                nom = ident.default_params() if nominal is None else nominal
                data = run.data
                tau_pm = np.asarray(predict_torque(model_params(plant), data.q,
                                                   data.qd, data.qdd, data.load))
                structural = identify(data._replace(tau=tau_pm), LeastSquares(), spec=spec,
                                      nominal=nom).theta
                truth = {m: truth_rows(run.fits[m], true, structural) for m in run.methods}
    config = dict(run.config)
    config.update(validation_profile=validation_profile,
                  validation_cycles=int(validation_cycles),
                  validation_seed=int(validation_seed), structure=structure)
    if run.gains is not None:
        config["torque_gains"] = {**config["torque_gains"], "truth_scale": None
                                  if gains_truth is None else gains_truth.tolist()}
    return dataclasses.replace(run, truth=truth, notes=run.notes + tuple(notes),
                               config=config, timings=timings, gains_truth=gains_truth)


# --------------------------------------------------------------------------------- output


def check_run_dir(out: Path, force: bool) -> None:
    """Refuse an existing ``out`` unless ``force`` and it is an earlier identify run / empty.

    Raises:
        FileExistsError: naming the directory and what to do.
    """
    _check_run_dir(out, force, "config.json", SCHEMA, "hipsim identify")


def _fmt_pct(a) -> str:
    return ", ".join(f"{100 * x:.2f} %" for x in np.asarray(a))


def _report(run: IdentifyRun, exports: dict) -> str:
    from ident.fit.codes import IdentCode

    lines = ["# hipsim identify", "", f"Log: `{run.config['source']}` "
             f"(content hash {run.config['log_content_hash'][:16]}..., "
             f"{run.config['log_cycles']} cycles); model `{run.config['model']}`; derivatives "
             f"{run.config['derivatives']} at {run.config['cutoff_hz']:g} Hz; "
             f"{run.config['holdout_cycles']} held-out cycle(s); "
             f"{run.config['n_fit_samples']} fitted samples.", ""]
    if run.notes:
        lines += ["## Notes", ""] + [f"- {n}" for n in run.notes] + [""]
    if run.cutoff is not None:
        lines += ["## Derivative cutoff (cross-validation)", "",
                  f"{run.cutoff.folds}; samples as fitted (every screw faster than "
                  f"{run.config['min_screw_speed_rad_s']:g} rad/s). `ident.workflow.cutoff` "
                  "explains the trade-off.", "", "```", run.cutoff.table(), "```", ""]
    if run.gains is not None:
        g = run.gains
        lines += ["## Torque gains", "",
                  "Relative calibration of the three torque measurements "
                  "(`ident.workflow.torque_gain`): tau_i is multiplied by scale_i before "
                  "fitting; the mean scale is fixed at 1 (torque data cannot check the overall "
                  "torque constant).", ""]
        if run.gains_truth is None:
            lines += ["| motor | scale | std |", "|---|---|---|"]
            lines += [f"| {i + 1} | {g.scale[i]:.5f} | {g.std[i]:.5f} |" for i in range(3)]
        else:
            lines += ["| motor | scale | std | truth (from the log's seed) |", "|---|---|---|---|"]
            lines += [f"| {i + 1} | {g.scale[i]:.5f} | {g.std[i]:.5f} | "
                      f"{run.gains_truth[i]:.5f} |" for i in range(3)]
        lines.append("")
    if run.sensitivity is not None and run.sensitivity["cutoffs_hz"]:
        sv = run.sensitivity
        fit = run.fits[run.methods[0]]
        cols = " | ".join(f"at {c:g} Hz" for c in sv["cutoffs_hz"])
        lines += ["## Sensitivity to the derivative cutoff", "",
                  f"{run.methods[0]} refitted at the neighbouring candidate cutoffs (change of "
                  f"each estimate in %, against its std in % at {sv['chosen_hz']:g} Hz). A "
                  "shift larger than the std is processing error the interval does not "
                  "contain.", "", f"| quantity | {cols} | std | max shift / std |",
                  "|---|" + "---|" * (len(sv["cutoffs_hz"]) + 2)]
        for k, n in enumerate(fit.names):
            vals = " | ".join(f"{v:+.2f} %" for v in sv["shift_pct"][n])
            lines.append(f"| {n} | {vals} | {sv['std_pct'][k]:.2f} % | "
                         f"{sv['max_shift_over_std'][k]:.2f} |")
        lines.append("")
    lines += ["## Validation (NRMS per screw)", "",
              f"'moving': samples with every screw faster than "
              f"{run.config['reversal_speed_rad_s']:g} rad/s (no velocity reversal).", "",
              "| method | set | N | NRMS screw 1, 2, 3 | total | NRMS moving | moving share |",
              "|---|---|---|---|---|---|---|"]
    for m in run.methods:
        fr = run.fits[m].residuals
        lines.append(f"| {m} | fitted data | {run.fits[m].n_samples} | {_fmt_pct(fr.nrms)} | "
                     f"{100 * fr.nrms_total:.2f} % | | |")
        for v in run.validation[m]:
            lines.append(f"| {m} | {v.name} | {v.n_samples} | {_fmt_pct(v.nrms)} | "
                         f"{100 * v.nrms_total:.2f} % | {_fmt_pct(v.nrms_moving)} | "
                         f"{100 * v.moving_fraction:.1f} % |")
    lines.append("")
    if run.truth is not None:
        lines += ["## Truth comparison", "",
                  "truth: the true rig mapped into the fitted structure (slider friction folded "
                  "into the screw terms); structural: the fitted structure's noise-free limit on "
                  "the same motion (estimate - structural = data error, structural - truth = "
                  "model-structure error).", ""]
        for m in run.methods:
            rows = run.truth[m]
            inside = sum(r.inside_ci95 for r in rows)
            lines += [f"### {m} ({inside} of {len(rows)} truths inside the 95 % interval)", "",
                      "| quantity | unit | estimate | std | truth | error | in 95 % CI | "
                      "structural |", "|---|---|---|---|---|---|---|---|"]
            for r in rows:
                lines.append(f"| {r.name} | {r.unit} | {r.estimate:.6g} | {r.std:.3g} | "
                             f"{r.truth:.6g} | {r.error_pct:+.2f} % | "
                             f"{'yes' if r.inside_ci95 else 'no'} | {r.structural:.6g} |")
            lines.append("")
    lines += ["## Fits", ""]
    for m in run.methods:
        f = run.fits[m]
        lines += [f"### {m}", "", f"export: {exports[m]}", "", "```", f.summary_table(), "```",
                  ""]
        if f.code == IdentCode.NONPHYSICAL:
            lines += ["This fit is NONPHYSICAL and is not exported (ident.export refuses it). "
                      "Try `--prior-rel-std 0.5`, a higher `--min-screw-speed`, another method, or "
                      "data that excite the weak directions.", ""]
    return "\n".join(lines) + "\n"


def _plot(run: IdentifyRun, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    m0 = run.methods[0]
    sets = run.validation[m0]
    if not sets:
        fig, ax = plt.subplots(figsize=(6, 2))
        ax.text(0.5, 0.5, "no validation data", ha="center", va="center")
        ax.set_axis_off()
        fig.savefig(path, dpi=80)
        plt.close(fig)
        return
    fig, axes = plt.subplots(3, len(sets), figsize=(6 * len(sets), 7.5), squeeze=False,
                             sharex="col")
    for j, v in enumerate(sets):
        for i in range(3):
            ax = axes[i, j]
            ax.plot(v.t, 1e3 * v.measured[:, i], lw=0.8, color="0.3", label="measured")
            for m in run.methods:
                vm = next(x for x in run.validation[m] if x.name == v.name)
                ax.plot(vm.t, 1e3 * vm.predicted[:, i], lw=0.9,
                        label=f"{m} (NRMS {100 * vm.nrms[i]:.1f} %)")
            ax.set_ylabel(f"tau{i + 1} [N mm]")
            ax.legend(fontsize=7, loc="upper right")
            if i == 0:
                ax.set_title(v.name)
        axes[2, j].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def write_identify_run(run: IdentifyRun, out_dir, force: bool = False) -> dict:
    """Write the run directory atomically (the files of the module docstring).

    Args:
        run: the result of :func:`identify_rig_log` (or ``ident.identify_log``).
        out_dir: RUN_DIR; its parent must exist.
        force: replace an existing RUN_DIR of an earlier identify run (or an empty one).

    Returns:
        ``{"params": reason-or-None, method: reason-or-None}``: None where the export was
        written, else why not (NONPHYSICAL or failed fits are not exported).

    Raises:
        FileExistsError: RUN_DIR exists (see :func:`check_run_dir`).
        FileNotFoundError: the parent folder does not exist.
    """
    from ident.fit.export import export_fit
    from ident.model.params_io import ParamsFileError

    out = Path(out_dir)
    check_run_dir(out, force)
    parent = out.parent if str(out.parent) else Path(".")
    if not parent.is_dir():
        raise FileNotFoundError(f"{parent}: the parent folder of the run directory does not "
                                "exist")
    status: dict = {}

    def fill(tmp: Path) -> None:
        for k, m in enumerate(run.methods):
            targets = [tmp / f"fit_{m}.json"] + ([tmp / "params.json"] if k == 0 else [])
            for tgt in targets:
                key = "params" if tgt.name == "params.json" else m
                try:
                    export_fit(run.fits[m], tgt, "json")
                    status[key] = None
                except (ValueError, ParamsFileError) as err:
                    status[key] = str(err)
        exports = {m: f"fit_{m}.json" if status[m] is None else f"not written: {status[m]}"
                   for m in run.methods}
        report = _report(run, exports)
        if run.reversal is not None:
            from experiments.cli import reversal_report as rv

            tp, tpl = _truth_of(run)
            report += "\n" + rv.reversal_markdown(run.reversal, tp, tpl)
            rv.plot_reversals(run.reversal, tmp / "reversals.png")
            rv.plot_friction_curve(run.reversal, tmp / "friction.png", tp, tpl)
            (tmp / "reversal.json").write_text(json.dumps(
                rv.reversal_json(run.reversal), indent=2, allow_nan=False) + "\n",
                encoding="utf-8")
        (tmp / "report.md").write_text(report, encoding="utf-8")
        _plot(run, tmp / "validation.png")
        cfg = {**run.config, "timings_s": run.timings,
               "exports": {k: ("written" if v is None else v) for k, v in status.items()},
               "results": {m: _result_summary(run, m) for m in run.methods}}
        from ident.core.version import software_version

        cfg["software"] = {"name": "hipsim", "version": software_version()}
        (tmp / "config.json").write_text(json.dumps(cfg, indent=2, allow_nan=False,
                                                    default=_json_default) + "\n",
                                         encoding="utf-8")

    build_run_dir(out, fill, lambda: check_run_dir(out, force))
    return status


def _truth_of(run: IdentifyRun):
    """(true Params, true PlantConfig) of the reversal stage's log, or (None, None)."""
    rr = run.reversal
    return rr.true_params, rr.true_plant


def _json_default(x):
    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


def _finite(a):
    a = np.asarray(a, dtype=np.float64)
    return [None if not np.isfinite(x) else float(x) for x in a.reshape(-1)]


def _result_summary(run: IdentifyRun, m: str) -> dict:
    f = run.fits[m]
    out = {"code": f.code.name, "elapsed_s": float(f.elapsed_s),
           "nrms_fitted": _finite(f.residuals.nrms),
           "validation": {v.name: {"nrms": _finite(v.nrms), "nrms_moving": _finite(
               v.nrms_moving)} for v in run.validation[m]}}
    if run.truth is not None:
        out["truth"] = [{"name": r.name, "estimate": r.estimate, "truth": r.truth,
                         "error_pct": None if not np.isfinite(r.error_pct) else r.error_pct,
                         "inside_ci95": r.inside_ci95} for r in run.truth[m]]
    return out
