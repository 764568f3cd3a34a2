"""The CLI side of ``hipsim identify``: the rig-based extras and the run directory.

:func:`identify_rig_log` is :func:`ident.workflow.identify_run.identify_log` plus what needs
``ctrl``: a validation run of the log's rig on another profile, the true torque scales drawn
by the log's seed, and the structural values of the truth table. :func:`write_identify_run`
writes ``params.json`` (the first method's export), ``fit_<method>.json``, ``report.md``,
``validation.png`` and ``config.json`` atomically.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from experiments.cli.rundir import build_run_dir
from experiments.cli.rundir import check_run_dir as _check_run_dir
from ident.workflow.identify_run import SCHEMA, IdentifyRun, truth_rows

__all__ = [
    "SCHEMA",
    "estimate_table",
    "headline_lines",
    "quantity_labels",
    "WELL_DETERMINED_REL_STD",
    "identify_rig_log",
    "validation_log",
    "write_identify_run",
    "check_run_dir",
    "plant_of",
]


def plant_of(meta, true):
    """(PlantConfig, SensorConfig) of a synthetic log's sidecar (defaults where absent).

    Args:
        meta: the log's sidecar dict (``extra.plant``, ``extra.sensors`` are read).
        true: the rig's true :class:`~ident.model.params.Params`.
    """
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


_plant_of = plant_of  # the former private name (cmd_identify used it)


def _simulator_wrote(meta) -> bool:
    """True when hipsim's simulator wrote the log: its torque-gain draw is then known.

    Only such a sidecar (``source`` "synthetic" with the simulated sensors and plant under
    ``extra``, as :func:`ctrl.rig.generate.generate_log` writes them) lets the log's seed
    reproduce the gains; a converted log with ``true_params`` and a ``seed`` does not.
    """
    extra = meta.get("extra") or {}
    return (meta.get("source") == "synthetic" and meta.get("seed") is not None
            and isinstance(extra.get("sensors"), dict) and isinstance(extra.get("plant"), dict))


def _true_torque_scales(meta, true) -> np.ndarray:
    """(3,) mean-one scales s_i = (1 / (1 + g_i)) / mean(1 / (1 + g)) of a synthetic log's
    drawn torque gain errors g_i (``ctrl.rig.closed_loop.run_sensor_errors`` with its seed)."""
    import jax

    from ctrl.rig.closed_loop import run_sensor_errors

    _, sensors = plant_of(meta, true)
    g = np.asarray(run_sensor_errors(sensors, jax.random.PRNGKey(int(meta["seed"]))).torque_gain)
    s = 1.0 / (1.0 + g)
    return s / s.mean()


@functools.lru_cache(maxsize=1)
def _background() -> ThreadPoolExecutor:
    """The worker thread that simulates validation runs (one per process, created on use)."""
    return ThreadPoolExecutor(1, thread_name_prefix="hipsim-validation")


VALIDATION_HARMONICS = 4
"""Harmonics the validation run's profile is written with at least: the built-in profiles'
default (``ident.builtin_profile``), so that it shares the generation's programs."""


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

    The rig runs under its own data-collection PD, the one the sidecar records
    (``extra.collector``: the same gains, filter and period; where it records none, the
    default collector designed for ``profile``), on ``profile`` written with at least the
    built-in profiles' :data:`VALIDATION_HARMONICS` harmonics (the same values: the added
    ones are zero). So the validation run of a log that ``hipsim pipeline`` has just
    generated runs the generation's compiled closed loop instead of compiling its own.

    Returns:
        :class:`~ident.logs.runlog.RunLog`.

    Raises:
        ValueError: the run diverged or left the workspace (naming the profile), a malformed
            ``extra.collector``.
    """
    import ident
    from ctrl.rig.collect import collect_pd_from_info
    from ctrl.rig.generate import generate_log

    profile = ident.builtin_profile(profile_name, period=period)
    profile = profile.with_harmonics(max(profile.n_harmonics, VALIDATION_HARMONICS))
    plant, sensors = plant_of(meta, true)
    info = (meta.get("extra") or {}).get("collector")
    collector = None
    if isinstance(info, dict) and info.get("name") == "collect-pd":
        collector = collect_pd_from_info(ident.default_params(), info,
                                         source="sidecar extra.collector")
    try:
        return generate_log(plant, sensors, profile, cycles, seed, skip_cycles=1,
                            collector=collector, notes="validation run of hipsim identify")
    except ValueError as err:
        raise ValueError(f"validation run on profile {profile_name!r}: {err}") from None


def identify_rig_log(log, *, solvers: Sequence | None = None, prep=None,
                     model: str = "default", prior_rel_std: float | None = None,
                     nominal=None, validation_profile: str | None = "sinusoid",
                     validation_cycles: int = 2, validation_seed: int = 1,
                     structure: str = "smooth",
                     progress: Callable[[str], None] | None = None,
                     source: str | None = None, draw_ahead: bool = False) -> IdentifyRun:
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
        source: how a RunLog passed as ``log`` is named in the report (default its path
            for a path, else "RunLog"), e.g. the file an edited table was read from.
        draw_ahead: draw ``validation.png`` in a worker thread while the output error runs,
            for a caller that writes the run with :func:`write_identify_run` next (the CLI).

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
    from ident.model.regressor import predict_torque_chunked
    from ident.workflow.prepare import PrepConfig

    say = progress or (lambda _label: None)
    prep = PrepConfig() if prep is None else prep  # the options are checked before the read
    if not isinstance(log, RunLog):
        say("reading log")
        source = str(log)
        log = read_log(log)
    true = None
    if log.meta.get("true_params"):
        true = params_from_json_dict(log.meta["true_params"],
                                     source=f"{source or 'RunLog'}: true_params")
    notes, extra, t_sim = [], [], {}
    if validation_profile is not None and true is None:
        notes.append(f"different-profile validation ({validation_profile}) skipped: the log has "
                     "no true_params to simulate the rig with")
    elif validation_profile is not None:
        say(f"validation: simulate {validation_cycles} cycle(s) of {validation_profile}")
        period = float(log.meta["profile"]["period_s"] or 1.0)

        def simulate():
            t0 = time.perf_counter()
            out = validation_log(log.meta, true, validation_profile, period,
                                 validation_cycles, validation_seed)
            t_sim["s"] = time.perf_counter() - t0
            return out

        # the validation run does not depend on the fit: it is simulated in a worker thread
        # while this thread fits (XLA compiles and runs it outside the GIL), and the
        # validation step waits for it; the run is the same as simulated here
        extra.append((f"profile:{validation_profile}", _background().submit(simulate).result))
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
            source=source or "RunLog",
            on_inverse=_draw_validation_ahead if draw_ahead else None)
        if true is not None:
            try:
                tplant, _ = plant_of(log.meta, true)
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
        timings["validation_simulation"] = t_sim.get("s", 0.0)  # in its thread
    gains_truth = None
    truth = run.truth
    if true is not None:
        if run.gains is not None and _simulator_wrote(log.meta):
            gains_truth = _true_torque_scales(log.meta, true)
        elif run.gains is not None and log.meta.get("seed") is not None:
            notes.append("torque-gain truth not shown: the sidecar has a seed but does not "
                         "record hipsim's simulated sensors and plant (extra.sensors, "
                         "extra.plant), so hipsim's random stream would not be the log's")
        say("truth comparison")
        spec = run.fits[run.methods[0]].spec
        if not spec.nonlinear:
            plant, _ = plant_of(log.meta, true)
            if plant.friction_law == "lugre":
                notes.append("structural values not computed: the plant's LuGre friction has "
                             "no Params torque")
            else:
                nom = ident.default_params() if nominal is None else nominal
                data = run.data
                tau_pm = predict_torque_chunked(model_params(plant), data.q, data.qd,
                                                data.qdd, data.load)
                structural = identify(data._replace(tau=tau_pm), LeastSquares(), spec=spec,
                                      nominal=nom).theta
                truth = {m: truth_rows(run.fits[m], true, structural) for m in run.methods}
    config = dict(run.config)
    for key in ("torque_timing", "load_timing"):  # as the log states them (docs/log-format.md)
        config.setdefault(key, log.meta.get(key))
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


# --------------------------------------------------------------------------------- words

_FIELD_WORDS = {
    "platform_inertia": ("platform inertia I_{ax} (mean of the two platforms)", ("xx", "yy", "zz")),
    "lever_inertia": ("lever inertia I_{ax}", ("xx", "yy", "zz")),
    "slider_mass": ("slider mass", None),
    "lever_mass": ("lever mass", None),
    "screw_inertia": ("rotor + lead-screw inertia", None),
    "lever_I_t": ("lever transverse inertia (I_xx + I_yy)/2", None),
    "lever_dI": ("lever inertia difference (I_xx - I_yy)/2", None),
    "c_F": ("eq. 16 load coefficient c_F = r_h mu_h + r_t mu_t", None),
    "c_0": ("eq. 16 constant moment c_0 = r_t mu_t m_m g", None),
    "screw_coulomb": ("screw {i} Coulomb friction (slider's folded in)", None),
    "screw_viscous": ("screw {i} viscous friction (slider's folded in)", None),
    "slider_coulomb": ("slider {i} Coulomb friction", None),
    "slider_viscous": ("slider {i} viscous friction", None),
    "screw_stribeck": ("screw {i} Stribeck excess", None),
    "screw_stribeck_velocity": ("Stribeck velocity (all screws)", None),
    "screw_width": ("smooth-sign width (all screws)", None),
    "hip_mu": ("hip-joint friction factor", None),
    "thrust_mu": ("thrust-bearing friction factor", None),
}
WELL_DETERMINED_REL_STD = 0.05
"""A quantity is *well determined* when its std is at most 5 % of its value (its 95 % interval
within about +-10 %)."""


def _coord_words(name: str) -> str:
    """One coordinate name (``field`` or ``field[i]``) in words."""
    field, idx = (name.split("[")[0], None)
    if "[" in name:
        idx = int(name.split("[")[1].rstrip("]"))
    words, axes = _FIELD_WORDS.get(field, (field.replace("_", " "), None))
    if idx is not None and axes is not None:
        return words.replace("{ax}", axes[idx])
    if idx is not None:
        return words.replace("{i}", str(idx + 1))
    return words


def quantity_labels(fit) -> list[tuple[str, str, str]]:
    """(words, combination, unit) of each fitted quantity of a FitResult, in order.

    ``combination`` is what the data determine: the base coordinate plus what is lumped into
    it (from :class:`ident.fit.identifiability.IdentifiabilityReport`), e.g.
    ``slider_mass + 0.5*lever_mass``; a base coordinate with lumped terms is named as a
    combination ("slider mass + 0.5 lever mass"), never as the single parameter.
    """
    rep = fit.report
    out = []
    for k, name in enumerate(fit.names):
        desc = fit.descriptions[k]
        combo = desc.split(" [")[0].strip()
        if k < rep.rank:
            b = rep.base[k]
            terms = [(rep.lumping[k, m], rep.names[d]) for m, d in enumerate(rep.dependent)
                     if rep.lumping[k, m] != 0.0]
            words = _coord_words(rep.names[b])
            if terms:
                words += "".join(f" {'-' if c < 0 else '+'} {abs(c):.4g} x {_coord_words(n)}"
                                 for c, n in terms)
                if rep.names[b] == "lever_I_t":
                    words = "lever transverse inertia combination: " + words
        else:
            words = _coord_words(name)
        out.append((words, combo, fit.units[k]))
    return out


def _md_cell(text: str) -> str:
    return str(text).replace("|", "\\|")


def _nominal_text(x: float) -> str:
    return "not given by the paper" if x == 0 else f"{x:.6g}"


def _weak_reason(fit, k: int) -> str:
    """Why quantity k of ``fit`` is poorly determined, with the numbers."""
    rep = fit.report
    why = []
    cov = np.asarray(fit.cov)
    sd = np.sqrt(np.clip(np.diag(cov), 0, None))
    with np.errstate(divide="ignore", invalid="ignore"):
        corr = cov[k] / (sd[k] * sd)
    corr[k] = 0.0
    corr = np.where(np.isfinite(corr), corr, 0.0)
    j = int(np.argmax(np.abs(corr))) if corr.size > 1 else None
    if k < rep.rank:
        b = rep.base[k]
        sigma = float(np.mean(np.asarray(fit.residuals.sigma)))
        why.append(f"a change as large as its nominal size moves the torque by only "
                   f"{1e3 * float(rep.column_rms[b]):.3g} mN m RMS against "
                   f"{1e3 * sigma:.3g} mN m of residual noise")
    if j is not None and abs(corr[j]) >= 0.9:
        why.append(f"correlated with {fit.names[j]} (r = {corr[j]:+.2f})")
    return "; ".join(why) if why else "weakly excited by this motion"


def headline_lines(run) -> list[str]:
    """The opening lines of report.md: what, held-out NRMS, well-determined count, the weak."""
    from ident.fit.codes import IdentCode

    m0 = run.methods[0]
    fit = run.fits[m0]
    labels = quantity_labels(fit)
    n = len(fit.names)
    well = [k for k in range(n) if np.isfinite(fit.rel_std[k])
            and fit.rel_std[k] <= WELL_DETERMINED_REL_STD]
    weak = [k for k in range(n) if k not in well]
    what = (f"the inverse dynamic model ({n} quantities: inertias, the eq. 16 load terms and "
            f"the screw friction; method `{m0}`) from {run.config['log_cycles']} cycle(s) of "
            f"`{Path(run.config['source']).name}`")
    rr = run.reversal
    if rr is not None and getattr(rr, "oe", None) is not None:
        held = tuple(getattr(rr.oe, "held", ()) or ())
        what += (f", then the {rr.structure} friction at the screw reversals by output error "
                 f"({len(rr.oe.names)} quantities"
                 + (f", {len(held)} held at its start by the Fisher test: {', '.join(held)}"
                    if held else "") + "; section 'Friction at the reversals')")
    lines = [f"**Identified** {what}; fit {fit.code.name}."]
    held = [v for v in run.validation[m0] if v.name == "held-out"]
    if held:
        v = held[0]
        txt = (f"**Held-out torque NRMS {100 * v.nrms_total:.2f} %** on "
               f"{run.config['holdout_cycles']} cycle(s) the fit did not see "
               f"({_fmt_pct(v.nrms_moving)} away from the reversals)")
        if rr is not None and rr.validation:
            vo = rr.validation.get(rr.structure)
            if vo is not None:
                txt += (f"; simulated in closed loop with the output-error friction "
                        f"{100 * vo.nrms_total:.2f} %")
        lines.append(txt + ".")
    else:
        lines.append("No held-out cycles: the NRMS below is on the fitted data only.")
    lines.append(f"**{len(well)} of {n} quantities well determined** (std at most "
                 f"{100 * WELL_DETERMINED_REL_STD:g} % of the value).")
    if weak:
        items = []
        for k in weak:
            rs = fit.rel_std[k]
            rs_txt = f"rel std {100 * rs:.3g} %" if np.isfinite(rs) else "no finite std"
            items.append(f"{labels[k][0]} (`{labels[k][1]}`, {rs_txt}: {_weak_reason(fit, k)})")
        lines.append("**Weak:** " + "; ".join(items) + ".")
    if fit.report.dependent:
        lines.append(f"**Not identifiable** from torque data (held at their nominal values): "
                     f"{', '.join(fit.report.dependent_names)} (section 'Fits').")
    if fit.code == IdentCode.NONPHYSICAL:
        lines.append("**The fit is NONPHYSICAL and was not exported** (section 'Fits').")
    tt, lt = run.config.get("torque_timing"), run.config.get("load_timing")
    lines.append(f"Timing used: torques `{tt or 'not stated'}`, load `{lt or 'not stated'}` "
                 "(the log's `torque_timing` / `load_timing`, docs/log-format.md).")
    return lines


def estimate_table(fit, truth_rows_=None) -> list[str]:
    """The Markdown estimate table of a fit (with the truth columns when given)."""
    labels = quantity_labels(fit)
    head = "| quantity | identified coordinate | unit | estimate | std | rel std | 95 % interval |"
    sep = "|---|---|---|---|---|---|---|"
    if truth_rows_ is None:
        head += " nominal |"
        sep += "---|"
    else:
        head += " truth | error | in 95 % CI | structural |"
        sep += "---|---|---|---|"
    lines = [head, sep]
    for k in range(len(fit.names)):
        words, combo, unit = labels[k]
        lo, hi = fit.ci95[k]
        rs = fit.rel_std[k]
        row = (f"| {_md_cell(words)} | `{_md_cell(combo)}` | {unit} | {fit.theta[k]:.6g} | "
               f"{fit.std[k]:.3g} | {100 * rs:.2f} % | [{lo:.6g}, {hi:.6g}] |"
               if np.isfinite(rs) else
               f"| {_md_cell(words)} | `{_md_cell(combo)}` | {unit} | {fit.theta[k]:.6g} | "
               f"{fit.std[k]:.3g} | n/a | [{lo:.6g}, {hi:.6g}] |")
        if truth_rows_ is None:
            row += f" {_nominal_text(float(fit.nominal[k]))} |"
        else:
            r = truth_rows_[k]
            err = f"{r.error_pct:+.2f} %" if np.isfinite(r.error_pct) else "n/a"
            st = f"{r.structural:.6g}" if np.isfinite(r.structural) else "n/a"
            row += (f" {r.truth:.6g} | {err} | {'yes' if r.inside_ci95 else 'no'} | "
                    f"{st} |")
        lines.append(row)
    return lines


def _fit_section(fit) -> list[str]:
    """A fit in Markdown: result line, residuals, estimate table, identifiability in words."""
    rs = fit.residuals
    rep = fit.report
    lines = [f"Result: **{fit.code.name}** ({fit.message}).", "",
             f"{fit.n_samples} samples; {len(fit.names)} fitted quantities; rank {rep.rank} of "
             f"{len(rep.names)} linear coordinates; condition number of the scaled base "
             f"regressor {fit.condition_number:.3g}; iterations {fit.iterations}.", "",
             "| residual | screw 1 | screw 2 | screw 3 | total |", "|---|---|---|---|---|",
             "| RMS [N mm] | " + " | ".join(f"{1e3 * x:.3f}" for x in rs.rms) + " | |",
             "| NRMS | " + " | ".join(f"{100 * x:.2f} %" for x in rs.nrms)
             + f" | {100 * rs.nrms_total:.2f} % |", ""]
    lines += estimate_table(fit) + [""]
    lines += ["'identified coordinate' is what the torque data determine: a base coordinate plus "
              "the coordinates lumped into it (ident.fit.identifiability); 'nominal' is the "
              "same combination at the paper's Tables 1-2 (friction: not given by the paper).",
              ""]
    if rep.null_descriptions:
        lines += ["Not identifiable from these data (held at their nominal values):", ""]
        lines += [f"- {_md_cell(d)}" for d in rep.null_descriptions] + [""]
    if rep.weak:
        lines += [f"Weakly excited directions (s/s_max < {rep.weak_rtol:.0e}):", ""]
        lines += [f"- {_md_cell(d)}" for d in rep.weak] + [""]
    if rep.notes:
        lines += ["Structural notes:", ""] + [f"- {_md_cell(d)}" for d in rep.notes] + [""]
    s = rep.singular_values
    lines += ["Singular values / s_max: " + ", ".join(f"{x / s[0]:.2e}" for x in s) + ".", ""]
    return lines


def _checks_section(checks) -> list[str]:
    """The log's consistency checks (``IdentifyRun.checks``) as Markdown, or nothing."""
    if not checks:
        return []
    lines = ["## Consistency checks of the log", ""]
    tm = checks.get("timing") or {}
    if tm:
        lines.append(f"Torque timing used: `{tm.get('torque_timing')}`; load timing used: "
                     f"`{tm.get('load_timing')}` (docs/log-format.md).")
        nrms = tm.get("nrms") or {}
        if nrms:
            lines += ["", "| torque timing | fit NRMS | |", "|---|---|---|"]
            for timing, v in nrms.items():
                mark = "stated" if timing == tm.get("stated", tm.get("torque_timing")) else ""
                lines.append(f"| {timing} | {100 * float(v):.3f} % | {mark} |")
            if tm.get("worse_by") is not None:
                lines += ["", f"The stated timing's residual sum of squares is "
                          f"{100 * float(tm['worse_by']):+.2f} % against the other's."]
        if tm.get("warning"):
            lines += ["", f"**Warning:** {tm['warning']}"]
        lines.append("")
    att = checks.get("attitude") or {}
    if att:
        lines += ["Measured attitude against the screw angles (slider heights from the screw "
                  "angles and from the inverse kinematics of each platform's attitude): "
                  + ("consistent" if att.get("ok") else "INCONSISTENT")
                  + f" ({att.get('n_checked')} samples checked).", "",
                  "| attitude of | RMS disagreement screw 1, 2, 3 [mm] | median offset screw 1, "
                  "2, 3 [mm] |", "|---|---|---|"]
        rms = np.asarray(att.get("rms_mm", []), dtype=float).reshape(-1, 3)
        off = np.asarray(att.get("offset_mm", []), dtype=float).reshape(-1, 3)
        for j in range(min(len(rms), len(off))):
            lines.append(f"| platform {j + 1} | " + ", ".join(f"{x:.3g}" for x in rms[j])
                         + " | " + ", ".join(f"{x:+.3g}" for x in off[j]) + " |")
        if att.get("message"):
            lines += ["", str(att["message"])]
        lines.append("")
    return lines


