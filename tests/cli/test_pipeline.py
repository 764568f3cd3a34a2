"""``hipsim pipeline``: end to end on a tiny config, and its configuration checks.

The end-to-end run (marked slow: nearly all of it is JIT compilation of the closed loops)
runs the real stages on a 3-cycle log so that the wiring, the run
directory and the report are checked, not the accuracy (benchmarks and studies do that).
"""

import json
import math

import pytest

from experiments import cli
from experiments.cli.config import ConfigError, load_config, preflight

TINY = """
[generate]
cycles = 3

[identify]
methods = ["wls"]
holdout_cycles = 1

[control]
cycles = 1
uncertainty_samples = 3

[export]
feedforward_points = 20
"""


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    d = tmp_path_factory.mktemp("pipeline")
    cfg = d / "tiny.toml"
    cfg.write_text(TINY)
    assert cli.main(["pipeline", "--config", str(cfg), "--out", str(d / "run")]) == 0
    return d / "run"


@pytest.mark.slow
def test_pipeline_writes_the_whole_run(run_dir):
    for rel in ("pipeline.json", "report.md", "feedforward.csv", "data/log.csv",
                "data/log.json", "identify/params.json", "identify/report.md",
                "compare/comparison.csv", "compare/comparison.json", "compare/report.md",
                "compare/tracking_error.png", "compare/torque.png", "identify/validation.png"):
        assert (run_dir / rel).is_file(), rel
    # the identification's figures are all there, as complete PNGs: with a reversal stage
    # also its two figures
    pngs = ["validation.png"] + (["reversals.png", "friction.png"] if (
        run_dir / "identify" / "reversal.json").is_file() else [])
    for name in pngs:
        data = (run_dir / "identify" / name).read_bytes()
        assert data.startswith(b"\x89PNG") and data.endswith(b"IEND\xaeB`\x82"), name
    compare = (run_dir / "compare" / "report.md").read_text().splitlines()
    assert compare[:3] == ["# hipsim compare", "", "## Headline"]
    assert compare[4].startswith("- augmented-friction tracks")
    assert any(ln.startswith("| augmented-oracle | ") for ln in compare)  # Markdown rows
    summary = json.loads((run_dir / "pipeline.json").read_text())
    assert summary["schema"] == "hipsim.pipeline/1"
    assert summary["config"]["generate"]["cycles"] == 3
    assert len((run_dir / "feedforward.csv").read_text().splitlines()) == 21  # header + 20
    assert not list(run_dir.parent.glob(".run.*"))  # no temporary directory left behind


def _close(a, b, where: str) -> None:
    """``a`` equals ``b`` except floats within 1e-13 relative (a few ulp)."""
    if isinstance(a, dict) and isinstance(b, dict):
        assert a.keys() == b.keys(), where
        for k in a:
            _close(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, list) and isinstance(b, list):
        assert len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            _close(x, y, f"{where}[{i}]")
    elif isinstance(a, float) and isinstance(b, float):
        assert abs(a - b) <= 1e-13 * max(abs(a), abs(b)), (where, a, b)
    else:
        assert a == b, (where, a, b)


@pytest.mark.slow
def test_pipeline_log_is_the_generate_log(run_dir):
    """The generate stage gives what ``hipsim generate`` gives with the same options: the
    tiny config's [generate] table is the shipped dataset's command."""
    import numpy as np

    from ident.logs.runlog import read_log
    from ident.model.data import dataset_dir

    shipped = dataset_dir() / "synthetic/iso14242-walking-seed0"
    ours = json.loads((run_dir / "data/config.json").read_text())
    theirs = json.loads((shipped / "config.json").read_text())
    # the shipped file may name the default true rig by an older module path
    assert ours.pop("true_params_source").endswith("true_rig.default_true_params()")
    theirs.pop("true_params_source")
    if ours != theirs:
        # the gains are reflected inertias computed by XLA, whose CPU code depends on the
        # host's vector instructions: on the AVX-512 machine of 2026-12-23 (every commit,
        # the dataset's own included) they differ from the shipped ones by 1 ulp (1.6-3.2e-16
        # relative), so a float may differ by a few ulp, nothing else
        _close(ours, theirs, "config")
    if (run_dir / "data/log.csv").read_bytes() == (shipped / "log.csv").read_bytes():
        return  # bit-identical (same platform and XLA build)
    a, b = read_log(shipped / "log.csv"), read_log(run_dir / "data/log.csv")
    np.testing.assert_allclose(a.theta, b.theta, rtol=0, atol=5 * 2 * np.pi / 2**17)
    np.testing.assert_allclose(a.tau, b.tau, rtol=0, atol=2e-3)


