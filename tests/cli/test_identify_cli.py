"""hipsim identify / export: run directory, refusal to overwrite, export round trips, errors.

Two logs: a clean one built here from the model itself (exact profile motion, torque of known
parameters plus 0.1 mN m of noise), whose fits are physical and exportable, and the shipped
3-cycle simulated-rig dataset (held-out validation on real-looking data).
"""

import csv
import json

import numpy as np
import pytest

import ident
from experiments.cli import main
from experiments.cli.identify_report import identify_rig_log, write_identify_run
from ident.fit.export import load_fit
from ident.logs.runlog import RunLog, make_meta, write_log
from ident.model.dynamics import torque
from ident.model.params_io import params_to_json_dict
from ident.model.regressor import predict_torque
from ident.workflow.identify_run import mapped_truth
from ident.workflow.prepare import PrepConfig
from ident.workflow.signal import profile_screw_angles

SHIPPED = "datasets/synthetic/iso14242-walking-seed0/log.csv"
NOISE = 1e-4  # [N m] torque noise of the clean log


def _true_params():
    from ctrl.rig.true_rig import default_true_params

    p = mapped_truth(default_true_params(), ident.model.regressor.default_spec())
    return p.replace(screw_stribeck=np.zeros(3), screw_width=ident.default_params().screw_width)


@pytest.fixture(scope="module")
def clean_log(tmp_path_factory):
    """3 cycles at 1 kHz of the exact ISO motion with the model's own torque."""
    p = _true_params()
    prof = ident.iso14242_walking()
    t = np.arange(3000) / 1000.0
    q, qd, qdd, load = (np.asarray(v) for v in prof(t))
    theta = profile_screw_angles(p, prof, t)[0]
    tau = np.asarray(torque(p, q, qd, qdd, load))
    tau = tau + NOISE * np.random.default_rng(0).standard_normal(tau.shape)
    log = RunLog(t=t, theta=theta, tau=tau, load=load, attitude=np.stack([q, q], axis=1),
                 ref_q=q, ref_load=load,
                 meta=make_meta("iso14242-walking", 1.0, source="synthetic", seed=0,
                                true_params=params_to_json_dict(p),
                                torque_timing="instant"))  # tau evaluated at t_k
    d = tmp_path_factory.mktemp("clean")
    write_log(log, d / "log.csv")
    return d


@pytest.fixture(scope="module")
def cli_run(clean_log, tmp_path_factory):
    out = tmp_path_factory.mktemp("runs") / "run"
    rc = main(["identify", str(clean_log), "--method", "ls", "--method", "wls", "--out",
               str(out), "--holdout-cycles", "1", "--no-validation-profile", "--no-progress"])
    return rc, out


@pytest.mark.slow
def test_cli_writes_run_dir(cli_run, capsys):
    rc, out = cli_run
    assert rc == 0
    for name in ("params.json", "fit_ls.json", "fit_wls.json", "report.md", "validation.png",
                 "config.json"):
        assert (out / name).is_file(), name
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["schema"] == "hipsim.identify/1" and cfg["methods"] == ["ls", "wls"]
    report = (out / "report.md").read_text()
    assert "held-out" in report and "Truth comparison" in report


@pytest.mark.slow
def test_params_recover_truth_and_roundtrip(cli_run):
    _, out = cli_run
    params, rec = load_fit(out / "params.json")
    assert rec.method == "ls"  # the first method is the one exported as params.json
    js = json.loads((out / "config.json").read_text())["results"]["ls"]["truth"]
    assert all(np.isfinite(r["estimate"]) for r in js)
    # the model is exact, so each truth lies in its 95 % interval with probability 0.95; the
    # noise is seeded (deterministic), and >= 12 of 14 has probability 0.97 for a correct fit
    assert sum(r["inside_ci95"] for r in js) >= 12
    held = json.loads((out / "config.json").read_text())["results"]["ls"]["validation"]
    # noise-free model: held-out NRMS is the noise over the torque RMS (~1e-4 / 0.3)
    assert max(held["held-out"]["nrms"]) < 2e-3


