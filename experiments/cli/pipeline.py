"""The main job: generate -> identify -> export -> compare -> report, in one run directory.

Each stage calls the library (:func:`ctrl.rig.generate_log`, the identification, the
feedforward export, :func:`ctrl.compare.run_comparison`) and the report writers; the run
directory is built beside the target and renamed into place (:mod:`experiments.cli.rundir`).

Layout of ``RUN_DIR``::

    pipeline.json        frozen configuration, timings, software version
    report.md            headline numbers first, then every table
    data/                the synthetic log (hipsim generate): log.csv, log.json, config.json
    identify/            hipsim identify: params.json (first method), fit_<method>.json, ...
    feedforward.csv      predicted motor torques over one cycle of the control profile
    compare/             hipsim compare: comparison.csv/json, tracking_error.png, torque.png
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from experiments.cli.config import PipelineConfig, config_to_dict, preflight
from experiments.cli.rundir import build_run_dir, check_run_dir

__all__ = ["SCHEMA", "run_pipeline", "check_target"]

SCHEMA = "hipsim.pipeline/1"


def check_target(out: Path, force: bool) -> None:
    """Refuse an existing ``out`` unless ``force`` and it is empty or a previous pipeline run."""
    check_run_dir(out, force, "pipeline.json", SCHEMA, "hipsim pipeline")


def _stage_label(label: str, say: Callable[[str], None], warm: Callable[[], None]) -> None:
    """An identification stage starts: mark it for the compile profile; say the long ones;
    at the output error, start the comparison's warm-up."""
    from ident.core.compile_profile import mark

    mark(f"identify: {label}")
    if label.startswith(("replay", "output error", "validation by")):
        say(f"      {label}")
    if label.startswith("output error"):
        warm()


def _warm_comparison(cfg: PipelineConfig, prefetch: bool = False) -> None:
    """Start the comparison's compile (:func:`ctrl.compare.warm_comparison`) in a warm-up
    thread of its own: its programs depend on the rig, the profile, the design's static part
    and the number of draws, all set by the configuration, not on the identified values (the
    nominal parameters stand in for them). Started at the output error, which in a first run
    waits for its own compiles, not at the start of the run: there, alternating cold runs
    gave 30.8-32.9 s against 29.5-31.5 s (the early compiles slow the generation and the
    inverse model down by more than they save). ``prefetch``: in a process whose programs
    so far all came from the cache, load the comparison's programs (``ident.core.aot``'s
    ``prefetch``) instead, while the identification's figures are drawn."""
    import ident
    from ctrl.compare import program_design, warm_comparison
    from ctrl.compare.variants import DEFAULT_VARIANTS
    from ctrl.rig.sensors import SensorConfig
    from ident.core.aot import warm_in_background

    c = cfg.control
    plant = _true_plant(cfg)
    profile = ident.builtin_profile(c.profile)
    nominal = ident.default_params()

    def job(programs):
        # the static part of the design the compare stage makes (design_gains with these
        # arguments); python-control (and with it pyplot) stays out of this thread
        design = program_design(bandwidth_hz=c.bandwidth_hz, damping=c.damping,
                                delay_samples=cfg.generate.delay)
        variants = tuple(DEFAULT_VARIANTS) + (("augmented-lugre-oracle",)
                                              if plant.friction_law == "lugre" else ())
        warm_comparison(nominal, plant, profile, n_cycles=c.cycles, seed=c.seed,
                        design=design, sensor_cfg=SensorConfig.default(),
                        n_draws=c.uncertainty_samples, variants=variants,
                        prefetch=prefetch, programs=programs)

    def design_job():
        from ctrl.control.gains import warm_design

        warm_design(nominal, prefetch=prefetch)
        job("mismatch")

    # the lanes' and the bank's programs are independent (two chains of 6-8 s of compiling
    # each in a cold run): one thread each; the gain design's and the mismatch's programs
    # (the first and the last the compare stage needs) in a third
    warm_in_background(job, "lanes", lane="warm-compare")
    warm_in_background(job, "bank", lane="warm-compare-bank")
    warm_in_background(design_job, lane="warm-design")