@pytest.mark.slow
def test_report_starts_with_the_headline_and_holds_the_table(run_dir):
    report = (run_dir / "report.md").read_text()
    head = report.splitlines()[:8]
    assert head[0] == "# hipsim pipeline report"
    assert any("augmented-friction tracks" in ln and "better than plain-pd" in ln
               for ln in head)
    # the identification result is in the headline too, in words; no "(b)", no "MISSED"
    assert any(ln.startswith("- identification (") and "well determined" in ln for ln in head)
    assert not any("(b)" in ln or "MISSED" in ln for ln in head)
    assert "```toml" in report  # the configuration as the TOML --config reads back
    assert "## Controller comparison" in report
    for variant in ("plain-pd", "augmented-rigid", "augmented-friction", "augmented-oracle"):
        assert variant in report
    rms = json.loads((run_dir / "pipeline.json").read_text())["headline"]["rms_deg"]
    # identified friction compensation must beat plain PD on the friction-dominated rig
    assert rms["augmented-friction"] < rms["plain-pd"]


@pytest.mark.slow
def test_existing_run_is_refused_without_force(run_dir, capsys):
    assert cli.main(["pipeline", "--out", str(run_dir)]) == 2
    assert "--force" in capsys.readouterr().err


@pytest.mark.parametrize("text, match", [
    ("[control]\nbogus = 1\n", "unknown key 'bogus'"),
    ("[nonsense]\n", "unknown table"),
    ("[control]\ndamping = -0.5\n", "damping"),
    ("[control]\nbandwidth_hz = -20.0\n", "bandwidth_hz"),
    ("[generate]\ncycles = 0\n", "cycles"),
    ("[identify]\nmethods = ['magic']\n", "unknown method"),
    ("[generate]\ncycles = 'many'\n", "expected an integer"),
    ("[identify]\ncutoff_hz = 'fast'\n", "expected a number \\[Hz\\] or \"auto\""),
    ("[identify]\ncutoff_hz = -5.0\n", "cutoff_hz"),
    ("[identify]\ntorque_calibration_std = 1.5\n", "torque_calibration_std"),
    ("[identify]\nreversal_guard_s = -0.01\n", "reversal_guard_s"),
    ("[identify]\nreversal_guard_s = nan\n", "reversal_guard_s"),
])
def test_bad_config_fails_with_a_clear_message(tmp_path, text, match):
    """Each bad value is named (file, table, key) before anything runs."""
    f = tmp_path / "bad.toml"
    f.write_text(text)
    with pytest.raises(ConfigError, match=match):
        load_config(f)


@pytest.mark.slow
def test_profile_outside_the_workspace_fails_before_simulation(tmp_path, capsys):
    prof = tmp_path / "wild.csv"
    rows = ["phase,fe_deg,aa_deg,ier_deg,load_n"]
    for k in range(20):  # IER sweeps 64..84 deg: eq. 2 has no real solution on leg 3
        ier = 74.0 + 10.0 * math.sin(2 * math.pi * k / 20)
        rows.append(f"{k / 20:.2f},20.0,-10.0,{ier:.4f},1000.0")
    prof.write_text("\n".join(rows) + "\n")
    cfg = tmp_path / "c.toml"
    cfg.write_text(f'[control]\nprofile = "{prof}"\n')
    with pytest.raises(ConfigError, match="workspace"):
        preflight(load_config(cfg), str(cfg))
    out = tmp_path / "run"
    assert cli.main(["pipeline", "--config", str(cfg), "--out", str(out)]) == 2
    assert "workspace" in capsys.readouterr().err
    assert not out.exists()


def test_cutoff_auto_and_number_both_load(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text("[identify]\ncutoff_hz = 80\n")
    assert load_config(f).identify.cutoff_hz == 80.0
    f.write_text('[identify]\ncutoff_hz = "auto"\ntorque_gains = false\n')
    cfg = load_config(f)
    assert cfg.identify.cutoff_hz == "auto" and cfg.identify.torque_gains is False
