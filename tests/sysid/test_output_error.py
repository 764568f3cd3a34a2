"""Output error at the reversals (ctrl.sysid): windows, replay, rollout at the truth, fits."""

import copy
import dataclasses
import math

import numpy as np
import pytest

import ident
from ctrl.rig.generate import generate_log
from ctrl.rig.plant import model_params
from ctrl.rig.sensors import SensorConfig
from ctrl.rig.true_rig import default_plant_config
from ctrl.sysid import output_error as oe
from ctrl.sysid.reversal import STRUCTURES, identify_reversals, model_plant
from ident.fit.codes import IdentCode

# ----------------------------------------------------------------- fast: inputs and windows


def test_collector_info_names_the_missing_key():
    with pytest.raises(ValueError, match=r"run\.csv: the sidecar has no 'extra\.collector'"):
        oe.collector_info({"extra": {"plant": {"delay": 1}}}, "run.csv")
    meta = {"extra": {"collector": {"kp_Nm_per_rad": [1, 1, 1], "kd_Nms_per_rad": [0.1] * 3,
                                    "velocity_filter_alpha": 0.3, "control_period_s": 1e-3},
                      "plant": {}}}
    with pytest.raises(ValueError, match=r"'extra\.plant\.delay'"):
        oe.collector_info(meta, "run.csv")
    meta["extra"]["plant"]["delay"] = 1
    bad = copy.deepcopy(meta)
    bad["extra"]["collector"]["kp_Nm_per_rad"] = [1, 1]
    with pytest.raises(ValueError, match=r"kp_Nm_per_rad"):
        oe.collector_info(bad, "run.csv")
    info = oe.collector_info(meta, "run.csv")
    assert info.delay == 1 and info.kp.shape == (3,) and math.isinf(info.torque_limit)


def test_structure_names_and_fields_are_checked():
    with pytest.raises(ValueError, match=r"unknown parameter 'screw_colomb\[0\]': 'screw_colomb'"):
        oe.OEStructure("x", "smooth", ("screw_colomb[0]",))
    with pytest.raises(ValueError, match="out of range"):
        oe.OEStructure("x", "smooth", ("screw_coulomb[3]",))
    with pytest.raises(ValueError, match="friction_law"):
        oe.OEStructure("x", "stribeck", ("screw_width",))
    st = oe.OE_STRUCTURES["stribeck"].without(["screw_width"])
    assert "screw_width" not in st.fitted and len(st.fitted) == 4
    assert STRUCTURES == ("smooth", "stribeck", "lugre")


def _speed(n=3000, fs=1000.0, period=1.0, amp=100.0):
    t = np.arange(n) / fs
    return np.stack([amp * np.sin(2 * np.pi * t / period + ph) for ph in (0.3, 1.5, 2.9)],
                    axis=1)


def test_reversal_windows_cover_each_reversal_without_overlap():
    v = _speed()
    starts, lengths = oe.reversal_windows(v, 1000.0, pre_s=0.02, post_s=0.05)
    ends = starts + lengths
    assert np.all(starts[1:] >= ends[:-1])  # independent windows
    for i in range(3):  # every reversal (far enough from the ends) sits inside a window
        s = np.signbit(v[:, i])
        for k in np.nonzero(s[1:] != s[:-1])[0] + 1:
            if 40 <= k < len(v) - 50:
                assert np.any((starts <= k) & (k < ends)), (i, k)
    # every start is at a sample where all screws turn faster than the edge speed, or at
    # most pre_s before the first reversal's window
    assert np.all(np.abs(v[starts]).min(axis=1) >= 15.0)


def test_reversal_windows_refuse_a_window_shorter_than_the_reversal():
    v = _speed(amp=20.0)  # slow: each reversal spends ~ 130 ms below 15 rad/s
    with pytest.raises(ValueError, match=r"shorter than the reversal of screw \d at sample"):
        oe.reversal_windows(v, 1000.0, pre_s=0.02, post_s=0.03)


# ------------------------------------------------------- slow: a simulated log of the rig


