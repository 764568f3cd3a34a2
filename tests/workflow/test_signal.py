"""Signal processing: smoothers against closed forms, FK round trips, IdentData from a log."""

import math

import numpy as np
import pytest
from scipy import integrate
from scipy import signal as sps

from ident.fit.data import IdentData
from ident.logs.runlog import RunLog, make_meta
from ident.workflow import signal as sg

FS = 1000.0  # [Hz] the rig's log rate
FC = 20.0  # [Hz] the default cutoff
N = 3000  # 3 ISO cycles of 1 s
TRIM = int(4 / FC * FS)  # the default trim 4 / fc, in samples


@pytest.fixture(scope="module")
def truth(params, iso):
    t = np.arange(N) / FS
    th, thd, thdd = sg.profile_screw_angles(params, iso, t)
    q, qd, qdd = (np.asarray(v) for v in iso.angles(t))
    return dict(t=t, th=th, thd=thd, thdd=thdd, q=q, qd=qd, qdd=qdd, load=np.asarray(iso.load(t)))


def _rel(err, ref, keep=slice(TRIM, N - TRIM)):
    return math.sqrt(np.mean(err[keep] ** 2) / np.mean(ref[keep] ** 2))


def _butter_noise_std(sigma, deriv, fc=FC, order=4):
    """Std of derivative ``deriv`` of white noise (std sigma) after butter_derivatives:
    sqrt(2 sigma^2 / fs int_0^{fs/2} |H(f)|^4 |D(f)|^2 df), H the one-pass Butterworth
    response (filtfilt squares it), D the five-point stencil's response."""
    sos = sps.butter(order, fc, fs=FS, output="sos")
    f, H = sps.sosfreqz(sos, worN=20000, fs=FS)
    h, om = 1 / FS, 2 * np.pi * f / FS
    D = [np.ones_like(om), (8 * np.sin(om) - np.sin(2 * om)) / (6 * h),
         (-2 * np.cos(2 * om) + 32 * np.cos(om) - 30) / (12 * h * h)][deriv]
    return math.sqrt(2 * sigma**2 / FS * np.trapezoid(np.abs(H) ** 4 * D**2, f))


def _wiener_noise_std(sigma, deriv, d, fc=FC):
    """The same for the RTS smoother: gain 1 / (1 + (f/fc)^(2d)), exact derivative."""
    g = lambda f: (2 * np.pi * f) ** (2 * deriv) / (1 + (f / fc) ** (2 * d)) ** 2  # noqa: E731
    return math.sqrt(2 * sigma**2 / FS * integrate.quad(g, 0, FS / 2, limit=200)[0])


# ------------------------------------------------------------------------------ smoothers

# Noise-free theta of the ISO cycle: its harmonics fall off fast (the 5th holds 0.4 % of the
# motion), so the error is the filter's pass-band gain error at the 4th-5th harmonic:
# (5/20)^8 = 1.5e-5 for an 8th-order roll-off (Butterworth 4 filtfilt, Kalman "cj"),
# (5/20)^6 = 2.4e-4 for the 6th-order "ca" model. The stencils add (w h)^4 / 30 ~ 3e-8.
@pytest.mark.parametrize("method, bound", [("butter", 1.5e-5), ("cj", 1.5e-5), ("ca", 2.4e-4)])
def test_smoothers_exact_on_band_limited_truth(truth, method, bound):
    x = truth["th"]
    if method == "butter":
        out = sg.butter_derivatives(x, FS, FC)
    else:
        out = sg.kalman_derivatives(x, FS, 1e-4, cutoff_hz=FC, model=method)
    for est, ref in zip(out, (truth["th"], truth["thd"], truth["thdd"]), strict=True):
        assert _rel(est - ref, ref) < bound