def _cutoff_table(choice) -> list[str]:
    lines = ["| cutoff [Hz] | CV RMS screw 1 [mN m] | screw 2 | screw 3 | CV NRMS | samples | |",
             "|---|---|---|---|---|---|---|"]
    for k, fc in enumerate(choice.candidates):
        mark = "chosen" if fc == choice.cutoff_hz else ""
        lines.append(f"| {fc:g} | " + " | ".join(f"{1e3 * v:.2f}" for v in choice.cv_rms[k])
                     + f" | {100 * choice.cv_nrms[k]:.3f} % | {int(choice.n_samples[k])} | "
                     f"{mark} |")
    return lines


def _report(run: IdentifyRun, exports: dict) -> str:
    from ident.fit.codes import IdentCode

    lines = ["# hipsim identify", ""]
    lines += [f"- {h}" for h in headline_lines(run)] + [""]
    c = run.config
    lines += ["| input | value |", "|---|---|",
              f"| log | `{c['source']}` (content hash {c['log_content_hash'][:16]}..., "
              f"{c['log_cycles']} cycles) |",
              f"| torque timing / load timing | {c.get('torque_timing') or 'not stated'} / "
              f"{c.get('load_timing') or 'not stated'} |",
              f"| inverse model | `{c['model']}` |",
              f"| derivatives | {c['derivatives']} at {c['cutoff_hz']:g} Hz |",
              f"| held-out cycles | {c['holdout_cycles']} |",
              f"| fitted samples | {c['n_fit_samples']} |", ""]
    notes = list(run.notes)
    edge = run.cutoff.note() if run.cutoff is not None and hasattr(run.cutoff, "note") else None
    if edge:
        notes.append(edge)
    if notes:
        lines += ["## Notes", ""] + [f"- {n}" for n in notes] + [""]
    lines += _checks_section(getattr(run, "checks", None))
    if run.cutoff is not None:
        lines += ["## Derivative cutoff (cross-validation)", "",
                  f"{run.cutoff.folds}; samples as fitted (every screw faster than "
                  f"{c['min_screw_speed_rad_s']:g} rad/s). `ident.workflow.cutoff` "
                  "explains the trade-off." + (f" **{edge}.**" if edge else ""), ""]
        lines += _cutoff_table(run.cutoff) + [""]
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
            lines += ["| motor | scale | std | truth (the simulator's draw for the log's seed) |",
                      "|---|---|---|---|"]
            lines += [f"| {i + 1} | {g.scale[i]:.5f} | {g.std[i]:.5f} | "
                      f"{run.gains_truth[i]:.5f} |" for i in range(3)]
        lines.append("")
    fit0 = run.fits[run.methods[0]]
    labels0 = quantity_labels(fit0)
    if run.sensitivity is not None and run.sensitivity["cutoffs_hz"]:
        sv = run.sensitivity
        cols = " | ".join(f"at {x:g} Hz" for x in sv["cutoffs_hz"])
        lines += ["## Sensitivity to the derivative cutoff", "",
                  f"{run.methods[0]} refitted at the neighbouring candidate cutoffs (change of "
                  f"each estimate in %, against its std in % at {sv['chosen_hz']:g} Hz). A "
                  "shift larger than the std is processing error the interval does not "
                  "contain.", "", f"| quantity | identified coordinate | {cols} | std | "
                  "max shift / std |", "|---|---|" + "---|" * (len(sv["cutoffs_hz"]) + 2)]
        for k, n in enumerate(fit0.names):
            vals = " | ".join(f"{v:+.2f} %" for v in sv["shift_pct"][n])
            lines.append(f"| {_md_cell(labels0[k][0])} | `{_md_cell(labels0[k][1])}` | {vals} "
                         f"| {sv['std_pct'][k]:.2f} % | {sv['max_shift_over_std'][k]:.2f} |")
        lines.append("")
    lines += ["## Validation (NRMS per screw)", "",
              f"'moving': samples with every screw faster than "
              f"{c['reversal_speed_rad_s']:g} rad/s (no velocity reversal). "
              "`validation.png` shows the torques, the residuals and one reversal per screw.",
              "", "| method | set | N | NRMS screw 1, 2, 3 | total | NRMS moving | moving share |",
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
                  "truth: the true parameters the log's sidecar carries (`true_params`), "
                  "mapped into the fitted structure (slider friction folded into the screw "
                  "terms); structural: the fitted structure's noise-free limit on the same "
                  "motion (estimate - structural = data error, structural - truth = "
                  "model-structure error).", ""]
        for m in run.methods:
            rows = run.truth[m]
            inside = sum(r.inside_ci95 for r in rows)
            lines += [f"### {m} ({inside} of {len(rows)} truths inside the 95 % interval)", ""]
            lines += estimate_table(run.fits[m], rows) + [""]
    lines += ["## Fits", ""]
    for m in run.methods:
        f = run.fits[m]
        lines += [f"### {m}", "", f"export: {exports[m]}", ""] + _fit_section(f)
        if f.code == IdentCode.NONPHYSICAL:
            lines += ["This fit is NONPHYSICAL and is not exported (ident.export refuses it). "
                      "Try `--prior-rel-std 0.5`, a higher `--min-screw-speed`, another method, or "
                      "data that excite the weak directions.", ""]
    return "\n".join(lines) + "\n"