def run_pipeline(cfg: PipelineConfig, out, force: bool = False, source: str = "<defaults>",
                 say: Callable[[str], None] = print, progress: bool = False) -> dict:
    """Run every stage into ``out``; returns the summary dict also saved as pipeline.json.

    ``say`` gets the stage lines; ``progress`` draws the generation's cycle bar on stderr
    (the CLI passes True only when stderr is a terminal).

    Raises:
        ConfigError: the configuration fails the pre-flight checks (before any simulation).
        FileExistsError: ``out`` exists and ``force`` is False (or it is not a pipeline run).
    """
    import ident
    from ctrl.compare import (
        headline,
        load_identified,
        parameter_draws,
        run_comparison,
    )
    from ctrl.control.gains import design_gains
    from ctrl.rig.sensors import SensorConfig
    from experiments.cli.compare_report import write_comparison
    from experiments.cli.identify_report import identify_rig_log, write_identify_run
    from ident.core.compile_profile import mark
    from ident.core.runtime import import_in_background
    from ident.core.version import software_version
    from ident.fit.export import feedforward_table
    from ident.workflow.prepare import PrepConfig

    out = Path(out)
    check_target(out, force)
    preflight(cfg, source)
    # the identification's derivative filters need scipy.signal (0.8-1.1 s to import):
    # imported beside the generation's compiles instead of on the identification's path
    import_in_background("scipy.signal")
    (out.parent if str(out.parent) else Path(".")).mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}
    t_all = time.perf_counter()

    def fill(tmp: Path) -> tuple[dict, str]:
        # 1. the synthetic log of the simulated true rig
        t0 = time.perf_counter()
        mark("generate")
        say(f"[1/4] generate: {cfg.generate.cycles} cycles of {cfg.generate.profile!r} on the "
            f"simulated rig (friction law {cfg.generate.friction}, seed {cfg.generate.seed})")
        _generate(cfg, tmp / "data", progress)
        timings["generate_s"] = time.perf_counter() - t0

        # 2. identification (+ validation on held-out cycles and another profile)
        t0 = time.perf_counter()
        mark("identify")
        methods = cfg.identify.methods
        fc = cfg.identify.cutoff_hz
        fc_text = "a cross-validated cutoff" if fc == "auto" else f"{fc:g} Hz"
        say(f"[2/4] identify: model {cfg.identify.model}, methods {', '.join(methods)}, "
            f"derivatives "
            f"{cfg.identify.derivatives} at {fc_text}, "
            f"{cfg.identify.holdout_cycles} held-out cycles")
        warmed: list[bool] = []

        def warm_once(at_figures: bool = False):
            from ident.core.aot import compiling_here

            # once: compiled where this process compiles; in a warm process (everything so
            # far from the cache) only at the figures, loaded from the cache beside them
            # (their drawing keeps one core busy, the loading the other)
            if warmed or not (at_figures or compiling_here()):
                return
            warmed.append(True)
            _warm_comparison(cfg, prefetch=not compiling_here())

        ident_run = identify_rig_log(
            tmp / "data" / "log.csv", solvers=methods, prep=PrepConfig(
                derivatives=cfg.identify.derivatives, cutoff_hz=cfg.identify.cutoff_hz,
                holdout_cycles=cfg.identify.holdout_cycles,
                min_screw_speed=cfg.identify.min_screw_speed,
                reversal_guard_s=cfg.identify.reversal_guard_s,
                torque_gains=cfg.identify.torque_gains,
                torque_calibration_std=cfg.identify.torque_calibration_std),
            prior_rel_std=cfg.identify.prior_rel_std or None, structure=cfg.identify.model,
            progress=lambda label: _stage_label(label, say, warm_once), draw_ahead=True)
        # a fit without output error: the comparison compiles (or loads) beside the report
        warm_once(at_figures=True)
        mark("identify: writing the report and figures")
        status = write_identify_run(ident_run, tmp / "identify")
        if status.get("params") is not None:
            raise ValueError(f"identification with {methods[0]!r} gave no usable parameters "
                             f"(nothing to compare): {status['params']}")
        timings["identify_s"] = time.perf_counter() - t0

        # 3. export: parameters (written by identify) and the feedforward table
        t0 = time.perf_counter()
        mark("export")
        identified, record = load_identified(tmp / "identify" / "params.json")
        control_profile = ident.builtin_profile(cfg.control.profile)
        feedforward_table(identified, control_profile, cfg.export.feedforward_points,
                          tmp / "feedforward.csv")
        timings["export_s"] = time.perf_counter() - t0

        # 4. controller comparison on the simulated rig, with the uncertainty batch
        t0 = time.perf_counter()
        mark("compare")
        c = cfg.control
        say(f"[3/4] compare: every controller variant, {c.cycles} cycles of {c.profile!r}, "
            f"{c.uncertainty_samples} parameter draws for the uncertainty")
        plant = _true_plant(cfg)
        design = design_gains(identified, bandwidth_hz=c.bandwidth_hz, damping=c.damping,
                              delay_samples=cfg.generate.delay, profile=control_profile)
        if not design.stable:
            raise ValueError(f"[control] bandwidth_hz = {c.bandwidth_hz:g}: the gain design "
                             f"is not stable on the sampled loop:\n{design.summary()}")
        draws, why = parameter_draws(record, c.uncertainty_samples, c.seed, params=identified)
        if why:
            say(f"      {why}")
        from ctrl.compare.variants import DEFAULT_VARIANTS
        from experiments.cli.cmd_compare import identified_lugre

        variants = tuple(DEFAULT_VARIANTS)
        lugre = identified_lugre(tmp / "identify" / "params.json")
        if plant.friction_law == "lugre":  # the LuGre rig's own oracle, and the identified
            variants += ("augmented-lugre-oracle",)  # observer when identify fitted LuGre
            if lugre is not None:
                variants += ("augmented-lugre",)
        result = run_comparison(identified, plant, control_profile, n_cycles=c.cycles,
                                seed=c.seed, design=design, sensor_cfg=SensorConfig.default(),
                                cov_draws=draws, variants=variants,
                                identified_lugre=lugre if plant.friction_law == "lugre"
                                else None)
        write_comparison(result, tmp / "compare")
        head = headline(result)
        timings["compare_s"] = time.perf_counter() - t0
        timings["total_s"] = time.perf_counter() - t_all

        mark("report")
        say("[4/4] report")
        summary = {
            "schema": SCHEMA,
            "software_version": software_version(),
            "config": config_to_dict(cfg),
            "config_source": source,
            "timings_s": timings,
            "headline": {k: v for k, v in head.items() if k != "sentences"},
            "identification": _identification_summary(ident_run),
        }
        report = _report(cfg, summary, head, ident_run, result, design)
        (tmp / "report.md").write_text(report)
        (tmp / "pipeline.json").write_text(json.dumps(summary, indent=2, default=float) + "\n")
        return summary, report

    summary, report = build_run_dir(out, fill, lambda: check_target(out, force))
    say(f"wrote {out}/ (report.md first lines below)")
    for line in report.splitlines()[:12]:
        say("  " + line)
    return summary


