"""The controller comparison (ctrl.compare, hipsim compare): structure, physics, files.

One module-scoped comparison on the default true rig (ISO 14242-1, 1 cycle after the 0.2 s
warm-up, default sensors): three variants, and two parameter draws of variant (b), the first
equal to the point estimate. The "identified" parameters are the true ones with the screw
Stribeck term zeroed (the fitted model's structure). Two programs are compiled (the bank of
the plain PD, and the lanes of the augmented PD: the two augmented variants, then the
draws; ~20 s together on 2 cores); every other test reuses them or runs no simulation.
"""

import csv
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ctrl.compare as X
import ident
from ctrl.compare import comparison as CMP
from ctrl.compare.variants import PLATFORM
from ctrl.control.gains import design_gains
from ctrl.rig.true_rig import default_plant_config, default_true_params
from experiments import cli
from experiments.cli import compare_report as R

VARIANTS = ("plain-pd", "augmented-friction", "augmented-oracle")
COULOMB_SCALE = 1.1  # the second draw: screw Coulomb of the identified model + 10 %


@pytest.fixture(scope="module")
def setup():
    true = default_true_params()
    identified = true.replace(screw_stribeck=jnp.zeros(3))
    plant = default_plant_config(true)
    profile = ident.iso14242_walking()
    design = design_gains(identified, profile=profile)
    return identified, plant, profile, design


@pytest.fixture(scope="module")
def result(setup):
    identified, plant, profile, design = setup
    other = identified.replace(screw_coulomb=COULOMB_SCALE * identified.screw_coulomb)
    draws = jax.tree.map(lambda a, b: jnp.stack([a, b]), identified, other)
    calls = []
    res = X.run_comparison(identified, plant, profile, n_cycles=1, seed=0, design=design,
                           cov_draws=draws, variants=VARIANTS,
                           progress=lambda *a: calls.append(a))
    return res, calls


def _rms(res, v):
    return float(res.metrics[v].rms_norm_deg[PLATFORM])


@pytest.mark.slow
def test_window_and_progress(result):
    res, calls = result
    assert (res.t_start, res.t_end) == (0.2, 1.2)
    # the window is t >= 0.2 s up to the end: exactly one period of samples
    assert float(res.metrics["plain-pd"].duration_s) == pytest.approx(1.0, abs=1e-12)
    assert [c[0] for c in calls].count("variants") >= 1
    assert calls[-1] == ("uncertainty", 1200, 1200)


def test_merged_progress_of_two_jobs_is_ordered_and_never_goes_back():
    """The bank (worker thread) and the lanes report at once: a stage both report is as far
    as the slower; no report repeats or goes back; the lanes' last report comes last."""
    got = []
    m = CMP._MergedProgress(lambda *a: got.append(a), {"bank": "variants", "lanes": "variants"})
    m("bank", 400, 1200)
    m("lanes", 400, 1200)
    m("lanes", 800, 1200)
    m("bank", 1200, 1200)
    m("lanes", 1200, 1200)  # the last: held until finish
    assert got == [("variants", 400, 1200), ("variants", 800, 1200)]
    m.finish()
    assert got[-1] == ("variants", 1200, 1200) and len(got) == 3
    got.clear()
    m = CMP._MergedProgress(lambda *a: got.append(a),
                            {"bank": "variants", "lanes": "uncertainty"})
    m("lanes", 600, 1200)
    m("lanes", 1200, 1200)  # finished before the bank: still reported after it
    m("bank", 1200, 1200)
    m.finish()
    assert got == [("uncertainty", 600, 1200), ("variants", 1200, 1200),
                   ("uncertainty", 1200, 1200)]


@pytest.mark.slow
def test_the_bank_in_a_thread_gives_the_results_of_one_after_the_other(setup, result):
    """``concurrent=True`` (the default, the module's ``result``) runs the plain-PD bank in a
    worker thread beside the lanes; one after the other gives the same numbers bit for bit
    (the same compiled programs on the same inputs)."""
    identified, plant, profile, design = setup
    res, _ = result
    other = identified.replace(screw_coulomb=COULOMB_SCALE * identified.screw_coulomb)
    draws = jax.tree.map(lambda a, b: jnp.stack([a, b]), identified, other)
    seq = X.run_comparison(identified, plant, profile, n_cycles=1, seed=0, design=design,
                           cov_draws=draws, variants=VARIANTS, concurrent=False)
    for v in VARIANTS:
        for a, b in zip(jax.tree.leaves(res.metrics[v]), jax.tree.leaves(seq.metrics[v]),
                        strict=True):
            np.testing.assert_array_equal(a, b)
        np.testing.assert_array_equal(res.sims[v].tau, seq.sims[v].tau)
    for a, b in zip(jax.tree.leaves(res.uncertainty.metrics),
                    jax.tree.leaves(seq.uncertainty.metrics), strict=True):
        np.testing.assert_array_equal(a, b)


