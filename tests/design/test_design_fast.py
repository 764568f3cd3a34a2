"""ident.design without the optimiser's compile: limits, options, the trajectory family, the
criterion on cases with a known answer, the constraint columns, the profile round trip and
the CLI's refusals."""

import json
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ident
from experiments.cli import main
from ident.design.constraints import CONSTRAINT_GROUPS, CONSTRAINT_NAMES, constraint_values
from ident.design.criterion import (
    DesignProblem,
    NoiseModel,
    criterion_value,
    information_from_regressor,
    parameter_weights,
    relative_weights,
    unit_norm_condition_number,
    weakest_directions,
)
from ident.design.limits import DesignInputError, LimitsError, RigLimits
from ident.design.optimise import (
    DesignConfig,
    DesignInfeasibleError,
    StartResult,
    check_limits_satisfiable,
    load_harmonics_for,
    select_best,
)
from ident.design.trajectory import (
    FourierTrajectory,
    evaluate,
    from_vector,
    n_design_variables,
    ramp_in,
    ramp_out,
    to_profile,
    to_vector,
)
from ident.model.profiles import ProfileError, load_profile_csv, write_profile_csv
from ident.model.regressor import default_spec

DEG = math.pi / 180


def _traj(K=3, KF=2, T=2.0, seed=1):
    rng = np.random.default_rng(seed)
    z = rng.normal(0, 0.3, n_design_variables(K, KF))
    z[:3] = [0.05, 0.0, -0.04]
    z[3 + 6 * K] = 1.65
    return from_vector(z, K, KF, T), z


# --- limits and options -------------------------------------------------------------------

@pytest.mark.parametrize("change, word", [
    ({"fe_range": (0.2, 0.1)}, "fe_range"), ({"load_range": (3000.0, 300.0)}, "load_range"),
    ({"load_range": (-10.0, 300.0)}, "only pushes"), ({"stroke": 0.0}, "stroke"),
    ({"torque_fraction": 1.5}, "torque_fraction"), ({"a_margin": 1.0}, "a_margin"),
    ({"slider_speed": float("nan")}, "slider_speed"),
])
def test_limits_reject_impossible_values(change, word):
    with pytest.raises(LimitsError, match=word):
        RigLimits(**change)


def test_limits_defaults_and_round_trip():
    lim = RigLimits()
    assert lim.torque_limit == pytest.approx(0.8 * 3.8)
    assert lim.load_range == (300.0, 3000.0)
    assert RigLimits.from_dict(json.loads(json.dumps(lim.to_dict()))) == lim
    with pytest.raises(LimitsError, match="unknown"):
        RigLimits.from_dict({"strokes": 1})


@pytest.mark.parametrize("kw, word", [
    ({"n_harmonics": 0}, "n_harmonics"), ({"n_harmonics": 13}, "n_harmonics"),
    ({"period": 0.1}, "out of range"), ({"period": 100.0}, "out of range"),
    ({"period": 1.0005}, "milliseconds"), ({"n_harmonics": 6, "period": 1.0}, "5 Hz"),
    ({"cycles": 0}, "cycles"), ({"starts": 0}, "starts"), ({"criterion": "x"}, "criterion"),
    ({"criterion": "d", "weights": (("c_0", 1.0),)}, "only criterion 'a'"),
    ({"criterion": "a", "weights": ()}, "at least one"),
    ({"criterion": "a", "weights": (("c_0",),)}, "pairs"),
])
def test_design_config_rejects_out_of_range(kw, word):
    with pytest.raises(DesignInputError, match=word):
        DesignConfig(**kw)


def test_design_config_weights_become_hashable_pairs():
    cfg = DesignConfig(criterion="a", weights=[["c_0", 1], ["lever_I_t", 2.5]])  # from JSON
    assert cfg.weights == (("c_0", 1.0), ("lever_I_t", 2.5))
    hash(cfg)  # a static argument of the compiled program