def _true_plant(cfg: PipelineConfig):
    """The simulated true rig of the ``[generate]`` table (also the comparison's plant)."""
    import ident
    from ctrl.rig.true_rig import default_plant_config, default_true_params

    g = cfg.generate
    true = ident.load_params(g.true_params) if g.true_params else default_true_params()
    return default_plant_config(true, friction_law=g.friction, delay=g.delay)


def _generate(cfg: PipelineConfig, folder: Path, progress: bool = False):
    """Stage 1: the synthetic log of the simulated true rig, written into ``folder``."""
    import ident
    from ctrl.rig.generate import generate_log
    from ctrl.rig.sensors import SensorConfig
    from ctrl.rig.true_rig import default_collector
    from experiments.cli import cmd_generate

    g = cfg.generate
    warmup, fmt = 1, "csv"
    true_params = Path(g.true_params) if g.true_params else None
    profile = ident.builtin_profile(g.profile)  # a built-in in 1 s, a CSV at its period_s
    period = float(profile.period)
    plant = _true_plant(cfg)
    sensors = SensorConfig.ideal() if g.ideal_sensors else SensorConfig.default()
    collector = default_collector(profile)
    command = cmd_generate.command_line(
        profile=g.profile, period=period, cycles=g.cycles, seed=g.seed, friction=g.friction,
        delay=g.delay,
        ideal_sensors=g.ideal_sensors, true_params=true_params)
    with cmd_generate.cycle_progress(warmup + g.cycles, progress) as bar:
        log = generate_log(plant, sensors, profile, g.cycles, g.seed, skip_cycles=warmup,
                           collector=collector, progress=bar, notes=cmd_generate.NOTES,
                           extra={"generate": {"schema": cmd_generate.SCHEMA,
                                               "command": command}})
    config = cmd_generate.run_config(
        profile=g.profile, period=period, cycles=g.cycles, warmup_cycles=warmup, seed=g.seed,
        fmt=fmt, params_source=str(true_params or cmd_generate.TRUE_PARAMS_DEFAULT),
        plant=plant, sensors=sensors, ideal_sensors=g.ideal_sensors, collector=collector,
        command=command)
    folder.mkdir()
    cmd_generate.write_files(folder, log, config, fmt)
    return log


def _identification_summary(run) -> dict:
    out = {}
    for method, fit in run.fits.items():
        out[method] = {"code": fit.code.name, "message": fit.message,
                       "elapsed_s": float(fit.elapsed_s),
                       "nrms_fit": [float(x) for x in fit.residuals.nrms]}
    out["validation_nrms"] = _validation_nrms(run)
    rr = run.reversal
    if rr is not None:
        from experiments.cli.reversal_report import reversal_json

        out["reversal"] = reversal_json(rr)
    return out