@pytest.fixture(scope="module")
def rig_log():
    """5 ISO cycles of the default (stribeck) rig, seed 3, with the collection PD."""
    plant = default_plant_config()
    return generate_log(plant, SensorConfig.default(), ident.iso14242_walking(), 5, 3), plant


@pytest.mark.slow
def test_replay_reproduces_the_logged_torques(rig_log):
    log, plant = rig_log
    info = oe.collector_info(log.meta)
    sig = oe.replay_log(log, model_params(plant), info)
    # the replayed command is the applied torque exactly: what remains is the sensor noise
    # (0.005 N m white), so its std matches it to the sampling error of 5000 samples (~1 %,
    # 5 % allowed); the fitted gains are the seed's torque gain errors 1 + g_i
    np.testing.assert_allclose(sig.replay_std, 0.005, rtol=0.05)
    import jax

    from ctrl.rig.closed_loop import run_sensor_errors

    g = np.asarray(run_sensor_errors(SensorConfig.default(), jax.random.PRNGKey(3)).torque_gain)
    # std of each gain ~ 0.005 / (0.5 sqrt(4980)) = 1.4e-4: 6e-4 is about 4 std
    np.testing.assert_allclose(sig.replay_gain, 1.0 + g, atol=6e-4)
    # a wrong delay is refused with the numbers
    meta = copy.deepcopy(log.meta)
    meta["extra"]["plant"]["delay"] = 40
    with pytest.raises(ValueError, match="does not reproduce the logged torques"):
        oe.replay_log(log, model_params(plant), oe.collector_info(meta))


@pytest.mark.slow
def test_rollout_at_the_truth_matches_the_replayed_command(rig_log):
    log, plant = rig_log
    info = oe.collector_info(log.meta)
    pm = model_params(plant)
    data, _ = oe.oe_data_from_log(log, pm, info)
    st = oe.OE_STRUCTURES["stribeck"]
    mp = model_plant(pm, info, "smooth")
    m = np.asarray(data.mask)[..., None]

    def rms(p):
        u = np.asarray(oe.rollout_compiled(st, p, mp.replace(params=p), info, data))
        return np.sqrt(np.sum((u - np.asarray(data.u)) ** 2 * m, axis=(0, 1)) / m.sum())

    at_truth = rms(pm)
    without_stribeck = rms(pm.replace(screw_stribeck=np.zeros(3)))
    # at the truth only the load-cell noise (an input here) and the initial rates separate
    # the model from the rig: under 1.5 mN m (measured 0.55-0.62); the Stribeck term alone
    # moves the command by 8-16 mN m, so the output is informative about it
    assert np.all(at_truth < 1.5e-3), at_truth
    assert np.all(without_stribeck > 5 * at_truth), (without_stribeck, at_truth)


_LEVELS = oe.OEStructure("levels", "smooth", tuple(f"screw_stribeck[{i}]" for i in range(3))
                         + ("screw_stribeck_velocity",))


def _levels_fit(rig_log, start_factors, **options):
    """``_LEVELS`` fitted on the log from the truth times ``start_factors`` (everything else
    at the truth, smooth law): (the fit, the truth)."""
    log, plant = rig_log
    info = oe.collector_info(log.meta)
    pm = model_params(plant)
    truth = np.r_[np.asarray(pm.screw_stribeck), float(pm.screw_stribeck_velocity)]
    start = dict(zip(_LEVELS.fitted, truth * np.asarray(start_factors), strict=True))
    fit = oe.fit_output_error(log, pm, model_plant(pm, info, "smooth"), _LEVELS, info=info,
                              start=start, **options)
    return fit, truth


@pytest.mark.slow
def test_output_error_round_trip_from_a_perturbed_start(rig_log):
    fit, truth = _levels_fit(rig_log, [1.4, 0.7, 1.3, 0.6])
    assert fit.code == IdentCode.SUCCESS, fit.message
    # everything else at the truth: the estimate is within 1 % (the load noise and the
    # window starts leave ~0.1-0.3 %), and within 5 stated std of it
    np.testing.assert_allclose(fit.values, truth, rtol=0.01)
    assert np.all(np.abs(fit.values - truth) < 5 * fit.std), (fit.values, fit.std)
    assert fit.iterations <= 15
    assert fit.cost < 0.05 * fit.cost0  # from starts 30-40 % off (measured: 0.018)