def test_load_bandwidth_too_low_is_named():
    cfg = DesignConfig(n_harmonics=2, period=1.0)
    assert load_harmonics_for(cfg, RigLimits()) == 2
    with pytest.raises(LimitsError, match="load_bandwidth_hz"):
        load_harmonics_for(cfg, RigLimits(load_bandwidth_hz=0.5))


def test_slider_speed_below_fit_threshold_is_named(params):
    # 10 rad/s of screw speed is 1.6 mm/s of slider speed: a 1 mm/s limit leaves no sample
    with pytest.raises(LimitsError, match="slider_speed"):
        check_limits_satisfiable(params, params, RigLimits(slider_speed=1e-3))


# --- trajectory family ----------------------------------------------------------------------

def test_vector_round_trip_and_units():
    traj, z = _traj()
    np.testing.assert_allclose(np.asarray(to_vector(traj)), z, rtol=0, atol=1e-14)
    # harmonic k of a unit variable has amplitude ANGLE_UNIT / k (module docstring)
    e = np.zeros_like(z)
    e[3 + 2] = 1.0  # FE cosine, harmonic 3
    assert float(from_vector(e, 3, 2, 2.0).a[0, 2]) == pytest.approx(0.1 / 3)


def test_rates_are_the_time_derivatives():
    traj, _ = _traj()
    t = jnp.linspace(0.1, 1.9, 7)
    h = 1e-5
    q, qd, qdd, f, fd = evaluate(traj, t)
    qp, qdp, _, fp, _ = evaluate(traj, t + h)
    qm, qdm, _, fm, _ = evaluate(traj, t - h)
    # central differences: error ~ h^2 |q'''| / 6, about 1e-9 here; rounding ~ 1e-16 / h
    np.testing.assert_allclose((qp - qm) / (2 * h), qd, atol=1e-8)
    np.testing.assert_allclose((qdp - qdm) / (2 * h), qdd, atol=1e-6)
    np.testing.assert_allclose((fp - fm) / (2 * h), fd, rtol=1e-7)
    # periodic
    np.testing.assert_allclose(evaluate(traj, t + traj.period)[0], q, atol=1e-12)


def test_ramps_start_and_end_at_rest_and_join_smoothly():
    traj, _ = _traj()
    T = traj.period
    q0, _, _, f0, _ = evaluate(traj, jnp.zeros(1))
    qi, qdi, qddi, fi, fdi = ramp_in(traj, jnp.asarray([0.0, T]))
    qo, qdo, qddo, fo, fdo = ramp_out(traj, jnp.asarray([0.0, T]))
    qp, qdp, qddp, fp, fdp = evaluate(traj, jnp.asarray([0.0]))
    # rest at the pose and load of t = 0 (exact: s(0) = s'(0) = s''(0) = 0)
    for a, b in ((qi[0], q0[0]), (qo[1], q0[0])):
        np.testing.assert_allclose(a, b, atol=1e-14)
    for v in (qdi[0], qddi[0], qdo[1], qddo[1]):
        np.testing.assert_allclose(v, 0.0, atol=1e-12)
    assert float(fdi[0]) == pytest.approx(0.0, abs=1e-9) and float(fi[0]) == float(f0[0])
    # the ramp in ends, and the ramp out starts, on the periodic motion (s = 1, s' = s'' = 0)
    for (a, b, c) in ((qi[1], qdi[1], qddi[1]), (qo[0], qdo[0], qddo[0])):
        np.testing.assert_allclose(a, qp[0], atol=1e-12)
        np.testing.assert_allclose(b, qdp[0], atol=1e-12)
        np.testing.assert_allclose(c, qddp[0], atol=1e-10)