def _screw_rates(run: IdentifyRun):
    """(t (N,) [s], screw rates (N, 3) [rad/s]) of the run's log, or None (not a readable file).

    For the reversal zoom of ``validation.png``: a reversal is a sign change of a screw rate.
    """
    from ident.logs.runlog import read_log

    src = Path(str(run.config.get("source", "")))
    if not src.is_file():
        return None
    try:
        log = read_log(src)
    except (ValueError, OSError):
        return None
    t = np.asarray(log.t, dtype=np.float64)
    # 5 ms centred differences: the encoder's quantisation does not make false sign changes
    k = max(1, int(round(0.005 * float(log.sample_rate))))
    th = np.asarray(log.theta, dtype=np.float64)
    rate = np.zeros_like(th)
    rate[k:-k] = (th[2 * k:] - th[:-2 * k]) / (t[2 * k:] - t[:-2 * k])[:, None]
    return t, rate


def _reversal_zoom(v, i: int, rates, half_s: float = 0.06):
    """(t0, label) of the zoom on screw i: its worst reversal in set ``v`` (largest |residual|
    within ``half_s`` of a sign change of its rate), else the largest residual."""
    r = np.abs(v.measured[:, i] - v.predicted[:, i])
    if rates is not None:
        t, rate = rates
        inside = (t >= v.t[0]) & (t <= v.t[-1])
        s = np.sign(rate[inside, i])
        ti = t[inside]
        flips = ti[1:][(s[1:] * s[:-1] < 0)]
        if flips.size:
            worst = max(flips, key=lambda tf: float(np.max(r[np.abs(v.t - tf) <= half_s],
                                                           initial=0.0)))
            return float(worst), "worst reversal"
    return float(v.t[int(np.argmax(r))]), "largest residual (no rate in the log)"