@pytest.mark.slow
def test_table_structure_and_identities(result):
    res, _ = result
    rows = X.comparison_table(res)
    assert len(rows) == len(VARIANTS) * 2 * 3
    assert [(r["variant"], r["platform"], r["axis"]) for r in rows[:6]] == [
        ("plain-pd", p, a) for p in ("m1", "m2") for a in ("FE", "AA", "IER")]
    for v in VARIANTS:
        sub = [r for r in rows if r["variant"] == v and r["platform"] == "m2"]
        rms = np.array([r["rms_deg"] for r in sub])
        # mean |e|^2 = sum over axes of mean e_i^2: the norm column follows from the axes
        np.testing.assert_allclose(sub[0]["rms_norm_deg"], np.sqrt(np.sum(rms**2)), rtol=1e-12)
        for r in sub:
            assert 0 < r["rms_deg"] <= r["max_deg"]
            assert (r["reversal_deg"] is None) == (r["n_reversals"] == 0)
            assert r["tau_rms_Nm_1"] <= r["tau_max_Nm_1"] <= float(res.torque_limit)
            assert 0 <= r["saturation_s_1"] <= res.t_end - res.t_start


@pytest.mark.slow
def test_oracle_beats_plain_pd_and_headline_ratios(result):
    res, _ = result
    plain, ident_b, oracle = (_rms(res, v) for v in VARIANTS)
    # plain PD lags by the friction + inertia torque over K_p (~0.3-0.8 N m / 2.5 N m/rad
    # of screw angle, ~0.2 deg); the oracle feedforward removes that up to sampling and
    # sensor noise (~4e-4 deg): a factor of several hundred. 1e-2 is a wide margin that
    # still fails if the feedforward were missing or wrong by more than a few percent
    assert oracle < 1e-2 * plain
    assert oracle < ident_b < plain  # (b) lacks the plant's Stribeck term
    h = X.headline(res)
    assert h["ratios"]["plain_over_identified"] == pytest.approx(plain / ident_b, rel=1e-12)
    assert h["ratios"]["identified_over_oracle"] == pytest.approx(ident_b / oracle, rel=1e-12)
    assert "rigid_over_identified" not in h["ratios"]  # augmented-rigid was not run
    assert h["met"]["plain_over_identified"] == (plain / ident_b >= 5)
    assert h["oracle_gap_closed"] == pytest.approx((plain - ident_b) / (plain - oracle))
    missed = [s for s in h["sentences"] if "short of the goal" in s]
    assert len(missed) == sum(not m for m in h["met"].values())


@pytest.mark.slow
def test_draw_of_the_point_estimate_reproduces_variant_b(result):
    res, _ = result
    u = res.uncertainty
    assert not u.failed.any()
    b = res.metrics["augmented-friction"]
    # draw 0 is the point estimate: the same closed loop, another lane of the same program
    # (the augmented variants run as lanes beside the draws). Lanes split over devices may
    # round differently (~1e-13 N m); that could flip an encoder count at a rounding boundary
    # (one sample, K_p 4.8e-5 rad = 1e-4 N m), far below 1e-6 of the RMS
    np.testing.assert_allclose(u.metrics.rms_deg[0], b.rms_deg, rtol=1e-6)
    np.testing.assert_allclose(u.metrics.tau_rms[0], b.tau_rms, rtol=1e-6)
    # draw 1 over-compensates the screw Coulomb by 10 % (~0.03 N m on every screw at all
    # times): quasi-statically J^-1 0.03 / K_p ~ 0.01 deg, above the short Stribeck pulses
    # that (b) misses (0.06 N m only near the reversals)
    assert u.metrics.rms_norm_deg[1, PLATFORM] > u.metrics.rms_norm_deg[0, PLATFORM]
    x = u.metrics.rms_norm_deg[:, PLATFORM]
    assert u.summary["min"] == x.min() and u.summary["max"] == x.max()
    assert u.summary["mean"] == pytest.approx(x.mean(), rel=1e-12)