def test_profile_csv_round_trip_keeps_every_harmonic(tmp_path):
    traj, _ = _traj(K=5, KF=3, T=2.5)
    prof = to_profile(traj, n_load=64)
    path = write_profile_csv(prof, tmp_path / "p.csv")
    with pytest.raises(FileExistsError):
        write_profile_csv(prof, path)
    back = load_profile_csv(path, n_harmonics=4, period=2.5)  # the file's K = 5 wins
    assert back.n_harmonics == 5
    # least squares on 64 exact samples of a 5-harmonic series: exact to rounding (~1e-15)
    for f in ("a0", "a", "b"):
        np.testing.assert_allclose(getattr(back, f), getattr(prof, f), atol=1e-13)
    np.testing.assert_array_equal(np.asarray(back.load_values), np.asarray(prof.load_values))
    bad = tmp_path / "bad.csv"
    bad.write_text("# hipsim-profile harmonics=5\n" + path.read_text().split("\n", 1)[1])
    with pytest.raises(ProfileError, match="line 1"):
        load_profile_csv(bad)


def test_a_designed_profile_plays_at_its_own_period(tmp_path):
    """The file declares period_s: no period given plays it in T, a given period wins."""
    from ident.model.profiles import declared_period

    traj, _ = _traj(K=5, KF=3, T=2.5)
    path = write_profile_csv(to_profile(traj, n_load=64), tmp_path / "p.csv")
    assert path.read_text().splitlines()[0] == "# hipsim-profile n_harmonics=5 period_s=2.5"
    assert declared_period(path) == 2.5
    assert load_profile_csv(path).period == 2.5
    assert ident.builtin_profile(str(path)).period == 2.5
    assert load_profile_csv(path, period=1.0).period == 1.0
    assert ident.builtin_profile("iso14242-walking").period == 1.0
    old = tmp_path / "old.csv"  # written before period_s: 1 s as before
    old.write_text(path.read_text().replace(" period_s=2.5", ""))
    assert declared_period(old) is None and load_profile_csv(old).period == 1.0
    for bad in ("0", "-2", "nan", "two"):
        f = tmp_path / f"bad{bad}.csv"
        f.write_text(path.read_text().replace("period_s=2.5", f"period_s={bad}"))
        with pytest.raises(ProfileError, match=f"{f.name}: line 1: period_s must be a "
                                               "positive number"):
            load_profile_csv(f)


def test_generate_warns_when_a_designed_profile_is_played_faster(tmp_path, capsys):
    import argparse

    from experiments.cli import cmd_generate

    traj, _ = _traj(K=5, KF=3, T=2.5)
    path = write_profile_csv(to_profile(traj, n_load=64), tmp_path / "p.csv")
    parser = argparse.ArgumentParser()
    cmd_generate.add_arguments(parser)
    for argv, warned in ((["--profile", str(path), "--out", "x"], False),
                         (["--profile", str(path), "--period", "2.5", "--out", "x"], False),
                         (["--profile", str(path), "--period", "1", "--out", "x"], True)):
        args = parser.parse_args(argv)
        cmd_generate.build(args)  # the set-up only: profile, plant, sensors, collector
        err = capsys.readouterr().err
        assert ("declares period_s = 2.5; played in 1 s its speeds scale by 2.5x and its "
                "accelerations by 6.25x" in err) is warned, (argv, err)
        if not warned:
            assert args.period == 2.5  # recorded in the log's config and command


def test_profile_without_mark_loads_as_before(iso):
    # the shipped ISO CSV has no mark line: same 4-harmonic fit as ever
    again = ident.model.profiles.load_profile_csv(
        ident.model.data.dataset_path("iso14242_walking.csv"), 4, 1.0, name="iso14242-walking")
    np.testing.assert_array_equal(np.asarray(again.a), np.asarray(iso.a))
    assert again.n_harmonics == 4


# --- criterion: known answers -----------------------------------------------------------------

def _fake_problem(r, gains):
    p = ident.default_params()
    return DesignProblem(params=p, scales=jnp.ones(r), theta_ref=jnp.ones(r),
                         beta_ref=jnp.ones(r), theta_true=jnp.ones(r), spec=default_spec(),
                         torque_spec=default_spec(), base=tuple(range(r)),
                         base_names=tuple(f"x{i}" for i in range(r)),
                         noise=NoiseModel(torque_noise=0.5, torque_gains=gains),
                         min_screw_speed=10.0, gate_width=1.0)