_AHEAD: dict = {}  # id(validation sets) -> (those sets, Future of validation.png's bytes)


def _draw_validation_ahead(run: IdentifyRun) -> None:
    """Draw ``validation.png`` of ``run`` (the inverse model, before the output error) in the
    worker thread, while the output error computes: the figure shows the inverse model's
    validation sets only, which the final run keeps as they are. :func:`write_identify_run`
    takes the bytes when its run holds the same sets, before it draws anything else (so no
    two threads draw at once). Only in a process that compiles (its output error waits for
    compiles, which leave the GIL and a core free): where every program came from the cache
    the output error computes on both cores, and a warm 20-cycle pipeline took 4.6 s in it
    with the drawing beside it against 2.7 s without, for 0.9 s saved on the figures."""
    import io

    from ident.core.aot import compiling_here

    if not compiling_here():
        return

    def draw() -> bytes:
        buf = io.BytesIO()
        _plot(run, buf)
        return buf.getvalue()

    _AHEAD.clear()  # one figure ahead at most: the next write takes it or none does
    _AHEAD[id(run.validation)] = (run.validation, _background().submit(draw))


def _drawn_ahead(run: IdentifyRun) -> bytes | None:
    got = _AHEAD.pop(id(run.validation), None)
    if got is None or got[0] is not run.validation:
        return None
    try:
        return got[1].result()
    except Exception:  # noqa: BLE001  (drawn again here, where an error is reported)
        return None