def _compiled_inputs(rig_log, scale, prior_mean, prior_isd):
    """The compiled residual's arguments for ``_LEVELS`` on the log's windows (smooth law,
    the truth's other values), its info key and its number of data rows."""
    log, plant = rig_log
    info = oe.collector_info(log.meta)
    pm = model_params(plant)
    data, _ = oe.oe_data_from_log(log, pm, info)
    fp = oe._fit_plant(model_plant(pm, info, "smooth"), pm, _LEVELS)
    a = oe._fit_args(pm, fp, data, scale, prior_mean, prior_isd)
    return a, oe._info_key(info), 3 * int(np.prod(np.shape(data.mask)))


@pytest.mark.slow
def test_the_jacobian_in_parts_is_the_jacobian_on_all_windows(rig_log):
    """The fit evaluates the Jacobian on equal parts of the windows at once
    (``oe.JACOBIAN_PARTS`` threads): joined, the same rows as one evaluation on all windows,
    bit for bit (each window's rows depend on that window alone)."""
    import jax.numpy as jnp

    st, k = _LEVELS, len(_LEVELS.fitted)
    a, key, n_data = _compiled_inputs(rig_log, np.full(k, 0.2), np.zeros(k), np.zeros(k))
    data = a.data
    u = jnp.asarray(np.linspace(-0.3, 0.4, k))
    parts = oe._window_parts(a, 2)
    assert len(parts) == 2 and all(np.shape(p.data.mask)[0] * 2 == np.shape(data.mask)[0]
                                   for p in parts)
    r, J = oe._res_jac_parts(oe._res_jac_exact, st, key, u, parts, n_data)
    r0, J0 = (np.asarray(x) for x in oe._res_jac_exact(st, key, u, a))
    np.testing.assert_array_equal(r, r0)
    np.testing.assert_array_equal(J, J0)
    assert np.abs(J[:n_data]).max() > 0 and r.shape == (n_data + k,)
    odd = a._replace(data=a.data._replace(mask=np.asarray(data.mask)[:-1]))
    got = oe._window_parts(odd, 2)
    assert len(got) == 1 and got[0] is odd  # a count the parts do not divide stays whole


@pytest.mark.slow
def test_the_central_differences_match_the_exact_jacobian(rig_log):
    """The fits' default Jacobian (``jacobian="central"``: central differences of the
    compiled residual) against forward mode through the rollout, with a prior row on every
    parameter: the data rows agree to within 5e-6 of each column's norm (the residual's
    rounding noise over the step plus the step's truncation: 2.4e-7-7.9e-7 measured on the
    5-cycle default log; 6x margin for another log and point), the prior rows exactly up to
    rounding; only the requested columns come back."""
    import jax.numpy as jnp

    st, k = _LEVELS, len(_LEVELS.fitted)
    pm = model_params(rig_log[1])
    scale = np.r_[np.asarray(pm.screw_stribeck), float(pm.screw_stribeck_velocity)]
    a, key, n_data = _compiled_inputs(rig_log, scale, 0.9 * scale, 1.0 / (0.1 * scale))
    u = np.linspace(-0.2, 0.3, k)
    r0, J0 = (np.asarray(x) for x in oe._res_jac_exact(st, key, jnp.asarray(u), a))
    free = np.array([0, 2, 3])
    r, J = oe._res_jac_central(st, key, u, a, free)
    # the residual's program and the Jacobian's (its primal fused otherwise) at the same
    # point: the same values up to rounding through the closed loop (1.3e-11 measured on
    # rows of order 1)
    np.testing.assert_allclose(r, r0, rtol=0, atol=1e-9 * np.abs(r0).max())
    assert J.shape == (n_data + k, len(free))
    Je = J0[:, free]
    norm = np.linalg.norm(Je[:n_data], axis=0)
    assert np.all(norm > 0)
    err = np.linalg.norm(J[:n_data] - Je[:n_data], axis=0) / norm
    assert np.all(err < 5e-6), err
    np.testing.assert_allclose(J[n_data:], Je[n_data:], rtol=1e-13, atol=0)
    # the residual the caller already has is used, not evaluated again
    r2, J2 = oe._res_jac_central(st, key, u, a, free, r_at_u=r0 + 1.0)
    np.testing.assert_array_equal(r2, r0 + 1.0)
    np.testing.assert_array_equal(J2, J)