def test_criterion_values_of_known_matrices():
    M = jnp.diag(jnp.asarray([4.0, 2.0, 0.5]))
    assert float(criterion_value(M, "d")) == pytest.approx(math.log(4.0))
    assert float(criterion_value(M, "e")) == pytest.approx(math.log(0.5))
    with pytest.raises(ValueError, match="criterion"):
        criterion_value(M, "x")
    # A: -log sum_j rel_j (M^-1)_jj; variances 1/4, 1/2, 2
    assert float(criterion_value(M, "a", jnp.ones(3))) == pytest.approx(-math.log(2.75))
    rel = jnp.asarray([0.0, 2.0, 0.0])  # only the second parameter, weight 2
    assert float(criterion_value(M, "a", rel)) == pytest.approx(-math.log(1.0))
    # a full (non-diagonal) M: the diagonal of its inverse, not of M
    R = jnp.asarray([[2.0, 0.5, 0.1], [0.5, 1.0, 0.2], [0.1, 0.2, 0.7]])
    ref = np.diag(np.linalg.inv(np.asarray(R))) @ np.asarray([1.0, 3.0, 0.5])
    assert float(criterion_value(R, "a", jnp.asarray([1.0, 3.0, 0.5]))) == pytest.approx(
        -math.log(ref), rel=1e-12)
    with pytest.raises(ValueError, match="rel"):
        criterion_value(M, "a")


def test_weakest_directions_tell_a_short_column_from_a_collinearity():
    # a short column: diagonal Gram matrix, the weakest direction is that parameter alone,
    # the condition number 100 is its column's 0.01 of the longest, and unit-norm columns
    # make it 1 (no collinearity)
    G = np.diag([100.0, 1.0, 1e-2])
    w = weakest_directions(("a", "b", "c"), G)
    assert w[0]["ratio"] == pytest.approx(100.0) and w[1]["ratio"] == pytest.approx(10.0)
    assert w[0]["components"][0] == ("c", pytest.approx(1.0))
    assert w[0]["column_norm"] == pytest.approx(0.01)
    assert unit_norm_condition_number(G) == pytest.approx(1.0)
    # a collinearity: two unit columns at correlation 0.99, sqrt(1.99 / 0.01)
    C = np.array([[1.0, 0.99], [0.99, 1.0]])
    assert unit_norm_condition_number(C) == pytest.approx(math.sqrt(199.0))
    (d,) = weakest_directions(("a", "b"), C, k=1)
    assert {n for n, _ in d["components"]} == {"a", "b"}
    assert sorted(abs(v) for _, v in d["components"]) == pytest.approx([2**-0.5] * 2)
    assert d["column_norm"] == pytest.approx(1.0)


def test_a_criterion_gradient_matches_finite_differences():
    # the A criterion's exact gradient (through the Cholesky factor and the triangular
    # solve) against central differences, on a random SPD information matrix
    rng = np.random.default_rng(3)
    B = rng.normal(size=(5, 5))
    M0 = B @ B.T + 5 * np.eye(5)
    rel = jnp.asarray(rng.uniform(0.1, 2.0, 5))
    f = jax.jit(lambda m: criterion_value(m, "a", rel))
    g = np.asarray(jax.grad(f)(jnp.asarray(M0)))
    h = 1e-6
    fd = np.zeros_like(M0)
    for i in range(5):
        for j in range(5):
            E = np.zeros_like(M0)
            E[i, j] = h
            fd[i, j] = (float(f(jnp.asarray(M0 + E))) - float(f(jnp.asarray(M0 - E)))) / (2 * h)
    # central differences: truncation ~ h^2 and rounding ~ 1e-16 / h ~ 1e-10 on entries of
    # order 1e-2; 1e-7 absolute leaves room for both
    np.testing.assert_allclose(g, fd, atol=1e-7)


def test_design_refuses_an_unknown_weight_before_compiling(params):
    from ident.design.optimise import design_excitation

    prob = _fake_problem(3, gains=False)
    cfg = DesignConfig(n_harmonics=1, period=1.0, criterion="a", weights=(("zz", 1.0),))
    with pytest.raises(DesignInputError, match="'zz' is not a base parameter.*x0, x1, x2"):
        design_excitation(params, params, prob, RigLimits(), cfg)


