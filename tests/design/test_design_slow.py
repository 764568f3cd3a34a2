"""ident.design with its compiled programs: exact gradients against finite differences, and a
small design written by the CLI's writer and run through ``hipsim generate --profile``."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ident
from experiments.cli import main
from ident.design.constraints import CONSTRAINT_NAMES
from ident.design.criterion import NoiseModel, make_problem
from ident.design.limits import RigLimits
from ident.design.optimise import DesignConfig, design_excitation, objective, random_starts
from ident.model.regressor import default_spec
from ident.workflow.identify_run import mapped_truth

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def setup():
    from ctrl.rig.true_rig import default_true_params

    p, tp, spec = ident.default_params(), default_true_params(), default_spec()
    lim = RigLimits()
    prob = make_problem(p, spec, mapped_truth(tp, spec), tp, lim, NoiseModel())
    return p, tp, prob, lim


def test_exact_gradient_matches_finite_differences(setup):
    p, tp, prob, lim = setup
    cfg = DesignConfig(n_harmonics=1, period=1.0, cycles=2, n_grid=8)
    z = jnp.asarray(random_starts(cfg, lim, 1)[0])
    z = z.at[3:9].multiply(3.0)  # larger motion: some constraints active
    lam = jnp.full((3 * cfg.grid, len(CONSTRAINT_NAMES)), 5.0)
    per = jnp.asarray(1000.0 * cfg.period * cfg.cycles / cfg.grid)
    vg = jax.jit(jax.value_and_grad(
        lambda zz: objective(zz, lam, jnp.asarray(30.0), per, prob, lim, cfg, 1)[0]))
    f0, g = vg(z)
    (_, (_, gcon)) = objective(z, lam, 30.0, per, prob, lim, cfg, 1)
    # the augmented-Lagrangian term max(0, lam + mu g) is in play at some samples, not others
    active = np.asarray(lam + 30.0 * gcon > 0)
    assert np.isfinite(float(f0)) and active.any() and not active.all()
    h = 1e-6
    fd = np.array([(float(vg(z.at[i].add(h))[0]) - float(vg(z.at[i].add(-h))[0])) / (2 * h)
                   for i in range(z.shape[0])])
    # central differences: truncation ~ h^2 |f'''| and rounding ~ 1e-16 |f| / h ~ 1e-9 here;
    # 1e-5 relative to the largest component leaves room for the max() kinks of the penalty
    scale = np.max(np.abs(fd))
    np.testing.assert_allclose(np.asarray(g), fd, atol=1e-5 * scale)


def test_small_design_round_trip_through_generate(setup, tmp_path):
    from experiments.cli.cmd_design import iso_prediction, write_design
    from ident.design.trajectory import evaluate

    p, tp, prob, lim = setup
    cfg = DesignConfig(n_harmonics=2, period=1.0, cycles=2, n_grid=16, starts=2, outer=2,
                       inner=15)
    res = design_excitation(p, tp, prob, lim, cfg)
    assert res.n_feasible >= 1 and res.check.feasible
    assert res.check.n_grid == 160  # checked on a 10x denser grid
    out = tmp_path / "design"
    out.mkdir()
    write_design(out, res, iso_prediction(prob, 2), p, tp, "test", out, 5e-3)
    dj = json.loads((out / "design.json").read_text())
    assert dj["schema"] == "hipsim.design/1" and dj["n_feasible"] == res.n_feasible
    assert "What no trajectory can identify" in (out / "report.md").read_text()
    run = np.loadtxt(out / "run.csv", delimiter=",", skiprows=1)
    assert run.shape[0] == 1000 * (2 + 2) + 1  # ramp in, 2 cycles, ramp out, end point
    np.testing.assert_allclose(run[0, 1:4], run[-1, 1:4], atol=1e-12)  # back to rest pose

    assert main(["generate", "--profile", str(out / "profile.csv"), "--period", "1",
                 "--cycles", "1", "--warmup-cycles", "1", "--out", str(tmp_path / "gen"),
                 "--no-progress"]) == 0
    prof = ident.builtin_profile(str(out / "profile.csv"), period=1.0)
    assert prof.n_harmonics == 2
    # the loaded profile is the designed trajectory: exact least squares on 400 samples
    np.testing.assert_allclose(prof.a, res.trajectory.a, atol=1e-12)
    np.testing.assert_allclose(prof.b, res.trajectory.b, atol=1e-12)
    log = ident.logs.runlog.read_log(tmp_path / "gen" / "log.csv")
    q_ref = np.asarray(evaluate(res.trajectory, jnp.asarray(log.t))[0])
    # the rig's reference is the design (the log keeps it to its CSV precision, ~1e-12 rad)
    np.testing.assert_allclose(log.ref_q, q_ref, atol=1e-9)
    # and the collection PD tracks it within a fraction of a degree (20 Hz bandwidth, AHRS
    # noise 0.05 deg): 1 deg would mean the run did not follow the design
    assert np.max(np.abs(log.attitude[:, 0] - q_ref)) < np.radians(1.0)