@pytest.mark.slow
def test_the_default_and_the_exact_jacobian_reach_the_same_fit(rig_log):
    """The same fit with the central differences and with the exact Jacobian: the same
    optimum (the residual is the same; the LM stops within xtol = 1e-8 of it: estimates
    within 1e-6 relative) and the same covariance to the Jacobian's accuracy (std within
    1e-4 relative; 1.3e-6 measured on the 5-cycle log's identify)."""
    c, e = (_levels_fit(rig_log, [1.2, 0.9, 1.1, 0.8], jacobian=j)[0]
            for j in ("central", "exact"))
    assert c.code == e.code == IdentCode.SUCCESS, (c.message, e.message)
    np.testing.assert_allclose(c.values, e.values, rtol=1e-6)
    np.testing.assert_allclose(c.std, e.std, rtol=1e-4)
    assert abs(c.iterations - e.iterations) <= 1


def test_an_unknown_jacobian_is_refused_by_name():
    plant = default_plant_config()
    with pytest.raises(ValueError, match=r"jacobian: expected one of .*central.*got 'jvp'"):
        oe.fit_output_error(None, model_params(plant), plant, "stribeck", jacobian="jvp")


@pytest.mark.slow
def test_a_non_finite_start_is_reported_as_diverged_never_nan(rig_log):
    log, plant = rig_log
    info = oe.collector_info(log.meta)
    pm = model_params(plant)
    # the round trip's structure (its compiled programs serve): a Stribeck level of 1e300 N m
    # makes the model's accelerations overflow, so the rollout and the initial cost are not
    # finite
    st = _LEVELS
    fit = oe.fit_output_error(log, pm, model_plant(pm, info, "smooth"), st, info=info,
                              start={"screw_stribeck[0]": 1e300})
    assert fit.code == IdentCode.DIVERGED, fit.message
    assert np.all(np.isfinite(fit.values)) and fit.values[0] == 1e300
    assert "diverged" in fit.message


@pytest.mark.slow
def test_fisher_test_holds_what_the_log_cannot_determine(rig_log):
    log, plant = rig_log
    info = oe.collector_info(log.meta)
    p0 = model_params(plant)
    # the bristle stiffness has no effect on a model with the static ("smooth") law: its
    # column of the information matrix is zero, the Cramer-Rao bound infinite; it is held
    # at its start value and the Stribeck level is fitted alone
    st = oe.OEStructure("v", "smooth", ("lugre_sigma0", "screw_stribeck[0]"))
    fit = oe.fit_output_error(log, p0, model_plant(p0, info, "smooth"), st, info=info,
                              start={"lugre_sigma0": 80.0, "screw_stribeck[0]": 0.05})
    assert fit.held == ("lugre_sigma0",), fit.message
    assert not fit.rel_std_cr[0] <= oe.IDENTIFIABLE_REL_STD
    assert fit.values[0] == 80.0 and math.isnan(fit.std[0])
    assert "not identifiable from this log" in fit.message
    assert fit.values[1] == pytest.approx(0.06, rel=0.01)


@pytest.mark.slow
def test_identify_reversals_refuses_an_unknown_structure_and_a_log_without_the_pd(rig_log):
    log, _ = rig_log
    with pytest.raises(ValueError, match="model: expected one of"):
        identify_reversals(log, structure="dahl")
    meta = copy.deepcopy(log.meta)
    del meta["extra"]["collector"]
    with pytest.raises(ValueError, match="no 'extra.collector'"):
        identify_reversals(dataclasses.replace(log, meta=meta), structure="stribeck")