def test_relative_weights_are_relative_variances():
    # the weight of parameter j is w_j (s_j / beta_j)^2, so that with the scaled information
    # sum_j rel_j (M^-1)_jj is the weighted sum of the relative variances var_j / beta_j^2
    prob = _fake_problem(3, gains=False)
    prob = DesignProblem(**{**prob.__dict__, "scales": jnp.asarray([2.0, 1.0, 0.5]),
                            "beta_ref": jnp.asarray([4.0, -1.0, 0.25])})
    np.testing.assert_allclose(relative_weights(prob), [0.25, 1.0, 4.0])
    np.testing.assert_allclose(relative_weights(prob, (("x2", 3.0),)), [0.0, 0.0, 12.0])
    np.testing.assert_array_equal(parameter_weights(("a", "b")), [1.0, 1.0])
    with pytest.raises(ValueError, match="'zz' is not a base parameter.*x0, x1, x2"):
        relative_weights(prob, (("zz", 1.0),))
    with pytest.raises(ValueError, match="given twice"):
        parameter_weights(("a", "b"), (("a", 1.0), ("a", 2.0)))
    for bad in (0.0, -1.0, float("nan"), True):
        with pytest.raises(ValueError, match="weight > 0"):
            parameter_weights(("a", "b"), (("a", bad),))


def test_information_without_gains_is_the_gram_matrix():
    rng = np.random.default_rng(0)
    Y = jnp.asarray(rng.normal(size=(40, 3, 3)))
    prob = _fake_problem(3, gains=False)
    fast = jnp.full((40, 3), 1e3)  # every screw far above 10 rad/s: gate 1
    M, G = information_from_regressor(prob, Y, jnp.ones((40, 3)), fast, 2.0)
    A = np.asarray(Y).reshape(-1, 3)
    # F = (samples per point) / sigma^2 * A^T A
    np.testing.assert_allclose(M, 2.0 / 0.25 * A.T @ A, rtol=1e-12)
    np.testing.assert_allclose(G, 2.0 * A.T @ A, rtol=1e-12)
    # a sample with a screw at rest carries nothing (gate ~ e^-10)
    slow = fast.at[:20, 1].set(0.0)
    M2, _ = information_from_regressor(prob, Y, jnp.ones((40, 3)), slow, 2.0)
    A2 = np.asarray(Y[20:]).reshape(-1, 3)
    np.testing.assert_allclose(M2, 8.0 * A2.T @ A2, rtol=1e-3)


def test_gain_elimination_is_the_marginal_covariance():
    # the Schur complement's inverse must equal the parameter block of the inverse of the
    # joint information of (parameters, two relative gains): plain linear algebra
    rng = np.random.default_rng(1)
    Y = jnp.asarray(rng.normal(size=(30, 3, 4)))
    tau = jnp.asarray(rng.normal(size=(30, 3)))
    prob = _fake_problem(4, gains=True)
    M, _ = information_from_regressor(prob, Y, tau, jnp.full((30, 3), 1e3), 1.0)
    C = np.array([[1.0, -1.0, 0.0], [1.0, 1.0, -2.0]]).T
    B = np.asarray(tau)[..., None] * C  # any basis of the mean-zero gains gives the same
    J = np.concatenate([np.asarray(Y), B], axis=-1).reshape(-1, 6)
    full = np.linalg.inv(J.T @ J / 0.25)
    np.testing.assert_allclose(np.linalg.inv(np.asarray(M)), full[:4, :4], rtol=1e-9)


# --- constraints that can fail ------------------------------------------------------------------