# White noise only: the derivative noise matches the integral of its spectrum. 20000 samples
# hold ~400 correlation lengths (fs/fc = 50 samples), so a measured RMS scatters by
# ~1/sqrt(800) = 3.5 %; 12 % is 3.5 sigma.
@pytest.mark.parametrize("method", ["butter", "ca", "cj"])
def test_noise_gain_matches_theory(method):
    sigma = 0.01
    x = sigma * np.random.default_rng(0).standard_normal((20000, 3))
    if method == "butter":
        out = sg.butter_derivatives(x, FS, FC)
        want = [_butter_noise_std(sigma, k) for k in range(3)]
    else:
        out = sg.kalman_derivatives(x, FS, sigma, cutoff_hz=FC, model=method)
        want = [_wiener_noise_std(sigma, k, {"ca": 3, "cj": 4}[method]) for k in range(3)]
    for est, w in zip(out, want, strict=True):
        got = math.sqrt(np.mean(est[500:-500] ** 2))
        assert abs(got / w - 1) < 0.12


# The RTS smoother with q = R h (2 pi fc)^(2d) is the Wiener filter 1 / (1 + (f/fc)^(2d)).
# Sampling aliases (f/fs)^(2d) ~ 1e-10 of the spectrum: the gains agree to 1e-6 easily.
@pytest.mark.parametrize("model, d", [("ca", 3), ("cj", 4)])
def test_kalman_cutoff_is_wiener_gain(model, d):
    t = np.arange(4000) / FS
    for f in (FC / 2, FC, 2 * FC):
        y = sg.kalman_derivatives(np.sin(2 * np.pi * f * t), FS, 1e-3, cutoff_hz=FC, model=model)
        amp = math.sqrt(2 * np.mean(y[0][1000:3000, 0] ** 2))
        assert abs(amp - 1 / (1 + (f / FC) ** (2 * d))) < 1e-6


# filterpy is the reference. Same equations; the vectorised one switches to the converged
# gain (relative change < 1e-13) and runs it through lfilter, so agreement is at round-off
# of the reference itself: its RTS smoother inverts the prior covariance, whose condition
# number is 1e9 (ca) and 2.7e13 (cj) here, so its last digits depend on the LAPACK build.
# Observed on the second derivative (the smallest-variance state, at the smoother's end):
# 4e-11 (ca) and 0.8-1.25e-9 (cj, numpy 2.4 / OpenBLAS; 1e-11 with an earlier build).
# Tolerances 1e-9 (ca, 25x) and 1e-8 (cj, 8x) relative to the largest value.
@pytest.mark.parametrize("model", ["ca", "cj"])
@pytest.mark.parametrize("n", [150, 700])
def test_kalman_equals_filterpy(model, n):
    rng = np.random.default_rng(1)
    t = np.arange(n) / FS
    x = np.stack([300 + 60 * np.sin(2 * np.pi * t), 5 * np.cos(6 * np.pi * t), t], axis=1)
    std = np.array([1e-3, 1e-2, 1e-4])
    x = x + std * rng.standard_normal(x.shape)
    fast = sg.kalman_derivatives(x, FS, std, cutoff_hz=FC, model=model)
    ref = sg.kalman_derivatives_filterpy(x, FS, std, cutoff_hz=FC, model=model)
    rel = {"ca": 1e-9, "cj": 1e-8}[model]
    for a, b in zip(fast, ref, strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=rel * np.abs(b).max())


# A local cubic fit reproduces a cubic exactly, ends included (polynomial end mode); only
# round-off of ~1e5-sized values differenced twice over a 1 ms step remains.
def test_savgol_exact_on_cubic():
    t = np.arange(500) / FS
    x = 3 + 40 * t - 200 * t**2 + 900 * t**3
    xf, xd, xdd = sg.savgol_derivatives(x, FS, FC)
    np.testing.assert_allclose(xf[:, 0], x, atol=1e-9)
    np.testing.assert_allclose(xd[:, 0], 40 - 400 * t + 2700 * t**2, atol=1e-6)
    np.testing.assert_allclose(xdd[:, 0], -400 + 5400 * t, atol=1e-3)


