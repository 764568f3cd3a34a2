"""Tracking metrics against closed forms on synthetic runs."""

from types import SimpleNamespace

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ctrl.compare.metrics import TrackingMetrics, format_metrics, metrics_from_sim, tracking_metrics

DT = 1e-3
N = 2000  # two periods of 1 s
T = np.arange(N) * DT
W = 2 * np.pi  # 1 Hz


def _run(err_amp=(0.01, 0.02, 0.03), tau_amp=(0.1, 0.2, 0.3), limit=0.25):
    """Reference FE = sin(w t), AA = cos(w t), IER = 0.5 sin(2 w t); the attitude lags it by
    a sinusoidal error of known amplitude on m2 and a constant error on m1."""
    ref_q = np.stack([np.sin(W * T), np.cos(W * T), 0.5 * np.sin(2 * W * T)], -1)
    ref_qd = np.stack([W * np.cos(W * T), -W * np.sin(W * T), W * np.cos(2 * W * T)], -1)
    e2 = np.asarray(err_amp) * np.sin(3 * W * T)[:, None]
    e1 = np.full((N, 3), 0.004)
    att = np.stack([ref_q - e1, ref_q - e2], axis=1)
    tau = np.clip(np.asarray(tau_amp) * np.sin(W * T)[:, None], -limit, limit)
    return ref_q, ref_qd, att, tau


def test_rms_max_closed_form():
    ref_q, ref_qd, att, tau = _run()
    m = tracking_metrics(T, att, ref_q, ref_qd, tau, 0.25)
    amp = np.rad2deg([0.01, 0.02, 0.03])
    # whole periods of sin(3 w t) sampled 1000 times per second: mean of sin^2 is exactly 1/2
    # (discrete orthogonality), so round-off is the only error
    np.testing.assert_allclose(m.rms_deg[1], amp / np.sqrt(2), rtol=1e-12)
    np.testing.assert_allclose(m.rms_deg[0], np.rad2deg(0.004), rtol=1e-12)
    # max of |sin(3 w t)| on the 1 ms grid: 3 w t = pi/2 falls on t = 1/12 s, not on the
    # grid; the nearest sample is 1/3 ms off, |sin| >= cos(3 w 1/3 ms) = 1 - 2e-5
    np.testing.assert_allclose(m.max_deg[1], amp, rtol=3e-5)
    np.testing.assert_allclose(m.rms_norm_deg[1], np.sqrt(np.sum(amp**2) / 2), rtol=1e-12)
    np.testing.assert_allclose(m.rms_norm_deg[0], np.sqrt(3) * np.rad2deg(0.004), rtol=1e-12)


def test_reversals():
    ref_q, ref_qd, att, tau = _run()
    m = tracking_metrics(T, att, ref_q, ref_qd, tau, 0.25)
    # FE rate cos(w t) and AA rate -sin(w t) change sign twice per period, IER (2 w) 4 times;
    # AA's rate starts at exactly 0 (counted as "not > 0"), so its first crossing is at 0.5 s
    np.testing.assert_array_equal(np.asarray(m.n_reversals), [4, 3, 8])
    # m1's error is constant: its mean at the reversals is that constant
    np.testing.assert_allclose(m.reversal_deg[0], np.rad2deg(0.004), rtol=1e-12)
    # m2's error 0.01 sin(3 w t) at the FE reversals t = 0.25 + 0.5 k (+ first sample after):
    # |sin(3 w t)| = 1 there to within the 1 ms sample offset (cos(3 w 1 ms) = 1 - 1.8e-4)
    np.testing.assert_allclose(m.reversal_deg[1, 0], np.rad2deg(0.01), rtol=2e-4)


def test_no_reversal_is_nan_and_window():
    ref_q, ref_qd, att, tau = _run()
    ref_qd = ref_qd.copy()
    ref_qd[:, 2] = 1.0  # IER rate never changes sign
    m = tracking_metrics(T, att, ref_q, ref_qd, tau, 0.25)
    assert int(m.n_reversals[2]) == 0 and np.isnan(m.reversal_deg[0, 2])
    assert "n/a" in format_metrics(m, "x")
    # the window t >= 1 s keeps the second period: same RMS (whole period), half the time
    mw = tracking_metrics(T, att, ref_q, ref_qd, tau, 0.25, t_start=1.0)
    np.testing.assert_allclose(mw.rms_deg, m.rms_deg, rtol=1e-12)
    np.testing.assert_allclose(float(mw.duration_s), 1.0, rtol=1e-12)
    assert int(mw.n_reversals[0]) == 2


