"""The main job: generate -> identify -> export -> compare -> report, in one run directory.

Each stage is a thin call into the library or another experiment module; this module only
wires them, saves the frozen configuration beside the outputs and writes the report. The run
directory is built under a temporary name beside the target and renamed into place at the
end, so an interrupted run never leaves a half-written directory; an existing run is
replaced only with ``force`` (and only if it is a pipeline run).

Layout of ``RUN_DIR``::

    pipeline.json        frozen configuration, timings, software version
    report.md            headline numbers first, then every table
    data/                the synthetic log (hipsim generate): log.csv, log.json, config.json
    identify/            hipsim identify: params.json (first method), fit_<method>.json, ...
    feedforward.csv      predicted motor torques over one cycle of the control profile
    compare/             hipsim compare: comparison.csv/json, tracking_error.png, torque.png
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from pathlib import Path

from experiments.cli.config import PipelineConfig, config_to_dict, preflight
from experiments.cli.rundir import build_run_dir, check_run_dir

__all__ = ["SCHEMA", "run_pipeline", "check_target"]

SCHEMA = "hipsim.pipeline/1"


def check_target(out: Path, force: bool) -> None:
    """Refuse an existing ``out`` unless ``force`` and it is empty or a previous pipeline run."""
    check_run_dir(out, force, "pipeline.json", SCHEMA, "hipsim pipeline")


def _generate_args(cfg: PipelineConfig, out: Path) -> argparse.Namespace:
    from experiments.cli.main import cmd_generate

    g = cfg.generate
    argv = ["--profile", g.profile, "--cycles", str(g.cycles), "--seed", str(g.seed),
            "--friction", g.friction, "--delay", str(g.delay), "--out", str(out)]
    if g.ideal_sensors:
        argv.append("--ideal-sensors")
    if g.true_params:
        argv += ["--true-params", g.true_params]
    parser = argparse.ArgumentParser(prog="hipsim generate")
    cmd_generate.add_arguments(parser)
    return parser.parse_args(argv)


def _software_version() -> str:
    from ident.core.version import software_version

    return software_version()


def run_pipeline(cfg: PipelineConfig, out, force: bool = False, source: str = "<defaults>",
                 say: Callable[[str], None] = print) -> dict:
    """Run every stage into ``out``; returns the summary dict also saved as pipeline.json.

    Raises:
        ConfigError: the configuration fails the pre-flight checks (before any simulation).
        FileExistsError: ``out`` exists and ``force`` is False (or it is not a pipeline run).
    """
    import ident
    from ctrl.compare.comparison import headline, run_comparison, write_comparison
    from ctrl.control.gains import design_gains
    from ctrl.rig.sensors import SensorConfig
    from ctrl.rig.true_rig import default_plant_config, default_true_params
    from experiments.cli.cmd_compare import format_result, load_identified, parameter_draws
    from experiments.cli.identify_run import identify_dataset, write_identify_run
    from experiments.cli.main import cmd_generate
    from ident.fit.export import feedforward_table

    out = Path(out)
    check_target(out, force)
    preflight(cfg, source)
    (out.parent if str(out.parent) else Path(".")).mkdir(parents=True, exist_ok=True)
    timings: dict[str, float] = {}
    t_all = time.perf_counter()

    def fill(tmp: Path) -> tuple[dict, str]:
        # 1. the synthetic log of the simulated true rig
        t0 = time.perf_counter()
        say(f"[1/4] generate: {cfg.generate.cycles} cycles of {cfg.generate.profile!r} on the "
            f"simulated rig (friction law {cfg.generate.friction}, seed {cfg.generate.seed})")
        _, log, _ = cmd_generate.generate(_generate_args(cfg, tmp / "data"), progress=True)
        timings["generate_s"] = time.perf_counter() - t0

        # 2. identification (+ validation on held-out cycles and another profile)
        t0 = time.perf_counter()
        methods = cfg.identify.methods
        fc = cfg.identify.cutoff_hz
        fc_text = "a cross-validated cutoff" if fc == "auto" else f"{fc:g} Hz"
        say(f"[2/4] identify: methods {', '.join(methods)}, derivatives "
            f"{cfg.identify.derivatives} at {fc_text}, "
            f"{cfg.identify.holdout_cycles} held-out cycles")
        ident_run = identify_dataset(
            tmp / "data" / "log.csv", methods=methods, derivatives=cfg.identify.derivatives,
            cutoff_hz=cfg.identify.cutoff_hz, holdout_cycles=cfg.identify.holdout_cycles,
            prior_rel_std=cfg.identify.prior_rel_std or None,
            min_screw_speed=cfg.identify.min_screw_speed,
            reversal_guard_s=cfg.identify.reversal_guard_s,
            torque_gains=cfg.identify.torque_gains,
            torque_calibration_std=cfg.identify.torque_calibration_std)
        status = write_identify_run(ident_run, tmp / "identify")
        if status.get("params") is not None:
            raise ValueError(f"identification with {methods[0]!r} gave no usable parameters "
                             f"(nothing to compare): {status['params']}")
        timings["identify_s"] = time.perf_counter() - t0

        # 3. export: parameters (written by identify) and the feedforward table
        t0 = time.perf_counter()
        identified, record = load_identified(tmp / "identify" / "params.json")
        control_profile = ident.builtin_profile(cfg.control.profile)
        feedforward_table(identified, control_profile, cfg.export.feedforward_points,
                          tmp / "feedforward.csv")
        timings["export_s"] = time.perf_counter() - t0

        # 4. controller comparison on the simulated rig, with the uncertainty batch
        t0 = time.perf_counter()
        c = cfg.control
        say(f"[3/4] compare: every controller variant, {c.cycles} cycles of {c.profile!r}, "
            f"{c.uncertainty_samples} parameter draws for the uncertainty")
        true = (ident.load_params(cfg.generate.true_params) if cfg.generate.true_params
                else default_true_params())
        plant = default_plant_config(true, friction_law=cfg.generate.friction,
                                     delay=cfg.generate.delay)
        design = design_gains(identified, bandwidth_hz=c.bandwidth_hz, damping=c.damping,
                              delay_samples=cfg.generate.delay, profile=control_profile)
        if not design.stable:
            raise ValueError(f"[control] bandwidth_hz = {c.bandwidth_hz:g}: the gain design "
                             f"is not stable on the sampled loop:\n{design.summary()}")
        draws, why = parameter_draws(record, c.uncertainty_samples, c.seed, params=identified)
        if why:
            say(f"      {why}")
        result = run_comparison(identified, plant, control_profile, n_cycles=c.cycles,
                                seed=c.seed, design=design, sensor_cfg=SensorConfig.default(),
                                cov_draws=draws)
        write_comparison(result, tmp / "compare")
        comparison_text = format_result(result)
        head = headline(result)
        timings["compare_s"] = time.perf_counter() - t0
        timings["total_s"] = time.perf_counter() - t_all

        say("[4/4] report")
        summary = {
            "schema": SCHEMA,
            "software_version": _software_version(),
            "config": config_to_dict(cfg),
            "config_source": source,
            "timings_s": timings,
            "headline": {k: v for k, v in head.items() if k != "sentences"},
            "identification": _identification_summary(ident_run),
        }
        report = _report(cfg, summary, head, ident_run, comparison_text, design)
        (tmp / "report.md").write_text(report)
        (tmp / "pipeline.json").write_text(json.dumps(summary, indent=2, default=float) + "\n")
        return summary, report

    summary, report = build_run_dir(out, fill, lambda: check_target(out, force))
    say(f"wrote {out}/ (report.md first lines below)")
    for line in report.splitlines()[:12]:
        say("  " + line)
    return summary


def _identification_summary(run) -> dict:
    out = {}
    for method, fit in run.fits.items():
        out[method] = {"code": fit.code.name, "message": fit.message,
                       "elapsed_s": float(fit.elapsed_s),
                       "nrms_fit": [float(x) for x in fit.residuals.nrms]}
    out["validation_nrms"] = _validation_nrms(run)
    return out


def _validation_nrms(run) -> dict:
    """{method: {validation set: [NRMS per screw]}} from an IdentifyRun."""
    res = {}
    for method, sets in run.validation.items():
        res[method] = {v.name: [float(x) for x in v.nrms] for v in sets}
    return res


def _report(cfg, summary, head, ident_run, comparison_text, design) -> str:
    rms = head["rms_deg"]
    lines = ["# hipsim pipeline report", ""]
    lines += ["## Headline", ""]
    for s in head["sentences"]:
        lines.append(f"- {s}")
    lines += ["- RMS attitude tracking error [deg]: "
              + ", ".join(f"{k} {v:.4g}" for k, v in rms.items())]
    t = summary["timings_s"]
    lines += [f"- wall time: {t['total_s']:.1f} s (generate {t['generate_s']:.1f}, identify "
              f"{t['identify_s']:.1f}, export {t['export_s']:.1f}, compare {t['compare_s']:.1f})",
              ""]
    lines += ["## Identification", ""]
    for method, fit in ident_run.fits.items():
        lines += [f"### {method}", "", "```", fit.summary_table(), "```", ""]
    for method, sets in _validation_nrms(ident_run).items():
        for name, nrms in sets.items():
            lines.append(f"- validation NRMS, {method} on {name}: "
                         + ", ".join(f"{100 * x:.2f} %" for x in nrms) + " (screws 1-3)")
    lines += ["", "Details, identifiability in words and the truth comparison: "
              "`identify/report.md`.", ""]
    lines += ["## Controller comparison", "", "Gains (the same for every variant):", "",
              "```", design.summary(), "```", "", "```", comparison_text, "```", "",
              "Figures: `compare/tracking_error.png`, `compare/torque.png`; identification "
              "validation: `identify/validation.png`.", ""]
    lines += ["## Configuration", "", "```json",
              json.dumps(summary["config"], indent=2), "```", ""]
    return "\n".join(lines)