def _plot(run: IdentifyRun, path) -> None:
    """validation.png: per screw the measured and predicted torque of each validation set,
    the residual beneath it, and a zoom of +-60 ms on one reversal of the held-out set."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    m0 = run.methods[0]
    sets = run.validation[m0]
    if not sets:
        fig = Figure(figsize=(6, 2))
        FigureCanvasAgg(fig)
        ax = fig.subplots()
        ax.text(0.5, 0.5, "no validation data", ha="center", va="center")
        ax.set_axis_off()
        fig.savefig(path, dpi=80)
        return
    rates = _screw_rates(run)
    half = 0.06
    ncol = len(sets) + 1
    width, height = 5.2 * ncol, 12.5
    fig = Figure(figsize=(width, height))
    FigureCanvasAgg(fig)
    # a fixed layout, margins in inches (constrained_layout took 0.7 s of this figure's
    # 1.5 s: it measures every tick label of the 36 axes, twice): per screw a group of the
    # torque and its residual, the groups apart by a title and a row of tick labels; below
    # the last residuals the x label, then the legend's rows (two entries a row)
    rows = -(-(1 + len(run.methods)) // 2)
    outer = fig.add_gridspec(3, ncol, left=0.8 / width, right=1 - 0.15 / width,
                             top=1 - 0.6 / height, bottom=(0.65 + 0.15 * rows) / height,
                             wspace=0.22, hspace=0.16)
    axes = np.empty((6, ncol), dtype=object)
    for i in range(3):
        for j in range(ncol):
            inner = outer[i, j].subgridspec(2, 1, height_ratios=[3, 1.6], hspace=0.08)
            axes[2 * i, j] = fig.add_subplot(inner[0])
            axes[2 * i + 1, j] = fig.add_subplot(inner[1])
    colors = {m: f"C{k}" for k, m in enumerate(run.methods)}
    for j, v in enumerate(sets + [sets[0]]):
        zoom = j == len(sets)
        for i in range(3):
            top, bot = axes[2 * i, j], axes[2 * i + 1, j]
            sel = slice(None)
            if zoom:
                t0, label = _reversal_zoom(v, i, rates, half)
                sel = np.abs(v.t - t0) <= half
            top.plot(v.t[sel], 1e3 * v.measured[sel, i], lw=1.8, color="0.65", label="measured")
            for m in run.methods:
                vm = next(x for x in run.validation[m] if x.name == v.name)
                top.plot(vm.t[sel], 1e3 * vm.predicted[sel, i], lw=0.9, color=colors[m],
                         label=f"{m} (NRMS {100 * vm.nrms_total:.2f} % over the screws)")
                bot.plot(vm.t[sel], 1e3 * (vm.measured[sel, i] - vm.predicted[sel, i]), lw=0.7,
                         color=colors[m])
            bot.axhline(0.0, color="0.5", lw=0.6)
            top.set_ylabel(f"tau{i + 1} [N mm]")
            bot.set_ylabel("residual [N mm]")
            top.tick_params(labelbottom=False)
            title = (f"zoom +-{1e3 * half:.0f} ms, {v.name}: screw {i + 1}, {label}" if zoom
                     else f"{v.name}: screw {i + 1} (NRMS {100 * v.nrms[i]:.1f} %, {m0})")
            top.set_title(title, fontsize=9)
            # the legend goes outside the data, below the residual panel of each column
            if i == 2:
                handles, labels = top.get_legend_handles_labels()
                bot.legend(handles, labels, fontsize=7, loc="upper center",
                           bbox_to_anchor=(0.5, -0.45), ncol=2, frameon=False)
        axes[5, j].set_xlabel("t [s]")
    fig.suptitle(f"Measured and predicted motor torque, residual = measured - predicted "
                 f"(main method {m0})", fontsize=11, y=1 - 0.12 / height)
    fig.savefig(path, dpi=90)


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
        ahead = _drawn_ahead(run)  # first: the worker's drawing ends before any other starts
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
        if ahead is not None:
            (tmp / "validation.png").write_bytes(ahead)
        else:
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
