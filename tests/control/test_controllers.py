"""Estimators, controller pieces and closed-loop tracking on the simulated rig.

Closed-loop runs use ``ctrl.rig.closed_loop`` with ideal sensors, the ``"smooth"`` friction law
(the plant then has exactly the model's structure), 1 sample of delay, and a slow sinusoid
(``sinusoid_profile`` with a 2 s period: FE 0.5 Hz, IER 1 Hz). All controllers sit in one
``controller_bank``, so every run (other controller, plant or sensors) reuses one compiled
program.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ident
from ctrl.control import controllers as C
from ctrl.control import estimators as E
from ctrl.control.gains import design_gains
from ctrl.rig.closed_loop import n_steps_of, sim_init, sim_run
from ctrl.rig.plant import PlantConfig
from ctrl.rig.sensors import SensorConfig
from ctrl.rig.types import Measurement, Reference
from ident.model.dynamics import inverse_dynamics_core, torque
from ident.model.transmission import screw_jacobian

DT = 1e-3
N_CYCLES = 0.5  # 1 s of the 2 s sinusoid (it holds an FE and an IER reversal after T_START)
T_START = 0.4  # s; the slowest closed-loop mode decays at >= 30 /s: e^-12 left by then


# ---- fixtures -------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def params():
    return ident.default_params()


@pytest.fixture(scope="module")
def rigid(params):
    return C.rigid_body_params(params)


@pytest.fixture(scope="module")
def friction_params(params):
    # the identified model's structure: eq. 16 (paper values) + screw and slider Coulomb and
    # viscous friction, of the size the paper's measured torques suggest (~0.2-0.3 N m)
    return params.replace(screw_coulomb=[0.20, 0.18, 0.16], screw_viscous=[4e-4, 4e-4, 3e-4],
                          slider_coulomb=[30.0, 30.0, 25.0], slider_viscous=[60.0, 60.0, 50.0])


@pytest.fixture(scope="module")
def design(params):
    return design_gains(params)


@pytest.fixture(scope="module")
def profile():
    return ident.sinusoid_profile(period=2.0)


def _plant(p):
    # 2 RK4 sub-steps (h = 0.5 ms): the stiffest term, the screw Coulomb smooth sign
    # (0.2 N m / 0.5 rad/s over ~1.5e-4 kg m^2: 2.7e3 /s), gives h lambda = 1.3 < 2.78
    return PlantConfig(params=p, sign_width=jnp.asarray(0.25), lugre_sigma0=jnp.zeros(3),
                       lugre_sigma1=jnp.zeros(3), torque_limit=jnp.asarray(5.0),
                       hydraulic_tau=jnp.asarray(0.01), hydraulic_noise=jnp.asarray(0.0),
                       friction_law="smooth", delay=1, substeps=2)


KINDS = ("plain", "workspace", "augmented_rigid", "computed_torque", "augmented_oracle")


@pytest.fixture(scope="module")
def bank(rigid, friction_params, design):
    # every controller in one bank: one compiled closed loop for all runs (the plant
    # dominates the compile time); the index in the carry picks the controller
    parts = {
        "plain": C.plain_pd(rigid, design),
        "workspace": C.plain_workspace_pd(rigid, design),
        # on the friction-free plant the rigid-body model *is* the truth (oracle); on the
        # friction plant it is rigid_body_params(friction_params), the rigid variant
        "augmented_rigid": C.augmented_rigid(rigid, design),
        "computed_torque": C.computed_torque_oracle(rigid, design),
        "augmented_oracle": C.augmented_oracle(friction_params, design),
    }
    assert tuple(parts) == KINDS
    return C.controller_bank(*parts.values())


def _run(p, bank, kind, profile, sensors=None):
    cfg, sens, key = _plant(p), sensors or SensorConfig.ideal(), jax.random.PRNGKey(0)
    carry = sim_init(cfg, bank, profile, key, sens)
    carry = carry._replace(ctrl=C.select(carry.ctrl, KINDS.index(kind)))
    n = n_steps_of(profile, N_CYCLES)
    return sim_run(cfg, bank, profile, key, sens, carry, 0, n)[1]


def _err(res):
    """Gait-angle error (N_window, 3) [rad] after the transient."""
    keep = np.asarray(res.t) >= T_START
    return np.asarray(res.ref.q - res.q)[keep]


@pytest.fixture(scope="module")
def ideal_runs(rigid, bank, profile):
    return {k: _run(rigid, bank, k, profile) for k in KINDS[:4]}


# ---- estimators -----------------------------------------------------------------------------


@pytest.mark.parametrize("fn, zeta", [(200.0, 0.7), (80.0, 1.0), (150.0, 1.5)])
def test_alpha_beta_poles(fn, zeta):
    g = E.alpha_beta_gains(fn, zeta, DT)
    roots = np.sort_complex(np.roots([1.0, -(2 - g.alpha - g.beta), 1 - g.alpha]))
    s = np.roots([1.0, 2 * zeta * 2 * np.pi * fn, (2 * np.pi * fn) ** 2])
    # exp of the continuous poles; both sides are O(1) numbers: 1e-12 absolute is round-off,
    # except at the double root of zeta = 1, where a 1e-16 coefficient error moves the roots
    # by sqrt(1e-16) = 1e-8: 1e-7 there
    want = np.sort_complex(np.exp(s * DT).astype(complex))
    np.testing.assert_allclose(roots, want, atol=1e-7 if zeta == 1.0 else 1e-12)
    F, _, _, _ = E.alpha_beta_matrices(g)
    np.testing.assert_allclose(np.sort_complex(np.linalg.eigvals(F)), want, atol=1e-7)


@pytest.mark.slow
def test_alpha_beta_ramp_and_acceleration_lag(design):
    g = design.estimator
    f = E.alpha_beta(g)
    k = jnp.arange(400.0)
    # a ramp from a correct start is tracked exactly (type 2: zero innovation every sample)
    y = 3.0 + 2.5 * k * DT
    s = f.init(y[0], 2.5)

    def scan(s, yk):
        s = f.update(s, yk)
        return s, (s.x, s.v)

    _, (x, v) = jax.lax.scan(scan, s, y)
    np.testing.assert_allclose(x, y, rtol=0, atol=1e-12)
    np.testing.assert_allclose(v, 2.5, rtol=1e-12)
    # constant acceleration a: the rate estimate lags by a dt (alpha/beta - 1/2) in steady
    # state (module docstring); the transient decays as |z| = 0.42 per sample, gone at 400
    a = 7.0
    y = 0.5 * a * (k * DT) ** 2
    _, (x, v) = jax.lax.scan(scan, f.init(y[0], 0.0), y)
    lag = DT * (g.alpha / g.beta - 0.5)
    np.testing.assert_allclose(v[-1], a * k[-1] * DT - a * lag, rtol=1e-10)
    gain, delay = E.alpha_beta_response(g, np.array([0.01]))
    # at 0.01 Hz the frequency-dependent part of the delay is O((w tau)^2) ~ 1e-9
    np.testing.assert_allclose(delay, lag, rtol=1e-6)
    np.testing.assert_allclose(gain, 1.0, atol=1e-6)


@pytest.mark.slow
def test_alpha_beta_noise_gain_is_the_impulse_response_energy(design):
    g = design.estimator
    f = E.alpha_beta(g)
    y = jnp.zeros(300).at[0].set(1.0)
    _, v = jax.lax.scan(lambda s, yk: (f.update(s, yk), f.update(s, yk).v),
                        f.init(0.0, 0.0), y)
    # the impulse response decays as 0.87^k (|z| of the poles): 300 samples leave < 1e-15
    np.testing.assert_allclose(np.sqrt(np.sum(np.asarray(v) ** 2)),
                               E.alpha_beta_noise_gain(g), rtol=1e-10)


def test_alpha_beta_bad_arguments():
    with pytest.raises(ValueError, match="Nyquist"):
        E.alpha_beta_gains(500.0, 0.7, DT)
    with pytest.raises(ValueError, match="> 0"):
        E.alpha_beta_gains(100.0, 0.0, DT)


@pytest.mark.slow
def test_encoder_pose(params, profile):
    q_true, qd, _ = profile.angles(jnp.asarray(0.3))
    th = jax.jit(C.reference_screw)(params, Reference(q_true, qd, qd, jnp.asarray(0.0)))[0]
    init, update = (jax.jit(f) for f in E.encoder_pose(params, n_iter=2))
    # from the home pose (0.3 rad away) the 12 init iterations converge to round-off
    np.testing.assert_allclose(init(th, jnp.zeros(3)), q_true, atol=1e-12)
    # warm start one sample away (|qd| dt ~ 1e-3 rad): two Newton steps give ~(1e-3)^4
    q, jth = update(q_true - qd * DT, th)
    np.testing.assert_allclose(q, q_true, atol=1e-11)
    # J_theta of the iterate before the last step, ~1e-6 rad away: O(1e-6) relative (~90)
    np.testing.assert_allclose(jth, jax.jit(screw_jacobian)(params, q_true), rtol=0,
                               atol=1e-3)


# ---- controller pieces (one sample, exact identities) ---------------------------------------


def _ref_meas(params, profile, t=0.4, load=1500.0):
    q, qd, qdd = profile.angles(jnp.asarray(t))
    ref = Reference(q=q, qd=qd, qdd=qdd, load=jnp.asarray(load))
    th, _ = C.reference_screw(params, ref)
    meas = Measurement(theta=th, attitude=jnp.stack([q, q]), load=jnp.asarray(load),
                       tau=jnp.zeros(3))
    return ref, meas


@pytest.mark.slow
def test_joint_pd_first_sample(params, design, profile):
    ref, meas = _ref_meas(params, profile)
    delta = jnp.asarray([1e-3, -2e-3, 5e-4])
    meas = meas._replace(theta=meas.theta - delta)
    c = C.plain_pd(params, design)
    tau, _ = c.update(c.init(ref, meas), 0.0, meas, ref)
    # init makes the first error-rate estimate exactly zero: tau = Kp delta (round-off of
    # screw angles ~400 rad: 1e-13 rad, times Kp ~ 2.5)
    np.testing.assert_allclose(tau, design.kp * delta, rtol=0, atol=1e-12)


@pytest.mark.slow
def test_workspace_pd_virtual_power(params, design, profile):
    ref, meas = _ref_meas(params, profile)
    dq = jnp.asarray([2e-3, -1e-3, 1.5e-3])
    meas = meas._replace(attitude=meas.attitude - dq)  # both platforms lag by dq
    c = C.plain_workspace_pd(params, design)  # controls m2
    tau, _ = c.update(c.init(ref, meas), 0.0, meas, ref)
    g = C.workspace_gains(params, design.joint_gains(), design.q0)
    gen = g.kp @ dq
    jth = screw_jacobian(params, meas.attitude[1])
    # virtual power: tau . (J_theta v) = Q . v for every gait rate v
    for v in np.eye(3):
        np.testing.assert_allclose(tau @ (jth @ v), gen @ v, rtol=1e-10)
    # and at the design pose the workspace gains equal the joint gains on J_theta0 dq
    jth0 = screw_jacobian(params, jnp.zeros(3))
    np.testing.assert_allclose(jnp.linalg.solve(jth0.T, g.kp @ dq), design.kp * (jth0 @ dq),
                               rtol=1e-10)
    with pytest.raises(ValueError, match="platform"):
        C.workspace_pd(params, g, design.estimator, platform=2)


@pytest.mark.slow
def test_feedforward_and_preview(friction_params, profile):
    ref, meas = _ref_meas(friction_params, profile, load=2000.0)
    meas = meas._replace(load=jnp.asarray(2100.0))  # the load cell, not the reference load
    ff = C.feedforward(friction_params)
    tau, _ = ff.update(ff.init(ref, meas), 0.0, meas, ref)
    np.testing.assert_allclose(tau, torque(friction_params, ref.q, ref.qd, ref.qdd, 2100.0),
                               rtol=1e-14)
    # preview by h with the exact jerk: the Taylor remainder of q is h^4 |q''''| / 24
    h = 1.5e-3
    t = 0.4
    jerk = jax.jit(jax.jacfwd(lambda s: profile.angles(s)[2]))(jnp.asarray(t))
    r = C.preview(ref, jerk, h)
    q_h, qd_h, qdd_h = profile.angles(jnp.asarray(t + h))
    w4 = (2 * np.pi * 1.0) ** 4  # fastest harmonic (IER, 1 Hz), amplitude < 0.4 rad
    np.testing.assert_allclose(r.q, q_h, atol=0.4 * w4 * h**4 / 24 * 1.01)
    np.testing.assert_allclose(r.qdd, qdd_h, atol=0.4 * w4 * h**2 / 2 * 1.01)


@pytest.mark.slow
def test_computed_torque_on_the_reference(params, design, profile):
    ref, meas = _ref_meas(params, profile)
    c = C.computed_torque(params, design.accel_gains(), design.estimator)
    tau, state = c.update(c.init(ref, meas), 0.0, meas, ref)
    # on the reference: zero error and error rate, so tau = model torque of the reference
    # (the encoder pose converges to ~1e-13 rad)
    np.testing.assert_allclose(state["q"], ref.q, atol=1e-12)
    np.testing.assert_allclose(tau, torque(params, ref.q, ref.qd, ref.qdd, meas.load),
                               rtol=1e-9, atol=1e-12)


@pytest.mark.slow
def test_summed_and_rigid_body(friction_params, design, profile):
    ref, meas = _ref_meas(friction_params, profile)
    meas = meas._replace(theta=meas.theta - 1e-3)
    pd = C.plain_pd(friction_params, design)
    ff = C.feedforward(C.rigid_body_params(friction_params))
    aug = C.augmented_pd(pd, ff)
    t_pd, _ = pd.update(pd.init(ref, meas), 0.0, meas, ref)
    t_ff, _ = ff.update(ff.init(ref, meas), 0.0, meas, ref)
    t_aug, _ = aug.update(aug.init(ref, meas), 0.0, meas, ref)
    np.testing.assert_allclose(t_aug, t_pd + t_ff, rtol=1e-14)
    # rigid body = total minus every friction part
    full = inverse_dynamics_core(friction_params, ref.q, ref.qd, ref.qdd, meas.load)
    np.testing.assert_allclose(t_ff, full.tau - full.friction, rtol=1e-12, atol=1e-15)
    assert float(jnp.max(jnp.abs(full.friction))) > 0.1  # the check is not vacuous
    with pytest.raises(ValueError, match="at least one"):
        C.summed()


@pytest.mark.slow
def test_update_jits_once_and_is_differentiable(params, design, profile):
    ref, meas = _ref_meas(params, profile)
    traces = []

    def step(kp, state, meas, ref):
        traces.append(1)
        c = C.joint_pd(params, C.JointGains(kp=kp, kd=jnp.asarray(design.kd)),
                       design.estimator)
        return c.update(state, 0.0, meas, ref)

    c0 = C.plain_pd(params, design)
    state = c0.init(ref, meas)
    f = jax.jit(step)
    kp = jnp.asarray(design.kp)
    f(kp, state, meas, ref)
    f(2 * kp, state, meas._replace(theta=meas.theta + 1e-3), ref)
    assert len(traces) == 1  # a second call with new values compiles nothing
    # d tau_i / d kp_i = error_i (the controller is built inside the traced function)
    m2 = meas._replace(theta=meas.theta - jnp.asarray([1e-3, 2e-3, 3e-3]))
    jac = jax.jit(jax.jacfwd(lambda k: step(k, state, m2, ref)[0]))(kp)
    np.testing.assert_allclose(jac, np.diag([1e-3, 2e-3, 3e-3]), rtol=1e-9)


# ---- closed loop on the simulated rig -------------------------------------------------------


def _quasi_static_error(res, p, design, workspace):
    """First-order prediction of a PD's tracking error on a slow reference [rad] (N, 3).

    Slow motion: K_p e + K_d e' = tau* (the torque the motion needs), e = tau*/K_p -
    (K_d/K_p) d/dt (tau*/K_p) + O((w/w_n)^2), mapped to gait angles (joint PD:
    e_q = J_theta^-1 e_theta; workspace PD: e_q = K_q^-1 J_theta^T tau* likewise).
    """
    tau_star = np.asarray(jax.jit(torque)(p, res.ref.q, res.ref.qd, res.ref.qdd, res.load))
    jth = np.asarray(jax.jit(screw_jacobian)(p, res.ref.q))
    if workspace:
        g = C.workspace_gains(p, design.joint_gains(), design.q0)
        kq, kqd = np.asarray(g.kp), np.asarray(g.kd)
        e0 = np.linalg.solve(kq, np.einsum("nji,nj->in", jth, tau_star)).T
        return e0 - np.linalg.solve(kq, kqd @ np.gradient(e0, DT, axis=0).T).T
    e0 = tau_star / design.kp
    e1 = e0 - design.kd / design.kp * np.gradient(e0, DT, axis=0)
    return np.linalg.solve(jth, e1[..., None])[..., 0]


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["plain", "workspace"])
def test_pd_tracks_slow_sinusoid_as_predicted(kind, ideal_runs, rigid, design):
    res = ideal_runs[kind]
    e = _err(res)
    keep = np.asarray(res.t) >= T_START
    pred = _quasi_static_error(res, rigid, design, kind == "workspace")[keep]
    scale = np.abs(e).max()
    # neglected: (w/w_n)^2 ~ (1 Hz / 13 Hz)^2 = 0.6 %, the delay/ZOH/filter lag squared and
    # the pose dependence of the workspace gains; 2 % of the largest error covers them
    assert np.abs(e - pred).max() < 0.02 * scale
    # and a tight absolute bound: a PD without feedforward lags by tau*/K_p; here
    # (max tau* ~ 0.3 N m) under 0.2 deg on every axis
    assert np.rad2deg(scale) < 0.2


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["augmented_rigid", "computed_torque"])
def test_model_based_controllers_track_to_near_zero(kind, ideal_runs):
    e = _err(ideal_runs[kind])
    e_pd = _err(ideal_runs["plain"])
    # with the exact model the residual comes only from sampling (the held torque vs its
    # mid-interval value, O((w dt)^2) ~ 4e-5 relative, and the unpreviewed pose/rate terms);
    # 1e-3 of the plain PD's error leaves a wide margin above that and far below any model
    # error (friction or inertia errors of a few percent give >= 1e-2)
    assert np.abs(e).max() < 1e-3 * np.abs(e_pd).max()


@pytest.fixture(scope="module")
def friction_runs(friction_params, bank, profile, ideal_runs):
    n_compiled = sim_run._cache_size()
    out = {k: _run(friction_params, bank, k, profile)
           for k in ("plain", "augmented_rigid", "augmented_oracle")}
    out["reused_compiled"] = sim_run._cache_size() == n_compiled
    return out


@pytest.mark.slow
def test_oracle_feedforward_on_friction_plant(friction_runs):
    assert friction_runs["reused_compiled"]  # same bank, new plant: nothing compiled
    rms = {k: float(np.sqrt(np.mean(_err(v) ** 2))) for k, v in friction_runs.items()
           if k != "reused_compiled"}
    # friction makes the plain PD and the rigid feedforward lag much more than on the ideal
    # plant (0.18 and 0.15 deg RMS); the oracle feedforward (plant = model structure and
    # values) removes it. Its residual is sampling: the eq. 16 moment (~9 N m per platform
    # at 3000 N) turns with the direction of omega, fast where |omega| is small, and the
    # held torque misses that at second order in dt (~5e-5 deg RMS, 3e-4 of the plain PD);
    # the bounds leave a factor 3 above it and stay far below any real model error
    assert rms["augmented_rigid"] < rms["plain"]
    assert rms["augmented_oracle"] < 1e-3 * rms["plain"]
    assert rms["augmented_oracle"] < 1e-2 * rms["augmented_rigid"]


@pytest.mark.slow
def test_encoder_quantisation_noise_on_the_torque(rigid, bank, design, profile, ideal_runs):
    # the controller only sees quantised encoders: its torque noise is the quantisation
    # noise (step / sqrt(12), white) through K_p + K_d H_v(z) (H2 norm, ctrl.estimators)
    sensors = SensorConfig.ideal().replace(encoder_counts=2.0**17)
    res = _run(rigid, bank, "plain", profile, sensors)
    keep = np.asarray(res.t) >= T_START
    d_tau = np.asarray(res.tau_cmd - ideal_runs["plain"].tau_cmd)[keep]
    F, G, Cm, D = E.alpha_beta_matrices(design.estimator)
    P = np.linalg.solve(np.eye(4) - np.kron(F, F), (G @ G.T).ravel()).reshape(2, 2)
    sigma = 2 * np.pi / 2**17 / np.sqrt(12)
    for i in range(3):
        d_all = design.kp[i] + design.kd[i] * D[0, 0]
        c_all = design.kd[i] * Cm
        pred = sigma * np.sqrt(d_all**2 + (c_all @ P @ c_all.T)[0, 0])
        # 600 samples: the standard deviation of a std estimate is ~3 %; the closed loop
        # (the plant's response to the noise torque) and the quantiser's slight colour
        # change it by a few percent more: 15 %
        assert abs(np.std(d_tau[:, i]) / pred - 1) < 0.15
    # the tracking itself is unaffected to within a few quantisation steps
    assert np.abs(_err(res) - _err(ideal_runs["plain"])).max() < 1e-4