# The modal (lfilter) recursion against the plain loop, at a low cutoff (2 Hz: the balanced
# modal matrix has condition ~500) and a high one (100 Hz): round-off ~1e-13, bound 1e-10.
@pytest.mark.parametrize("model", ["ca", "cj"])
@pytest.mark.parametrize("fc", [2.0, 100.0])
def test_lti_recursion_equals_loop(model, fc):
    x, R, Q, F, P0, _ = sg._kalman_setup(np.zeros((10, 2)), FS, [1e-3, 1e-2], None, fc, model)
    K, C, m = sg._gains(F, Q, R, P0, 10**5)
    A = (np.eye(F.shape[0]) - K[-1][:, :, None] * np.eye(F.shape[0])[0]) @ F
    rng = np.random.default_rng(4)
    for M in (A, C[-1]):
        u = rng.standard_normal((2000, 2, F.shape[0]))
        s0 = rng.standard_normal((2, F.shape[0]))
        ref, s = np.empty_like(u), s0
        for i in range(u.shape[0]):
            s = np.einsum("kij,kj->ki", M, s) + u[i]
            ref[i] = s
        np.testing.assert_allclose(sg._lti(M, u, s0), ref, rtol=0,
                                   atol=1e-10 * np.abs(ref).max())


def test_savgol_window_matches_cutoff():
    n = sg._savgol_window(FS, FC, 3)
    c = sps.savgol_coeffs(n, 3)
    k = np.arange(n) - n // 2
    gain = lambda w: abs(np.sum(c * np.cos(k * w)))  # noqa: E731
    w = 2 * np.pi * FC / FS
    assert gain(w) <= 0.5
    c2 = sps.savgol_coeffs(n - 2, 3)
    k2 = np.arange(n - 2) - (n - 2) // 2
    assert abs(np.sum(c2 * np.cos(k2 * w))) > 0.5  # shortest such window


def test_smoother_input_errors():
    x = np.zeros((100, 2))
    x[17, 1] = np.nan
    with pytest.raises(ValueError, match="sample 17, column 1"):
        sg.butter_derivatives(x, FS, FC)
    with pytest.raises(ValueError, match="cutoff_hz"):
        sg.butter_derivatives(np.zeros(100), FS, 600.0)
    with pytest.raises(ValueError, match="exactly one"):
        sg.kalman_derivatives(np.zeros(100), FS, 1e-3)
    with pytest.raises(ValueError, match="model"):
        sg.kalman_derivatives(np.zeros(100), FS, 1e-3, cutoff_hz=FC, model="cv")


def test_quantisation_std_closed_form():
    step = 2 * np.pi / 1000
    x = np.linspace(0, 500, 200001)  # many counts, uniformly covered
    err = sg.encoder_quantise(x, 1000) - x
    assert np.abs(err).max() <= step / 2 * (1 + 1e-12)
    # uniform on [-step/2, step/2]: std step / sqrt(12); 2e5 samples: 0.5 % scatter, 2 %
    assert abs(err.std() / sg.quantisation_std(1000) - 1) < 0.02


# --------------------------------------------------------------------------- screw -> gait

# Newton stops at |L_1(q) - L| < 1e-12 m and |dL/dq| ~ 0.1-0.3 m/rad: q to ~1e-11 rad.
def test_fk_round_trip(params, truth):
    q, code = sg.screw_to_gait(params, truth["th"])
    assert (code == 0).all()
    assert np.abs(q - truth["q"]).max() < 1e-10
    q2, _ = sg.screw_to_gait(params, truth["th"], truth["q"] + 0.05)  # attitude-like start
    assert np.abs(q2 - truth["q"]).max() < 1e-10


# The map is exact: only round-off of a 3x3 solve with condition ~10 remains.
def test_gait_rates_exact(params, truth):
    qd, qdd = sg.gait_rates(params, truth["q"], truth["thd"], truth["thdd"])
    assert np.abs(qd - truth["qd"]).max() < 1e-10 * np.abs(truth["qd"]).max()
    assert np.abs(qdd - truth["qdd"]).max() < 1e-10 * np.abs(truth["qdd"]).max()