def test_collector_info_names_a_malformed_sidecar_field():
    """The sidecar's collection PD is read with ``ctrl.rig.collect.collector_fields`` (the
    parser the validation run's controller uses), the plant's delay and torque limit here."""
    col = {"kp_Nm_per_rad": [10.0, 10.0, 10.0], "kd_Nms_per_rad": [0.1, 0.1, 0.1],
           "velocity_filter_alpha": 0.5, "control_period_s": 1e-3}
    meta = {"extra": {"collector": col, "plant": {"delay": 1, "torque_limit": 5.0}}}
    info = oe.collector_info(meta, "log.json")
    assert info.delay == 1 and info.torque_limit == 5.0 and info.dt == 1e-3
    bad = copy.deepcopy(meta)
    bad["extra"]["collector"]["kp_Nm_per_rad"] = [10.0, float("nan"), 10.0]
    with pytest.raises(ValueError, match=r"log\.json: sidecar 'extra\.collector': "
                                         r"kp_Nm_per_rad: expected 3 finite gains >= 0"):
        oe.collector_info(bad, "log.json")
    bad = copy.deepcopy(meta)
    bad["extra"]["plant"]["torque_limit"] = 0.0
    with pytest.raises(ValueError, match=r"log\.json: sidecar 'extra\.plant\.torque_limit'"):
        oe.collector_info(bad, "log.json")


def test_reference_rates_from_the_profile_or_sixth_order_differences():
    """The PD replay needs the reference rates, which logs do not hold: exact from a named
    built-in profile, else sixth-order differences, whose error on the ISO reference at 1 kHz
    is ~1e-11 rad/s (second-order ones: 7e-5 rad/s, enough to bias the Stribeck fit)."""
    from ident.logs.runlog import RunLog, make_meta

    prof = ident.iso14242_walking()
    t = np.arange(1500) / 1000.0
    q, qd, _, load = (np.asarray(v) for v in prof(t))
    meta = make_meta("iso14242-walking", 1.0, source="synthetic", torque_timing="period",
                     load_timing="period")
    log = RunLog(t=t, theta=np.zeros((1500, 3)), tau=np.zeros((1500, 3)), load=load,
                 attitude=np.stack([q, q], axis=1), ref_q=q, ref_load=load, meta=meta)
    got, how = oe.reference_rates(log)
    assert how == "profile"
    np.testing.assert_array_equal(got, qd)
    other = dataclasses.replace(log, meta={**meta, "profile": {"name": "lab-cycle",
                                                               "period_s": 1.0}})
    got, how = oe.reference_rates(other)
    assert how == "differences"
    np.testing.assert_allclose(got[3:-3], qd[3:-3], atol=1e-8)
    # the three samples at each end fall back to second-order one-sided differences (no
    # window starts there: SETTLE = 20)
    np.testing.assert_allclose(got, qd, atol=1e-4)
    # a logged reference that is not the named profile's (another phase) is differenced
    shifted = dataclasses.replace(log, ref_q=np.roll(q, 7, axis=0))
    assert oe.reference_rates(shifted)[1] == "differences"


@pytest.mark.slow
def test_the_training_windows_depend_on_the_kinematics_alone(rig_log):
    """identify_reversals makes the output error's windows with the nominal parameters before
    the inverse model, for its warm-up and for the fit: other inertias and friction give the
    same arrays bit for bit (hipsim identify's test checks the warm-up's programs are the
    ones the stages call)."""
    from ctrl.sysid import reversal

    log, _ = rig_log
    info = oe.collector_info(log.meta)
    nominal = ident.default_params()
    train, data = reversal._training_windows(log, "stribeck", nominal, ident.PrepConfig(),
                                             info, {}, "log")
    other = nominal.replace(lever_mass=2 * nominal.lever_mass,
                            screw_coulomb=3 * nominal.screw_coulomb)
    assert reversal._same_kinematics(other, nominal)
    again, _ = oe.oe_data_from_log(train, other, info)
    for a, b in zip(data, again, strict=True):
        assert np.array_equal(np.asarray(a), np.asarray(b))
    assert not reversal._same_kinematics(
        nominal.replace(lever_length=1.01 * nominal.lever_length), nominal)