def _validation_nrms(run) -> dict:
    """{method: {validation set: [NRMS per screw]}} from an IdentifyRun."""
    res = {}
    for method, sets in run.validation.items():
        res[method] = {v.name: [float(x) for x in v.nrms] for v in sets}
    return res


def identification_headline(ident_run) -> str:
    """One sentence: what was identified and how well (from identify/report.md's headline)."""
    from experiments.cli.identify_report import WELL_DETERMINED_REL_STD, quantity_labels

    m0 = ident_run.methods[0]
    fit = ident_run.fits[m0]
    n = len(fit.names)
    labels = quantity_labels(fit)
    weak = [labels[k][0] for k in range(n) if not (np.isfinite(fit.rel_std[k])
                                                   and fit.rel_std[k] <= WELL_DETERMINED_REL_STD)]
    held = [v for v in ident_run.validation[m0] if v.name == "held-out"]
    txt = (f"identification ({m0}, {fit.code.name}): {n - len(weak)} of {n} quantities well "
           f"determined (std at most {100 * WELL_DETERMINED_REL_STD:g} %)")
    if weak:
        txt += "; weak: " + ", ".join(weak)
    if held:
        txt += (f"; held-out torque NRMS {100 * held[0].nrms_total:.2f} % "
                f"({_pct3(held[0].nrms_moving)} away from the reversals)")
    rr = ident_run.reversal
    if rr is not None and rr.validation:
        v_inv = rr.validation.get("inverse model")
        v_oe = rr.validation.get(rr.structure)
        if v_oe is not None and v_inv is not None:
            txt += (f"; {rr.structure} friction at the reversals by output error "
                    f"({rr.oe.message}): held-out torque simulated in closed loop NRMS "
                    f"{100 * v_oe.nrms_total:.2f} % (the smooth inverse model alone "
                    f"{100 * v_inv.nrms_total:.2f} %), largest reversal error "
                    f"{max(v_oe.reversal_max_pct):.1f} % of the peak torque "
                    f"({max(v_inv.reversal_max_pct):.1f} %)")
    return txt


def _pct3(a) -> str:
    return ", ".join(f"{100 * x:.2f} %" for x in np.asarray(a))


def _report(cfg, summary, head, ident_run, result, design) -> str:
    from experiments.cli.compare_report import comparison_tables
    from experiments.cli.config import config_to_toml
    from experiments.cli.identify_report import estimate_table

    rms = head["rms_deg"]
    lines = ["# hipsim pipeline report", ""]
    lines += ["## Headline", ""]
    lines.append(f"- {identification_headline(ident_run)}")
    for s in head["sentences"]:
        lines.append(f"- {s}")
    lines += ["- RMS attitude error [deg]: "
              + ", ".join(f"{k} {v:.4g}" for k, v in rms.items())]
    t = summary["timings_s"]
    lines += [f"- wall time: {t['total_s']:.1f} s (generate {t['generate_s']:.1f}, identify "
              f"{t['identify_s']:.1f}, export {t['export_s']:.1f}, compare {t['compare_s']:.1f})",
              ""]
    rr = ident_run.reversal
    lines += ["## Identification", ""]
    if rr is not None and rr.oe is not None:
        lines += [f"Friction structure `{rr.structure}`: the inverse model below (torques "
                  "divided by the replayed gains), then output error at the reversals; "
                  "`identify/report.md` has the table, `identify/reversals.png` and "
                  "`identify/friction.png` the figures.", ""]
    for method, fit in ident_run.fits.items():
        lines += [f"### {method}: {fit.code.name}", ""] + estimate_table(fit) + [""]
    lines += ["| method | validation set | NRMS screw 1 | screw 2 | screw 3 |",
              "|---|---|---|---|---|"]
    for method, sets in _validation_nrms(ident_run).items():
        for name, nrms in sets.items():
            lines.append(f"| {method} | {name} | "
                         + " | ".join(f"{100 * x:.2f} %" for x in nrms) + " |")
    lines += ["", "Details, identifiability in words and the truth comparison: "
              "`identify/report.md`.", ""]
    lines += ["## Controller comparison", "", "Gains (the same for every variant):", "",
              "```", design.summary(), "```", ""]
    lines += [ln.replace("## ", "### ", 1) if ln.startswith("## ") else ln
              for ln in comparison_tables(result)] + [""]
    lines += ["Figures: `compare/tracking_error.png`, `compare/torque.png`; identification "
              "validation: `identify/validation.png`; `compare/report.md` has the tables.", ""]
    lines += ["## Configuration", "", "(`hipsim pipeline --config` reads this back.)", "",
              "```toml", config_to_toml(cfg).rstrip(), "```", ""]
    return "\n".join(lines)