@pytest.mark.slow
@pytest.mark.parametrize("fmt", ["json", "yaml"])
def test_export_roundtrip(cli_run, fmt, tmp_path):
    _, out = cli_run
    p0, r0 = load_fit(out / "params.json")
    target = tmp_path / f"fit.{fmt}"
    assert main(["export", str(out), "--format", fmt, "--out", str(target)]) == 0
    p1, r1 = load_fit(target)
    # shortest round-trip float formatting: bit-identical values
    for a, b in zip(_leaves(p0), _leaves(p1), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    np.testing.assert_array_equal(r0.covariance, r1.covariance)
    assert main(["export", str(out), "--format", fmt, "--out", str(target)]) == 2  # exists
    assert main(["export", str(out), "--format", fmt, "--out", str(target), "--force"]) == 0


def _leaves(p):
    import jax

    return jax.tree_util.tree_leaves(p)


@pytest.mark.slow
def test_export_feedforward_csv(cli_run, tmp_path):
    _, out = cli_run
    target = tmp_path / "ff.csv"
    assert main(["export", str(out), "--format", "feedforward-csv", "--points", "50", "--out",
                 str(target)]) == 0
    params, _ = load_fit(out / "params.json")
    with target.open() as fh:
        rows = list(csv.reader(fh))
    assert rows[0][:2] == ["phase", "t_s"] and len(rows) == 51
    a = np.asarray(rows[1:], dtype=np.float64)
    tau = np.asarray(predict_torque(params, a[:, 2:5], *_rates(a[:, 1]), a[:, 5]))
    # the table's torques are the model's at the profile's analytic states (repr floats)
    np.testing.assert_allclose(a[:, 6:9], tau, rtol=1e-12, atol=1e-14)


def _rates(t):
    _, qd, qdd, _ = ident.iso14242_walking()(t)
    return np.asarray(qd), np.asarray(qdd)


@pytest.mark.slow
def test_refuses_existing_run_dir(cli_run, clean_log, capsys):
    _, out = cli_run
    rc = main(["identify", str(clean_log), "--method", "ls", "--out", str(out),
               "--no-validation-profile", "--no-progress"])
    assert rc == 2
    assert "already exists" in capsys.readouterr().err


@pytest.mark.slow
def test_refuses_foreign_dir_even_with_force(clean_log, tmp_path, capsys):
    (tmp_path / "precious.txt").write_text("x")
    rc = main(["identify", str(clean_log), "--method", "ls", "--out", str(tmp_path),
               "--force", "--no-validation-profile", "--no-progress"])
    assert rc == 2 and (tmp_path / "precious.txt").exists()
    assert "not the output of 'hipsim identify'" in capsys.readouterr().err


def test_bad_dataset_path(tmp_path, capsys):
    rc = main(["identify", str(tmp_path / "nope.csv"), "--out", str(tmp_path / "r"),
               "--no-progress"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "nope.csv" in err and "no such" in err


def test_export_without_params(tmp_path, capsys):
    assert main(["export", str(tmp_path), "--format", "json"]) == 2
    assert "params.json" in capsys.readouterr().err


@pytest.fixture(scope="module")
def shipped_run():
    return identify_rig_log(SHIPPED, solvers=("ls", "wls"), prep=PrepConfig(holdout_cycles=1),
                            validation_profile=None)


@pytest.mark.slow
def test_shipped_heldout_nrms(shipped_run):
    for m in ("ls", "wls"):
        (v,) = shipped_run.validation[m]
        assert v.name == "held-out" and v.n_samples > 0
        assert np.all(np.isfinite(v.nrms)) and np.all(v.nrms > 0)
        # recompute from the stored series: NRMS = RMS(measured - predicted) / RMS(measured)
        ref = np.sqrt(np.mean((v.measured - v.predicted) ** 2, 0) / np.mean(v.measured**2, 0))
        np.testing.assert_allclose(v.nrms, ref, rtol=1e-12)
    assert shipped_run.truth is not None and len(shipped_run.truth["ls"]) == 14


@pytest.mark.slow
def test_shipped_fit_meets_the_accuracy_targets(shipped_run):
    """The simulated rig's log (2 fitting cycles, default sensors, 1 % torque gain errors):
    the relative torque gains come back within 4 std of the ones the seed drew, and with
    them the fit meets issue 5's targets (friction within 2 %, inertias within 5 %); c_0,
    weakly excited (rel std ~5 % here), and lever_I_t (~100 %) only within their intervals."""
    g, truth = shipped_run.gains, shipped_run.gains_truth
    assert truth is not None
    assert np.all(np.abs(g.scale - truth) < 4 * g.std), (g.scale - truth) / g.std
    assert shipped_run.config["cutoff_selection"]["cutoff_hz"] >= 50  # far above 20 Hz
    # the processing check: the first method refitted at the neighbouring candidates
    sv, fit = shipped_run.sensitivity, shipped_run.fits["ls"]
    cands = shipped_run.cutoff.candidates.tolist()
    i = cands.index(shipped_run.cutoff.cutoff_hz)
    assert sv["cutoffs_hz"] == [c for j, c in enumerate(cands) if abs(j - i) == 1]
    assert list(sv["shift_pct"]) == list(fit.names)
    for k, n in enumerate(fit.names):
        shift = np.abs(sv["shift_pct"][n])
        assert np.all(shift > 0)  # another cutoff moves every estimate a little
        assert sv["max_shift_over_std"][k] == pytest.approx(shift.max() / sv["std_pct"][k])
    for r in shipped_run.truth["wls"]:
        if r.name in ("c_0", "lever_I_t"):
            assert r.inside_ci95, r
        elif "inertia" in r.name or r.name == "slider_mass":
            assert abs(r.error_pct) < 5, r
        else:
            assert abs(r.error_pct) < 2, r


@pytest.mark.slow
def test_shipped_write_reports_unexported_fit(shipped_run, tmp_path):
    status = write_identify_run(shipped_run, tmp_path / "r")
    files = {p.name for p in (tmp_path / "r").iterdir()}
    assert {"report.md", "validation.png", "config.json"} <= files
    if status["params"] is None:  # an exportable fit: params.json is there
        assert "params.json" in files
    else:  # a NONPHYSICAL fit: no params.json, and the report says why
        assert "params.json" not in files
        assert "NONPHYSICAL" in (tmp_path / "r" / "report.md").read_text()
    with pytest.raises(FileExistsError):
        write_identify_run(shipped_run, tmp_path / "r")


@pytest.mark.parametrize("option, value, match", [
    ("--torque-calibration-std", "-0.1", "torque_calibration_std"),
    ("--torque-calibration-std", "nan", "torque_calibration_std"),
    ("--reversal-guard-ms", "-1", "reversal_guard_s"),
    ("--reversal-guard-ms", "inf", "reversal_guard_s"),
    ("--min-screw-speed", "-1", "min_screw_speed"),
    ("--holdout-cycles", "-1", "holdout_cycles"),
])
def test_identify_option_errors_come_first(tmp_path, capsys, option, value, match):
    """Bad options are named before the log is even read (the path does not exist)."""
    rc = main(["identify", str(tmp_path / "missing.csv"), "--out", str(tmp_path / "r"),
               option, value, "--no-progress"])
    assert rc == 2
    err = capsys.readouterr().err
    assert match in err and "missing.csv" not in err
    assert not (tmp_path / "r").exists()


def test_cli_cutoff_argument(capsys, tmp_path):
    with pytest.raises(SystemExit) as ex:  # argparse's usage error
        main(["identify", str(tmp_path), "--out", str(tmp_path / "o"), "--cutoff-hz", "fast"])
    assert ex.value.code == 2
    assert "expected 'auto' or a number" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


# ---------------------------------------------------------------- reports a researcher can quote


@pytest.mark.slow
def test_report_opens_with_the_headline_and_names_each_coordinate(cli_run, clean_log):
    _, out = cli_run
    meta = json.loads((clean_log / "log.json").read_text())
    report = (out / "report.md").read_text()
    lines = report.splitlines()
    assert lines[0] == "# hipsim identify"
    head = "\n".join(lines[:10])
    assert lines[2].startswith("- **Identified** the inverse dynamic model")
    assert "**Held-out torque NRMS" in head and "quantities well determined**" in head
    assert meta["torque_timing"] == "instant"  # the timing the report must state
    assert (f"Timing used: torques `{meta['torque_timing']}`, load `{meta['load_timing']}`"
            in head)
    # each identified coordinate is named as what it is, with its unit, never as the single
    # parameter beside a base combination
    assert ("| slider mass + 0.5 x lever mass | `slider_mass + 0.5*lever_mass` | kg |"
            in report)
    assert "| lever transverse inertia combination: " in report
    assert not any(ln.startswith(("| slider_mass |", "| platform_inertia[", "| lever_I_t |"))
                   for ln in lines)
    # friction has no paper value: "not given by the paper", never "0"
    assert "| not given by the paper |" in report
    fric = [ln for ln in lines if ln.startswith("| screw 1 Coulomb friction")]
    assert fric and all(not ln.rstrip().endswith("| 0 |") for ln in fric)
    assert "```" not in report  # Markdown tables throughout, no preformatted blocks


@pytest.mark.slow
def test_report_shows_no_gain_truth_the_log_does_not_carry(cli_run):
    """The clean log has true_params and a seed but was not written by hipsim's simulator:
    its torque gains are not hipsim's random draw, so no truth may be shown for them."""
    _, out = cli_run
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["torque_gains"]["truth_scale"] is None
    report = (out / "report.md").read_text()
    assert "torque-gain truth not shown" in report
    assert "the simulator's draw" not in report


@pytest.mark.slow
def test_export_default_output_does_not_collide(cli_run, tmp_path, capsys):
    import shutil

    _, out = cli_run
    run = tmp_path / "run"
    shutil.copytree(out, run)
    before = (run / "params.json").read_bytes()
    for fmt in ("json", "yaml"):  # as the README shows it: no --out
        assert main(["export", str(run), "--format", fmt]) == 0, capsys.readouterr().err
        assert (run / f"export.{fmt}").is_file()
    assert (run / "params.json").read_bytes() == before
    assert load_fit(run / "export.json")[1].method == load_fit(run / "params.json")[1].method


@pytest.mark.slow
def test_export_out_dash_writes_to_stdout(cli_run, tmp_path, monkeypatch, capsys):
    _, out = cli_run
    monkeypatch.chdir(tmp_path)
    assert main(["export", str(out), "--format", "json", "--out", "-"]) == 0
    cap = capsys.readouterr()
    assert json.loads(cap.out) == json.loads((out / "params.json").read_text())
    assert "wrote stdout" in cap.err
    # 50 points, as test_export_feedforward_csv: the same compiled table, no second compile
    assert main(["-q", "export", str(out), "--format", "feedforward-csv", "--points", "50",
                 "--out", "-"]) == 0
    cap = capsys.readouterr()
    rows = cap.out.splitlines()
    assert rows[0].startswith("phase,t_s") and len(rows) == 51
    assert not (tmp_path / "-").exists()  # no file named "-"