def test_screw_to_gait_names_bad_sample(params, truth):
    th = truth["th"][:50].copy()
    th[7] = 2 * np.pi * 2.0 / params.screw_lead  # slider at 2 m: no pose reaches it
    with pytest.raises(sg.FKError, match=r"sample 107 .*1 of 50 samples failed"):
        sg.screw_to_gait(params, th, first_sample=100)
    th[7] = np.nan
    with pytest.raises(ValueError, match="theta: non-finite value nan at sample 7"):
        sg.screw_to_gait(params, th)


# ------------------------------------------------------------------------------ from a log


def _log(truth, theta, tau, rng):
    att = np.stack([truth["q"]] * 2, axis=1) + 1e-3 * rng.standard_normal((N, 2, 3))
    return RunLog(t=truth["t"], theta=theta, tau=tau, load=truth["load"], attitude=att,
                  ref_q=truth["q"], ref_load=truth["load"],
                  meta=make_meta("iso14242-walking", 1.0, source="synthetic", seed=0))


@pytest.fixture(scope="module")
def quantised_log(truth):
    rng = np.random.default_rng(2)
    t = truth["t"]
    tau = np.stack([0.3 * np.sin(2 * np.pi * t + k) for k in range(3)], axis=1)
    return _log(truth, sg.encoder_quantise(truth["th"]), tau, rng)


@pytest.mark.parametrize("method", ["butter", "kalman"])
def test_ident_data_from_log_matches_truth(params, truth, quantised_log, method):
    d = sg.ident_data_from_log(quantised_log, params, method=method, torque_timing="instant")
    keep = slice(TRIM, N - TRIM)
    assert d.n_samples == N - 2 * TRIM
    # tau and load untouched and aligned: exactly the log's samples
    np.testing.assert_array_equal(d.tau, quantised_log.tau[keep])
    np.testing.assert_array_equal(d.load, quantised_log.load[keep])
    # quantisation noise alone: predicted relative screw-acceleration error r (2.5e-4); the
    # map to gait coordinates mixes axes of different amplitude (factor ~1.3 in the study);
    # 4 r covers that and the scatter. Rates: 4 times their own prediction. Angles: the
    # smoothed quantisation (2e-6 rad) through dq/dL.
    s = sg.quantisation_std()
    for est, ref, dv in ((d.qd, truth["qd"], 1), (d.qdd, truth["qdd"], 2)):
        pred = _butter_noise_std(s, dv) / math.sqrt(np.mean(truth[("thd", "thdd")[dv - 1]] ** 2))
        assert _rel(est - ref[keep], ref[keep], slice(None)) < 4 * pred
    assert np.abs(d.q - truth["q"][keep]).max() < 2e-5


def test_period_torque_timing_pairs_tau_with_the_motion_half_a_sample_later(
        params, iso, truth, quantised_log):
    """The sidecar default "period" (tau[k] = mean over [t_k, t_k + h)): the motion and
    the load of sample k are those of t_k + h/2, the torque is the log's own."""
    assert quantised_log.meta["torque_timing"] == "period"
    d = sg.ident_data_from_log(quantised_log, params)
    keep = slice(TRIM, N - TRIM)
    np.testing.assert_array_equal(d.tau, quantised_log.tau[keep])
    tm = truth["t"][keep] + 0.5 / FS
    q, qd, qdd = (np.asarray(v) for v in iso.angles(tm))
    # the instant test's bounds, now against the truth at the midpoints ...
    pred = _butter_noise_std(sg.quantisation_std(), 1) / math.sqrt(np.mean(truth["thd"] ** 2))
    err_mid = _rel(d.qd - qd, qd, slice(None))
    assert err_mid < 4 * pred
    assert np.abs(d.q - q).max() < 2e-5
    # ... and the half-sample shift is resolved: against t_k the rate error is that of the
    # lag h/2 (h/2 |qdd| relative to |qd|), many times larger
    err_k = _rel(d.qd - truth["qd"][keep], truth["qd"][keep], slice(None))
    assert err_k > 5 * err_mid
    # the load (piecewise smooth, with corners) interpolated: the cubic error is below 1e-3
    # of a one-sample step except next to the corners, so the median is tiny
    step = np.abs(np.diff(truth["load"])).max()
    assert np.median(np.abs(d.load - np.asarray(iso.load(tm)))) < 1e-3 * step
    with pytest.raises(ValueError, match="torque_timing"):
        sg.ident_data_from_log(quantised_log, params, torque_timing="mean")