@pytest.fixture(scope="module")
def cons():
    """Constraint values of hand-made samples, one per limit to break (one compile)."""
    from ctrl.rig.true_rig import default_true_params

    p = ident.default_params()
    lim = RigLimits()
    c = np.array([2.5, 0.0, -2.5]) * DEG  # centre of the ranges
    q = np.tile(c, (7, 1))
    qd = np.zeros((7, 3))
    qdd = np.zeros((7, 3))
    f = np.full(7, 1000.0)
    fd = np.zeros(7)
    q[1, 0] = 31 * DEG  # FE above 30 deg
    qd[2, 0] = 5.0  # 5 rad/s of FE: 0.64 m/s of slider speed on sliders 1 and 2
    qdd[3, 0] = 1500.0  # 1500 rad/s^2 of FE: 190 m/s^2 of slider, ~6 N m of screw inertia torque
    f[4] = 250.0  # load below 300 N
    fd[5] = 1e5  # load rate above 8e4 N/s
    q[6, 2] = -40 * DEG  # IER far below its range
    g = np.asarray(constraint_values(p, default_true_params(), lim, jnp.asarray(q),
                                     jnp.asarray(qd), jnp.asarray(qdd), jnp.asarray(f),
                                     jnp.asarray(fd)))
    return g


def _violated(row):
    return {CONSTRAINT_NAMES[c] for c in np.flatnonzero(row > 0)}


def test_centre_pose_at_rest_is_feasible(cons):
    assert cons.shape == (7, len(CONSTRAINT_NAMES))
    assert _violated(cons[0]) == set()


def test_each_broken_limit_is_caught(cons):
    assert "FE <= max" in _violated(cons[1])
    assert {"slider speed 1", "slider speed 2"} <= _violated(cons[2])
    v3 = _violated(cons[3])
    assert any(n.startswith("slider acceleration") for n in v3)
    assert any(n.startswith("motor torque") for n in v3)
    assert _violated(cons[4]) == {"load >= min"}
    assert _violated(cons[5]) == {"load rate"}
    assert "IER >= min" in _violated(cons[6])
    # the FE excess of 1 deg is 1/55 of the range width (normalised columns)
    assert cons[1, CONSTRAINT_NAMES.index("FE <= max")] == pytest.approx(1 / 55, rel=1e-9)


def test_groups_cover_every_column():
    cols = sorted(c for g in CONSTRAINT_GROUPS.values() for c in g)
    assert cols == list(range(len(CONSTRAINT_NAMES)))


# --- selection and the CLI's refusals ---------------------------------------------------------

class _Check:
    def __init__(self, worst):
        self.worst = np.asarray(worst, dtype=float)

    def violated(self):
        return [f"{CONSTRAINT_NAMES[c]}: +{self.worst[c]:.3f}" for c in
                np.flatnonzero(self.worst > 0)]


def _start(i, crit, worst, feasible):
    return StartResult(index=i, z=np.zeros(1), criterion=crit, feasible=feasible,
                       check=_Check(worst), history=np.zeros((1, 3)))


def test_select_best_keeps_the_best_feasible_and_refuses_none():
    w_ok = np.full(len(CONSTRAINT_NAMES), -0.1)
    w_bad = w_ok.copy()
    w_bad[18] = 0.05
    cfg = DesignConfig(n_harmonics=1, period=1.0)
    starts = [_start(0, 9.0, w_bad, False), _start(1, 3.0, w_ok, True),
              _start(2, 4.0, w_ok, True)]
    assert select_best(starts, cfg).index == 2  # start 0 is better but infeasible
    with pytest.raises(DesignInfeasibleError, match="motor torque 1"):
        select_best([starts[0]], cfg)


def _cli(tmp_path, *extra):
    return main(["design-excitation", "--harmonics", "2", "--period", "1", "--cycles", "2",
                 "--out", str(tmp_path / "d"), "--no-progress", *extra])


