"""hipsim identify --model stribeck|auto|smooth: the output-error stage from the command line."""

import json

import numpy as np
import pytest

import ident
from ctrl.compare import load_identified
from ctrl.rig.generate import generate_log
from ctrl.rig.sensors import SensorConfig
from ctrl.rig.true_rig import default_plant_config
from experiments.cli import main
from ident.logs.runlog import write_log


@pytest.fixture(scope="module")
def rig_dir(tmp_path_factory):
    """5 ISO cycles of the default simulated rig (seed 2), as ``hipsim generate`` writes."""
    d = tmp_path_factory.mktemp("rig")
    log = generate_log(default_plant_config(), SensorConfig.default(), ident.iso14242_walking(),
                       5, 2)
    write_log(log, d / "log.csv")
    return d


@pytest.mark.slow
def test_identify_auto_runs_output_error_and_writes_its_report(rig_dir, tmp_path, capsys):
    from ctrl.sysid import output_error as oe

    progs = (oe._res, oe._res_jac_exact, oe._rollout_jit)
    before = [f._cache_size() for f in progs]
    out = tmp_path / "run"
    rc = main(["identify", str(rig_dir), "--out", str(out), "--no-validation-profile",
               "--no-progress"])
    assert rc == 0
    # the warm-up thread compiled the residual and the two validation rollouts (smooth,
    # stribeck) with the signatures the stages then called: a warm-up that missed them would
    # leave a second program of each (fewer: compiled by earlier tests); the Jacobian is the
    # residual's central differences, with no program of its own
    grown = [f._cache_size() - b for f, b in zip(progs, before, strict=True)]
    assert grown[0] <= 1 and grown[1] == 0 and grown[2] <= 2, grown
    text = capsys.readouterr().out
    assert "output error (stribeck)" in text and "held-out simulation" in text
    for name in ("params.json", "report.md", "reversals.png", "friction.png", "reversal.json"):
        assert (out / name).is_file(), name
    rev = json.loads((out / "reversal.json").read_text())
    assert rev["structure"] == "stribeck"
    vals = dict(zip(rev["names"], rev["values"], strict=True))
    # 3 fitting cycles of the default rig: the Stribeck excess (0.06 N m), its velocity
    # (5 rad/s) and the width (0.25 rad/s) come back within 3 % (the 20-cycle study: < 1 %)
    for i in range(3):
        assert vals[f"screw_stribeck[{i}]"] == pytest.approx(0.06, rel=0.03)
    assert vals["screw_stribeck_velocity"] == pytest.approx(5.0, rel=0.03)
    assert vals["screw_width"] == pytest.approx(0.25, rel=0.03)
    # params.json carries them: compare uses the output-error model
    p, _ = load_identified(out / "params.json")
    np.testing.assert_allclose(np.asarray(p.screw_stribeck),
                               [vals[f"screw_stribeck[{i}]"] for i in range(3)], rtol=1e-12)
    report = (out / "report.md").read_text()
    assert "Friction at the reversals" in report
    cfg = json.loads((out / "config.json").read_text())
    assert cfg["structure"] == "stribeck"


@pytest.mark.slow
def test_identify_smooth_keeps_the_inverse_model_alone(rig_dir, tmp_path):
    out = tmp_path / "run"
    assert main(["identify", str(rig_dir), "--model", "smooth", "--out", str(out),
                 "--no-validation-profile", "--no-progress"]) == 0
    assert not (out / "reversal.json").exists()
    p, _ = load_identified(out / "params.json")
    assert float(np.max(np.asarray(p.screw_stribeck))) == 0


def test_stribeck_needs_the_collection_pd(tmp_path, capsys):
    """A log whose sidecar does not record its controller cannot be replayed: exit 2 with
    the file and the key, nothing written."""
    prof = ident.iso14242_walking()
    t = np.arange(600) / 1000.0
    q, _, _, load = (np.asarray(v) for v in prof(t))
    from ident.logs.runlog import RunLog, make_meta
    from ident.workflow.signal import profile_screw_angles

    theta = profile_screw_angles(ident.default_params(), prof, t)[0]
    log = RunLog(t=t, theta=theta, tau=np.zeros((600, 3)) + 0.1, load=load,
                 attitude=np.stack([q, q], axis=1), ref_q=q, ref_load=load,
                 meta=make_meta("iso14242-walking", 1.0, source="rig", torque_timing="period",
                                load_timing="instant"))
    write_log(log, tmp_path / "log.csv")
    rc = main(["identify", str(tmp_path / "log.csv"), "--model", "stribeck", "--out",
               str(tmp_path / "run"), "--holdout-cycles", "0", "--no-validation-profile",
               "--no-progress", "--cutoff-hz", "100"])
    assert rc == 2
    err = capsys.readouterr().err
    assert "log.csv" in err and "extra.collector" in err
    assert not (tmp_path / "run").exists()


@pytest.mark.slow
def test_the_validation_figure_drawn_during_the_output_error_is_the_one_written(
        rig_dir, tmp_path, monkeypatch):
    """hipsim identify draws validation.png in a worker thread while the output error runs
    (it shows the inverse model's validation sets, which the final run keeps): the file
    written is that drawing, byte for byte what drawing it at the end gives."""
    import io

    from experiments.cli import identify_report as R
    from ident.core import aot

    # it draws ahead only in a process that compiles: make this one count as one
    monkeypatch.setattr(aot, "_made", [aot._made[0] + 1])
    run = R.identify_rig_log(rig_dir / "log.csv", structure="auto", validation_profile=None,
                             draw_ahead=True)
    assert len(R._AHEAD) == 1  # drawn ahead, not yet taken
    R.write_identify_run(run, tmp_path / "run")
    assert not R._AHEAD  # taken by the write
    buf = io.BytesIO()
    R._plot(run, buf)
    assert (tmp_path / "run" / "validation.png").read_bytes() == buf.getvalue()
    # without draw_ahead nothing is drawn before the write
    R.identify_rig_log(rig_dir / "log.csv", structure="auto", validation_profile=None)
    assert not R._AHEAD