def test_load_timing_brings_the_load_to_the_torque_instant(params, quantised_log):
    """A load held over the period ("period", the simulator's) is the period's value: kept as
    it is beside a period torque, moved half a sample earlier beside an instant torque; a
    sampled load ("instant", the default) is interpolated beside a period torque only."""
    assert quantised_log.meta["load_timing"] == "instant"
    keep = slice(TRIM, N - TRIM)
    load = np.asarray(quantised_log.load)
    held = sg.ident_data_from_log(quantised_log, params, load_timing="period")
    np.testing.assert_array_equal(held.load, load[keep])
    sampled = sg.ident_data_from_log(quantised_log, params)  # sidecar: instant
    np.testing.assert_array_equal(sampled.load, sg.midpoints(load)[keep])
    inst = sg.ident_data_from_log(quantised_log, params, torque_timing="instant",
                                  load_timing="period")
    np.testing.assert_array_equal(inst.load, sg.midpoints(load)[TRIM - 1:N - TRIM - 1])
    # the motion does not depend on the load's timing
    np.testing.assert_array_equal(held.qdd, sampled.qdd)
    with pytest.raises(ValueError, match="load_timing"):
        sg.ident_data_from_log(quantised_log, params, load_timing="mean")


def test_midpoints_is_fourth_order():
    """Cubic midpoint interpolation: error 3/128 h^4 |x^(4)| (3 Hz sine at 1 kHz: 3e-9)."""
    t = np.arange(1000) / FS
    w = 2 * np.pi * 3.0
    m = sg.midpoints(np.sin(w * t))
    exact = np.sin(w * (t + 0.5 / FS))
    assert np.abs(m[1:-2] - exact[1:-2]).max() < 1.01 * 3 / 128 * (1 / FS) ** 4 * w**4
    # linear over the first and last interval (h^2/8 |x''|), the last row extrapolated
    # (3 h^2/8 |x''|)
    assert np.abs(m - exact).max() < 1.01 * 3 / 8 * (1 / FS) ** 2 * w**2
    with pytest.raises(ValueError, match="at least 2 samples"):
        sg.midpoints(np.zeros(1))


# A one-sample shift of a 1 Hz, 0.3 N m sine moves it by 2 pi 1e-3 0.3 = 2e-3 N m. The
# zero-phase filter changes it by (1/20)^8 relative in the interior; the end transient of the
# odd extension decays tenfold per 1/fc, from 2e-4 N m at the end to 2e-8 N m at the trim
# (4/fc, measured); 1e-7 N m allows 5x and still sits 2e4 below a one-sample shift.
def test_filter_tau_keeps_alignment(params, truth, quantised_log):
    d = sg.ident_data_from_log(quantised_log, params, filter_tau=True, filter_load=True)
    keep = slice(TRIM, N - TRIM)
    assert np.abs(d.tau - quantised_log.tau[keep]).max() < 1e-7
    # the load's corners get rounded (documented ~60 N); alignment: error well below a shift
    shift = np.abs(np.diff(truth["load"])).max()
    assert np.median(np.abs(d.load - truth["load"][keep])) < shift


# Attitude = exact gait angles (plus 1e-3 rad noise): the rates carry that noise through the
# smoother; 4x its predicted std (relative to the signal) bounds the error.
def test_attitude_derivatives(truth, quantised_log):
    att, att_d, att_dd = sg.attitude_derivatives(quantised_log)
    assert att.shape == att_d.shape == att_dd.shape == (N, 2, 3)
    keep = slice(TRIM, N - TRIM)
    for j in range(2):
        for est, ref, dv in ((att_d, truth["qd"], 1), (att_dd, truth["qdd"], 2)):
            pred = _butter_noise_std(1e-3, dv) / math.sqrt(np.mean(ref[keep, 0] ** 2))
            assert _rel(est[:, j, 0] - ref[:, 0], ref[:, 0]) < 4 * pred