@pytest.mark.parametrize("argv, word", [
    (["--harmonics", "0"], "n_harmonics"), (["--period", "0.2"], "out of range"),
    (["--period", "1.0004"], "milliseconds"), (["--harmonics", "9"], "5 Hz"),
    (["--starts", "0"], "starts"), (["--weight", "c_0=1"], "only --criterion a"),
    (["--criterion", "a", "--weight", "c_0"], "expected NAME=W"),
    (["--criterion", "a", "--weight", "c_0=big"], "expected NAME=W"),
])
def test_cli_bad_input(tmp_path, capsys, argv, word):
    base = ["design-excitation", "--harmonics", "2", "--period", "1", "--cycles", "2",
            "--out", str(tmp_path / "d"), "--no-progress"]
    for i in range(0, len(argv), 2):
        j = base.index(argv[i]) if argv[i] in base else None
        if j is None:
            base += argv[i:i + 2]
        else:
            base[j + 1] = argv[i + 1]
    assert main(base) == 2
    err = capsys.readouterr().err
    assert "hipsim design-excitation: error:" in err and word in err
    assert not (tmp_path / "d").exists()


def test_cli_refuses_existing_out_and_infeasible_design(tmp_path, capsys, monkeypatch):
    (tmp_path / "d").mkdir()
    (tmp_path / "d" / "x").write_text("mine")
    assert _cli(tmp_path) == 2
    assert "--force" in capsys.readouterr().err
    assert _cli(tmp_path, "--force") == 2  # not a design folder: never replaced
    assert "not the output" in capsys.readouterr().err
    assert (tmp_path / "d" / "x").read_text() == "mine"

    import ident.design.optimise as opt

    def infeasible(*a, **k):
        raise DesignInfeasibleError("none of the 8 starts ended feasible; ... motor torque 2")

    monkeypatch.setattr(opt, "design_excitation", infeasible)
    monkeypatch.setattr("experiments.cli.cmd_design.reference_setup",
                        lambda: (None,) * 4 + (5e-3,))
    monkeypatch.setattr("ident.design.criterion.make_problem", lambda *a, **k: None)
    assert main(["design-excitation", "--harmonics", "2", "--period", "1", "--cycles", "2",
                 "--out", str(tmp_path / "e"), "--no-progress"]) == 2
    assert "motor torque 2" in capsys.readouterr().err
    assert not (tmp_path / "e").exists()


def test_fourier_trajectory_is_a_pytree():
    import jax

    traj, _ = _traj()
    leaves = jax.tree_util.tree_leaves(traj)
    assert len(leaves) == 6
    back = jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(traj), leaves)
    assert isinstance(back, FourierTrajectory) and back.period == traj.period


def test_fourier_profile_checks_its_arguments():
    from ident.model.profiles import fourier_profile

    a = np.zeros((3, 2))
    prof = fourier_profile(np.zeros(3), a, a, [0.0, 0.5], [300.0, 3000.0], period=2.0)
    assert prof.n_harmonics == 2 and prof.period == 2.0
    with pytest.raises(ProfileError, match="a, b"):
        fourier_profile(np.zeros(3), a, np.zeros((3, 3)), [0.0, 0.5], [1.0, 2.0])
    with pytest.raises(ProfileError, match="load_phase"):
        fourier_profile(np.zeros(3), a, a, [0.5, 0.2], [1.0, 2.0])
    with pytest.raises(ProfileError, match="negative"):
        fourier_profile(np.zeros(3), a, a, [0.0, 0.5], [-1.0, 2.0])


def test_limits_study_widens_the_named_limits_only():
    from experiments.studies.excitation_limits import _md, variant_limits

    d = RigLimits()
    assert variant_limits("defaults") == d
    a = variant_limits("angles x1.5")
    for name in ("fe_range", "aa_range", "ier_range"):
        lo, hi = getattr(d, name)
        c, h = 0.5 * (lo + hi), 0.5 * (hi - lo)
        assert getattr(a, name) == pytest.approx((c - 1.5 * h, c + 1.5 * h))
    assert (a.stroke, a.slider_speed, a.load_range) == (d.stroke, d.slider_speed, d.load_range)
    b = variant_limits("all x2")
    assert (b.stroke, b.slider_speed, b.load_range) == (2 * d.stroke, 2 * d.slider_speed,
                                                        (300.0, 6000.0))
    assert b.slider_accel == d.slider_accel and b.torque_peak == d.torque_peak
    assert variant_limits("2x harmonics") == d  # a design option, not a limit
    md = _md([{"name": "stroke x1.5", "what": "w", "error": "DesignInfeasibleError: x"}],
             {"harmonics": 5, "period": 2.0, "cycles": 20, "criterion": "a", "starts": 8})
    assert "| stroke x1.5 | DesignInfeasibleError: x |" in md and "unit-norm" in md