def test_torque_metrics():
    ref_q, ref_qd, att, tau = _run(tau_amp=(0.1, 0.2, 0.3), limit=0.25)
    m = tracking_metrics(T, att, ref_q, ref_qd, tau, 0.25)
    # screw 1 never reaches the limit: RMS of a sampled sine over whole periods, a/sqrt(2)
    np.testing.assert_allclose(m.tau_rms[0], 0.1 / np.sqrt(2), rtol=1e-12)
    np.testing.assert_allclose(m.tau_max, [0.1, 0.2, 0.25], rtol=1e-9)
    assert float(m.saturation_fraction[0]) == 0.0 and float(m.saturation_fraction[1]) == 0.0
    # screw 3: |0.3 sin| >= 0.25 for |sin| >= 5/6: fraction 1 - (2/pi) asin(5/6) of the time,
    # to within the 1 ms grid (a few samples per crossing of 2000: 4 crossings x 1 sample)
    expect = 1 - 2 / np.pi * np.arcsin(5 / 6)
    assert abs(float(m.saturation_fraction[2]) - expect) < 4 / N
    np.testing.assert_allclose(m.saturation_s[2], m.saturation_fraction[2] * N * DT, rtol=1e-12)


@pytest.mark.slow
def test_jit_vmap_and_sim_adapter():
    ref_q, ref_qd, att, tau = _run()
    f = jax.jit(tracking_metrics)
    m = f(T, att, ref_q, ref_qd, tau, 0.25)
    m_ref = tracking_metrics(T, att, ref_q, ref_qd, tau, 0.25)
    jax.tree.map(lambda a, b: np.testing.assert_allclose(a, b, rtol=1e-12), m, m_ref)
    # a batch of two runs (the second with twice the error) in one vmap
    att2 = np.stack([att, ref_q[:, None, :] - 2 * (ref_q[:, None, :] - att)])
    mb = jax.vmap(tracking_metrics, in_axes=(None, 0, None, None, None, None))(
        T, att2, ref_q, ref_qd, tau, 0.25)
    np.testing.assert_allclose(mb.rms_deg[1], 2 * mb.rms_deg[0], rtol=1e-12)

    # the fields of ctrl.rig.closed_loop.SimResult that the adapter reads; the true q is m2's
    sim = SimpleNamespace(t=T, q=jnp.asarray(att[:, 1]), tau=jnp.asarray(tau),
                          ref=SimpleNamespace(q=jnp.asarray(ref_q), qd=jnp.asarray(ref_qd)),
                          meas=SimpleNamespace(attitude=jnp.asarray(att)))
    mt = metrics_from_sim(sim, 0.25, attitude="true")
    np.testing.assert_allclose(mt.rms_deg[0], m.rms_deg[1], rtol=1e-12)  # both = true (m2)
    mm = metrics_from_sim(sim, 0.25, attitude="measured")
    np.testing.assert_allclose(mm.rms_deg, m.rms_deg, rtol=1e-12)
    assert isinstance(mm, TrackingMetrics)
    with pytest.raises(ValueError, match="attitude"):
        metrics_from_sim(sim, 0.25, attitude="ahrs")


@pytest.mark.parametrize("which", ["t", "attitude", "tau"])
def test_bad_shapes(which):
    ref_q, ref_qd, att, tau = _run()
    args = {"t": T, "attitude": att, "ref_q": ref_q, "ref_qd": ref_qd, "tau": tau}
    args[which] = args[which][:-1]
    with pytest.raises(ValueError, match="must have shape"):
        tracking_metrics(torque_limit=0.25, **args)


def test_empty_window():
    ref_q, ref_qd, att, tau = _run()
    with pytest.raises(ValueError, match="empty window"):
        tracking_metrics(T, att, ref_q, ref_qd, tau, 0.25, t_start=5.0)