@pytest.mark.slow
def test_second_comparison_compiles_nothing(setup, result):
    """Other parameters and other draws (the same count): both programs are reused."""
    identified, plant, profile, design = setup
    n_compiled = CMP._variants_chunk._cache_size(), CMP._lanes_chunk._cache_size()
    other = identified.replace(screw_viscous=2 * identified.screw_viscous)
    draws = jax.tree.map(lambda a, b: jnp.stack([a, b]), other, identified)
    res2 = X.run_comparison(other, plant, profile, n_cycles=1, design=design,
                            variants=VARIANTS, cov_draws=draws)
    assert (CMP._variants_chunk._cache_size(), CMP._lanes_chunk._cache_size()) == n_compiled
    # the draws are lanes of the augmented variants' program: the second draw of this run is
    # the first comparison's variant (b), so the two agree to rounding (as in the test above)
    np.testing.assert_allclose(res2.uncertainty.metrics.rms_deg[1],
                               result[0].metrics["augmented-friction"].rms_deg, rtol=1e-6)
    # the plain PD does not use the model's friction: the same run to rounding
    np.testing.assert_allclose(res2.metrics["plain-pd"].rms_deg,
                               result[0].metrics["plain-pd"].rms_deg, rtol=1e-9)


@pytest.mark.slow
def test_write_comparison_and_refusal(result, tmp_path):
    res, _ = result
    out = tmp_path / "cmp"
    paths = R.write_comparison(res, out)
    assert sorted(p.name for p in out.iterdir()) == sorted(R.FILES)  # no temporaries left
    rows = X.comparison_table(res)
    with open(out / "comparison.csv", newline="", encoding="utf-8") as f:
        back = list(csv.DictReader(f))
    assert len(back) == len(rows)
    for r, b in zip(rows, back, strict=True):
        assert b["variant"] == r["variant"] and float(b["rms_deg"]) == r["rms_deg"]
        assert b["reversal_deg"] == ("" if r["reversal_deg"] is None else repr(r["reversal_deg"]))
    doc = json.loads((out / "comparison.json").read_text(encoding="utf-8"))
    assert doc["schema"] == R.SCHEMA and doc["rows"] == rows
    assert doc["uncertainty"]["n_samples"] == 2
    assert doc["headline"]["ratios"] == X.headline(res)["ratios"]
    for name in ("tracking_error.png", "torque.png"):
        assert (out / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    before = {p.name: p.read_bytes() for p in paths}
    with pytest.raises(FileExistsError, match="comparison"):
        R.write_comparison(res, out)
    assert {p.name: p.read_bytes() for p in paths} == before
    R.write_comparison(res, out, overwrite=True)
    with pytest.raises(FileNotFoundError):
        R.write_comparison(res, tmp_path / "missing" / "cmp")


@pytest.mark.slow
def test_draws_from_covariance_statistics(setup):
    identified = setup[0]
    theta = np.array([0.3, 0.25])
    cov = np.array([[1e-4, 4e-5], [4e-5, 2.5e-5]])

    def to_params(mean, th):
        return mean.replace(screw_coulomb=mean.screw_coulomb.at[:2].set(th))

    d = X.draws_from_covariance(identified, theta, cov, to_params, 4000, jax.random.PRNGKey(1))
    x = np.asarray(d.screw_coulomb)
    assert x.shape == (4000, 3)
    np.testing.assert_array_equal(x[:, 2], identified.screw_coulomb[2])
    # 4000 draws: the standard error of the mean is std / 63 (< 2e-4); of a covariance
    # entry about sqrt(2 / 4000) = 2.2 % of its scale; 5 sigma bounds
    assert np.all(np.abs(x[:, :2].mean(0) - theta) < 5 * np.sqrt(np.diag(cov) / 4000))
    np.testing.assert_allclose(np.cov(x[:, :2].T), cov, atol=5 * 0.022 * 1e-4)
    with pytest.raises(ValueError, match="positive semi-definite"):
        X.draws_from_covariance(identified, theta, -cov, to_params, 3, jax.random.PRNGKey(0))


def _record(params, spec, dependent, lumping, cov):
    """A FitRecord with what draws_from_fit reads; base values are params' own combinations."""
    import ident.model.regressor as rg
    from ident.fit.driver import IdentCode
    from ident.fit.export import FitRecord

    coord = rg.coordinate_names(spec)
    base = [c for c in coord if c not in dependent]
    th = np.asarray(rg.linear_coords(spec, params))
    beta = th[[coord.index(c) for c in base]] + lumping @ th[[coord.index(c) for c in dependent]]
    units = dict(zip(coord, rg.coordinate_units(spec), strict=True))
    return FitRecord(
        schema="hipsim.fit/1", created_utc="", software_version="", dataset_hash="",
        n_samples=1, method="ls", settings={}, prior=None, code=IdentCode.SUCCESS, message="",
        iterations=0, elapsed_s=0.0, spec=spec, names=tuple(base),
        units=tuple(units[c] for c in base),
        identified=tuple({"name": c, "value": float(v)} for c, v in zip(base, beta, strict=True)),
        covariance=cov, not_identified=(), identifiability={
            "base": base, "dependent": list(dependent), "lumping": lumping.tolist()},
        load_law=None, residuals={})


@pytest.mark.slow
def test_draws_from_fit_record(setup):
    import dataclasses

    import ident.model.regressor as rg

    # the default spec (c_F, c_0 included) with the lever coordinates dependent, lumped into
    # the base ones by an arbitrary matrix: the map back must hold for any lumping
    params = setup[0]
    spec = rg.default_spec()
    dep = tuple(c for c in rg.coordinate_names(spec) if c.startswith("lever"))
    assert dep
    k = spec.n_linear - len(dep)
    lumping = np.random.default_rng(0).normal(size=(k, len(dep))) * 0.05
    rec = _record(params, spec, dep, lumping, np.zeros((k, k)))
    d0 = X.draws_from_fit(params, rec, 2, jax.random.PRNGKey(0))
    for a, b in zip(jax.tree.leaves(d0), jax.tree.leaves(params), strict=True):
        # base value - lumping offset (+ c_F, c_0 back to hip_mu, thrust_mu): a few roundings
        np.testing.assert_allclose(a, np.broadcast_to(b, a.shape), rtol=1e-12, atol=1e-18)
    # a correlated covariance: the draws' base coordinates have it, the dependent ones stay
    sd = 0.01 * np.abs([e["value"] for e in rec.identified])
    cov = (0.5 * np.eye(k) + 0.5) * np.outer(sd, sd)  # positive definite
    n = 2000
    d = X.draws_from_fit(params, dataclasses.replace(rec, covariance=cov), n,
                         jax.random.PRNGKey(2))
    coord = rg.coordinate_names(spec)
    bi = [coord.index(c) for c in rec.identifiability["base"]]
    di = [coord.index(c) for c in dep]
    th = np.asarray(jax.vmap(lambda p: rg.linear_coords(spec, p))(d))
    beta = th[:, bi] + th[:, di] @ lumping.T
    np.testing.assert_allclose(th[:, di], np.broadcast_to(th[0, di], (n, len(di))), rtol=1e-12)
    # 2000 draws: a correlation-scaled covariance entry has standard error <= sqrt(2 / n)
    # = 0.032; 5 of them bound the largest of the k^2 entries
    err = (np.cov(beta.T) - cov) / np.outer(sd, sd)
    assert np.abs(err).max() < 5 * np.sqrt(2 / n)


@pytest.mark.slow
def test_bad_arguments(setup):
    identified, plant, profile, design = setup
    with pytest.raises(ValueError, match="variants"):
        X.run_comparison(identified, plant, profile, design=design, variants=("pid",))
    with pytest.raises(ValueError, match="n_cycles"):
        X.run_comparison(identified, plant, profile, n_cycles=0, design=design)
    with pytest.raises(ValueError, match="warmup_s"):
        X.run_comparison(identified, plant, profile, design=design, warmup_s=0.0005)
    with pytest.raises(ValueError, match="delay"):
        X.run_comparison(identified, default_plant_config(delay=2), profile, design=design)
    bad = jax.tree.map(lambda a: jnp.stack([a, a])[:, None], identified)
    with pytest.raises(ValueError, match="cov_draws"):
        X.run_comparison(identified, plant, profile, design=design, cov_draws=bad)


@pytest.mark.slow
def test_cli_refuses_existing_output_and_reads_plain_params(tmp_path, capsys, result):
    from ident.model.params_io import save_params

    pfile = tmp_path / "params.json"
    save_params(default_true_params(), pfile)
    params, record = X.load_identified(pfile)
    assert record is None
    np.testing.assert_array_equal(params.screw_coulomb, default_true_params().screw_coulomb)
    draws, why = X.parameter_draws(record, 100, 0)
    assert draws is None and "no covariance" in why
    (tmp_path / "compare").mkdir()
    (tmp_path / "compare" / "torque.png").write_bytes(b"old")
    assert cli.main(["compare", "--params", str(pfile), "--no-progress"]) == 2
    assert "--force" in capsys.readouterr().err
    assert (tmp_path / "compare" / "torque.png").read_bytes() == b"old"
    text = X.format_comparison(result[0])
    assert all(v in text for v in VARIANTS) and "short of the goal" in text


def _programs():
    return tuple(f._cache_size() for f in (CMP._variants_init, CMP._variants_chunk,
                                           CMP._lanes_init, CMP._lanes_chunk,
                                           CMP._mismatch_arrays))


@pytest.mark.slow
def test_the_warm_up_compiles_what_a_later_comparison_runs(setup, result):
    """warm_comparison on the nominal parameters and their design, before any
    identification, makes the programs of a comparison of other parameters (their own
    design, three draws: a signature no other test uses) so that the run compiles none;
    its three parts (``programs=``, one warm-up thread each in ``hipsim pipeline``) make
    every program that ``"all"`` does."""
    import dataclasses

    identified, plant, profile, design = setup
    nominal = ident.default_params()
    before = _programs()
    # (what it returns, whether it compiled each program itself, depends on the tests that
    # ran before: a program another worker of the session exported is only looked up)
    for part in ("lanes", "bank", "mismatch"):
        X.warm_comparison(nominal, plant, profile, n_cycles=1, n_draws=3,
                          design=design_gains(nominal, profile=profile), variants=VARIANTS,
                          programs=part)
    warmed = _programs()
    assert warmed[2:4] != before[2:4]  # the lanes of 3 + 2 Params: new programs
    draws = jax.tree.map(lambda *xs: jnp.stack(xs), identified, identified, identified)
    res = X.run_comparison(identified, plant, profile, n_cycles=1, design=design,
                           cov_draws=draws, variants=VARIANTS)
    assert _programs() == warmed
    np.testing.assert_allclose(res.metrics["augmented-friction"].rms_deg,
                               result[0].metrics["augmented-friction"].rms_deg, rtol=1e-6)
    # the gains are data of the programs, not constants compiled into them: doubled gains
    # run in the same programs and, quasi-statically (error ~ torque error / K_p), about
    # halve the plain PD's tracking error
    stiff = dataclasses.replace(design, kp=2 * design.kp, kd=2 * design.kd)
    res2 = X.run_comparison(identified, plant, profile, n_cycles=1, design=stiff,
                            cov_draws=draws, variants=VARIANTS)
    assert _programs() == warmed
    ratio = _rms(res2, "plain-pd") / _rms(res, "plain-pd")
    assert 0.3 < ratio < 0.8, ratio


def test_warm_comparison_refuses_an_unknown_program_set(setup):
    identified, plant, profile, design = setup
    with pytest.raises(ValueError, match="programs must be 'all', 'lanes', 'bank' or "
                                         "'mismatch', got 'variants'"):
        X.warm_comparison(identified, plant, profile, design=design, programs="variants")


def test_the_design_warm_up_compiles_the_program_design_gains_runs():
    """``warm_design`` compiles the reflected inertia's single-pose program with the
    signature ``design_gains`` calls it with: after a design (of other values), the warm-up
    adds no program (one of another signature would be a second program)."""
    from ctrl.control import gains as G

    nominal = ident.default_params()
    other = nominal.replace(platform_mass=1.1 * nominal.platform_mass)
    d = design_gains(other, profile=ident.iso14242_walking())
    n = G._reflected_inertia._cache_size()
    assert n >= 1 and d.stable
    G.warm_design(nominal)
    assert G._reflected_inertia._cache_size() == n


def test_the_program_design_is_what_the_programs_hold_of_a_designed_one():
    """warm_comparison's cheap stand-in (no reflected inertia, no python-control) is, as the
    programs see it, the design_gains design: equal static keys and equal pickles (the
    exported programs' file names), so a warm-up with it compiles the compare stage's."""
    import pickle

    design = design_gains(ident.default_params(), bandwidth_hz=25.0, damping=0.6,
                          delay_samples=2, profile=ident.iso14242_walking())
    cheap = X.program_design(bandwidth_hz=25.0, damping=0.6, delay_samples=2)
    a = CMP._Static(("plain-pd",), CMP._program_design(design))
    b = CMP._Static(("plain-pd",), cheap)
    assert a == b and hash(a) == hash(b) and pickle.dumps(a) == pickle.dumps(b)
    other = CMP._Static(("plain-pd",), X.program_design(bandwidth_hz=20.0, damping=0.6,
                                                        delay_samples=2))
    assert other != a  # the bandwidth is static: another program