def test_study_dir_resume_force_and_defaults(tmp_path):
    from experiments.studies.studydir import open_study_dir

    out = tmp_path / "s"
    cfg = {"schema": "hipsim.study_x/1", "a": 1, "criterion": "d"}
    open_study_dir(out, cfg, False, False, "study_x", "seeds")
    assert (out / "seeds").is_dir()
    (out / "seeds" / "seed_000.json").write_text("{}")
    open_study_dir(out, cfg, True, False, "study_x", "seeds")  # same options: kept
    assert (out / "seeds" / "seed_000.json").exists()
    with pytest.raises(SystemExit, match="other options"):
        open_study_dir(out, {**cfg, "a": 2}, True, False, "study_x", "seeds")
    # a run written before an option existed reads as its default
    (out / "config.json").write_text(json.dumps({"schema": "hipsim.study_x/1", "a": 1}))
    open_study_dir(out, cfg, True, False, "study_x", "seeds", defaults={"criterion": "d"})
    with pytest.raises(SystemExit, match="other options"):
        open_study_dir(out, {**cfg, "criterion": "a"}, True, False, "study_x", "seeds",
                       defaults={"criterion": "d"})
    with pytest.raises(FileExistsError, match="--force"):
        open_study_dir(out, cfg, False, False, "study_x", "seeds")
    open_study_dir(out, cfg, False, True, "study_x", "seeds")  # replaced: a fresh folder
    assert not (out / "seeds" / "seed_000.json").exists()
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "x").write_text("keep")
    with pytest.raises(FileExistsError):
        open_study_dir(mine, cfg, False, True, "study_x", "seeds")  # not a study: never
    assert (mine / "x").read_text() == "keep"


def test_limits_study_resume_rebuilds_the_table_from_its_files(tmp_path, capsys):
    from experiments.studies import excitation_limits as st

    out = tmp_path / "lim"
    cfg = {"schema": st.SCHEMA, "harmonics": 5, "period": 2.0, "cycles": 20, "starts": 8,
           "seed": 0, "criterion": "a"}
    (out / "variants").mkdir(parents=True)
    (out / "config.json").write_text(json.dumps(cfg))
    (out / "iso14242_walking.json").write_text(json.dumps(
        {"condition_number": 1000.0, "worst": "lever_I_t", "worst_rel_std": 0.3,
         "unit_norm_condition_number": 26.0}))
    row = {"name": "defaults", "what": "w", "condition_number": 150.0, "worst": "lever_I_t",
           "worst_rel_std": 0.02, "c_0_rel_std": 0.007, "lever_I_t_rel_std": 0.02,
           "best_without_lever_I_t": 0.007, "cycles_for_target": 320, "n_feasible": 8,
           "n_starts": 8, "active": ["slider speed"], "unit_norm_condition_number": 17.0,
           "weakest": [{"ratio": 150.0, "components": [["lever_I_t", 0.999]],
                        "column_norm": 0.045}]}
    (out / "variants" / "defaults.json").write_text(json.dumps(row))
    assert st.main(["--out", str(out), "--resume", "--only", "defaults"]) == 0
    md = (out / "results.md").read_text()
    assert "| defaults | 150.0 | 2.000 (lever_I_t) | 0.700 | 2.000 | 0.700 | 320 | 8/8 |" in md
    assert "| ISO 14242-1 walking (not designed) | 1000.0 |" in md and "lever_I_t +0.999" in md
    assert json.loads((out / "results.json").read_text())["variants"][0]["name"] == "defaults"
    with pytest.raises(SystemExit, match="other options"):
        st.main(["--out", str(out), "--resume", "--starts", "4", "--only", "defaults"])