def test_ident_data_from_log_names_glitch(params, truth):
    th = sg.encoder_quantise(truth["th"])
    # an encoder offset of 0.5 m of travel from sample 1500 on (a reset): the sliders would
    # sit above 1 m, out of reach. (A one-sample spike is smoothed into a harmless bump;
    # catching spikes is the log validator's job.)
    th[1500:, 1] += 2 * np.pi * 0.5 / params.screw_lead
    log = _log(truth, th, np.zeros((N, 3)), np.random.default_rng(3))
    with pytest.raises(sg.FKError) as err:
        sg.ident_data_from_log(log, params)
    i = int(str(err.value).split("sample ")[1].split(" ")[0])
    # the filter rounds the step over its step response, a few 1/fc (50 ms) long
    assert abs(i - 1500) < 3 * FS / FC


def test_ident_data_from_log_options(params, quantised_log):
    with pytest.raises(ValueError, match="method"):
        sg.ident_data_from_log(quantised_log, params, method="spline")
    with pytest.raises(ValueError, match="trim_s"):
        sg.ident_data_from_log(quantised_log, params, trim_s=1.6)
    d = sg.ident_data_from_log(quantised_log, params, trim_s=0.5, warm_start="home")
    assert d.n_samples == N - 1000
    # a wild AHRS start (2 rad: outside the FK's gait-angle domain) falls back to home
    cols = quantised_log.to_columns()
    cols["fe1_rad"] = np.full(N, 2.0)
    bad_att = RunLog.from_columns(cols, quantised_log.meta)
    d2 = sg.ident_data_from_log(bad_att, params, trim_s=0.5)
    np.testing.assert_allclose(d2.q, d.q, rtol=0, atol=1e-10)  # same FK solution
    with pytest.raises(ValueError, match="warm_start"):
        sg.ident_data_from_log(quantised_log, params, warm_start="ahrs")


# ------------------------------------------------------------------------------ IdentData


def _data(n):
    r = np.arange(n, dtype=float)
    return IdentData(q=np.stack([r] * 3, 1), qd=np.ones((n, 3)), qdd=np.ones((n, 3)),
                     load=r.copy(), tau=np.zeros((n, 3)))


def test_ident_data_validate_names_field_and_sample():
    d = _data(10)
    assert d.validate() is d
    bad = d.tau.copy()
    bad[4, 2] = np.inf
    with pytest.raises(ValueError, match=r"IdentData.tau: non-finite value inf at sample 4, "
                                         r"column 2"):
        d._replace(tau=bad).validate()
    with pytest.raises(ValueError, match=r"IdentData.load: has 9 samples"):
        d._replace(load=d.load[:9]).validate()
    with pytest.raises(ValueError, match=r"IdentData.qd: expected shape \(N, 3\)"):
        d._replace(qd=np.ones((10, 2))).validate()


def test_ident_data_concatenate_subsample():
    a, b = _data(10), _data(5)
    c = IdentData.concatenate([a, b])
    assert c.n_samples == 15
    np.testing.assert_array_equal(c.load, np.r_[a.load, b.load])
    s = c.subsample(4, offset=1)
    np.testing.assert_array_equal(s.load, c.load[1::4])
    with pytest.raises(ValueError, match="part 1"):
        IdentData.concatenate([a, b._replace(q=b.q[:, :2])])
    with pytest.raises(ValueError, match="step"):
        a.subsample(0)


def test_ident_data_select():
    d = _data(10)
    mask = np.arange(10) % 3 == 0
    s = d.select(mask)
    assert s.n_samples == 4
    for f in IdentData._fields:
        np.testing.assert_array_equal(getattr(s, f), np.asarray(getattr(d, f))[mask])
    with pytest.raises(ValueError, match="boolean mask of shape"):
        d.select(np.arange(10))  # indices are not a mask
    with pytest.raises(ValueError, match=r"shape \(10,\)"):
        d.select(mask[:5])
