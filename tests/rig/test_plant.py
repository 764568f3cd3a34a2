"""The simulated rig: plant/model agreement, integrator order, actuators, sensors, calibration.

Expensive objects are module-scoped: one short ideal run of the "smooth" plant, one
two-cycle run of the default rig (seed 0 and seed 1) and one jitted integrator.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ident
from ctrl.rig.closed_loop import n_steps_of, simulate
from ctrl.rig.plant import plant_integrate
from ctrl.rig.sensors import SensorConfig
from ctrl.rig.true_rig import (
    PAPER_TORQUE_MAX,
    default_collector,
    default_plant_config,
    default_true_params,
)
from ident.model import friction as fr
from ident.model.dynamics import inverse_dynamics, torque
from ident.model.transmission import screw_state

DT = 1e-3  # [s] control period of the runs below


@pytest.fixture(scope="module")
def iso():
    return ident.iso14242_walking()


@pytest.fixture(scope="module")
def collector(iso):
    return default_collector(iso)


@pytest.fixture(scope="module")
def ideal_run(iso, collector):
    """Smooth plant law with the true params (as the model), no delay, no noise: 0.2 s.

    The torque limit is lowered to 0.6 N m so that the start transient saturates.
    """
    cfg = default_plant_config(friction_law="smooth", delay=0).replace(
        hydraulic_noise=0.0, torque_limit=0.6)
    res = simulate(cfg, collector, iso, 0.2, jax.random.PRNGKey(3), SensorConfig.ideal())
    return cfg, jax.device_get(res)


def _default_run(iso, collector, seed):
    cfg = default_plant_config()
    res = simulate(cfg, collector, iso, 2, jax.random.PRNGKey(seed), SensorConfig.default(),
                   chunk_steps=n_steps_of(iso, 1))
    return cfg, jax.device_get(res)


@pytest.fixture(scope="module")
def default_run(iso, collector):
    return _default_run(iso, collector, 0)


@pytest.fixture(scope="module")
def default_run_seed1(iso, collector):
    return _default_run(iso, collector, 1)


# ------------------------------------------------------------------- plant == model


@pytest.mark.slow
def test_ideal_logged_torque_is_inverse_dynamics_of_logged_state(ideal_run):
    cfg, r = ideal_run
    # with ideal sensors the measurements are the truth
    np.testing.assert_array_equal(r.meas.tau, r.tau)
    np.testing.assert_array_equal(r.meas.load, r.load)
    tau_model = inverse_dynamics(cfg.params, r.q, r.qd, r.qdd, r.load).tau
    # qdd is the plant's right-limit acceleration at t_k (A qdd = tau - b solved by 3x3
    # adjugate); inverting it back loses cond(A) * eps: cond(A) ~ 1e3-1e4 on this cycle, so
    # 1e-9 of the torque scale (0.1-1 N m) leaves three orders of margin over rounding
    np.testing.assert_allclose(tau_model, r.tau, rtol=0, atol=1e-9)
    # the run did move and carried load, so the comparison is not trivial
    assert np.ptp(r.q[:, 0]) > 0.05 and r.load.min() > 250.0


@pytest.mark.slow
def test_ideal_run_tracks_reference_and_load_lag_is_exact(ideal_run):
    cfg, r = ideal_run
    # encoders without quantisation read theta = 2 pi L_1(q) / p of the true state
    theta, _ = jax.jit(screw_state)(cfg.params, jnp.asarray(r.q))
    np.testing.assert_allclose(r.meas.theta, theta, rtol=1e-15, atol=0)
    np.testing.assert_array_equal(r.meas.attitude, np.stack([r.q, r.q], axis=1))
    # noise-free loading system: exact first-order lag with the set point held per period
    a = np.exp(-DT / float(cfg.hydraulic_tau))
    pred = r.ref.load[:-1] + (r.load[:-1] - r.ref.load[:-1]) * a
    np.testing.assert_allclose(r.load[1:], pred, rtol=1e-13)  # one multiply-add, rounding only


@pytest.mark.slow
@pytest.mark.parametrize("law", ["smooth", "stribeck", "lugre"])
def test_plant_accel_agrees_with_forward_dynamics(iso, law):
    """The plant's accelerations, in one run and vmapped, are ident.dynamics' forward
    dynamics of the plant's Params (LuGre force subtracted), and d qdd / d tau = A^-1.
    Tolerance 1e-11 relative to |qdd|max: two compilations of the same formulas differ by
    rounding times the condition number of A (~1e2 on the ISO cycle)."""
    from ctrl.rig.plant import model_params, plant_accel
    from ident.model.dynamics import forward_dynamics_core, torque_matrix

    cfg = default_plant_config(friction_law=law)
    t = jnp.linspace(0.0, iso.period, 40, endpoint=False)
    q, qd, _, load = jax.vmap(iso)(t)
    tau = 0.5 * jnp.sin(7.0 * t)[:, None] * jnp.array([1.0, -0.8, 0.6])
    z = jnp.zeros_like(q) if law != "lugre" else 1e-3 * jnp.cos(t)[:, None] * jnp.ones(3)
    one = jax.jit(lambda *a: plant_accel(cfg, *a)[0])
    single = np.stack([np.asarray(one(q[i], qd[i], z[i], tau[i], load[i])) for i in range(40)])
    batched = np.asarray(jax.jit(jax.vmap(lambda *a: plant_accel(cfg, *a)[0]))(
        q, qd, z, tau, load))
    pm = model_params(cfg)
    tau_eff = tau
    if law == "lugre":
        _, thd = screw_state(cfg.params, q, qd)
        from ctrl.rig.plant import _lugre_params
        tau_eff = tau - fr.lugre_force(z, thd, _lugre_params(cfg.params, cfg))
    want = np.asarray(forward_dynamics_core(pm, q, qd, tau_eff, load))
    scale = np.abs(want).max()
    np.testing.assert_allclose(single, want, rtol=0, atol=1e-11 * scale)
    np.testing.assert_allclose(batched, want, rtol=0, atol=1e-11 * scale)
    # differentiable: the torque enters linearly, qdd = A^-1 (tau - ...), so the Jacobian
    # with respect to tau is A^-1 exactly (same 1e-11 relative for the same reason)
    dq_dtau = np.asarray(jax.jit(jax.vmap(jax.jacfwd(
        lambda a, b, c, d, e: plant_accel(cfg, a, b, c, d, e)[0], argnums=3)))(
        q, qd, z, tau, load))
    a_inv = np.linalg.inv(np.asarray(torque_matrix(pm, q)))
    np.testing.assert_allclose(dq_dtau, a_inv, rtol=0, atol=1e-11 * np.abs(a_inv).max())


@pytest.mark.slow
def test_rk4_error_shrinks_at_fourth_order(iso):
    cfg = default_plant_config(friction_law="smooth", delay=0)
    f = jax.jit(lambda q, qd, tau, load, dt, n: plant_integrate(
        cfg, q, qd, jnp.zeros(3), tau, load, dt, n)[:2])
    # start where every screw turns fast (|theta-dot| >> the 0.5 rad/s Coulomb width), so the
    # 10 ms horizon is smooth at the scale of every step tried (asymptotic regime)
    t = iso.sample(200)
    q, qd, qdd, load = iso(t)
    _, thd = screw_state(cfg.params, q, qd)
    i0 = int(np.argmax(np.abs(np.asarray(thd)).min(axis=1)))
    assert float(np.abs(thd[i0]).min()) > 20.0
    tau0 = torque(cfg.params, q[i0], qd[i0], qdd[i0], load[i0])
    hold = 0.01  # [s] one zero-order-hold interval, 10x the control period
    ref = f(q[i0], qd[i0], tau0, load[i0], hold, 256)

    def err(n):
        qq, vv = f(q[i0], qd[i0], tau0, load[i0], hold, n)
        return max(float(jnp.abs(qq - ref[0]).max()), hold * float(jnp.abs(vv - ref[1]).max()))

    e = np.array([err(n) for n in (2, 4, 8)])
    ratios = e[:-1] / e[1:]
    # order 4: halving h divides the error by 2^4 = 16; the next term of the error expansion
    # moves the ratio by a few percent at these steps, the reference (h / 32) adds < 1e-4
    assert np.all((ratios > 14.0) & (ratios < 18.5)), ratios
    assert e[-1] > 1e-13  # still far above rounding (1e-16 rad), so the ratios mean something


def test_integrate_dep_changes_neither_values_nor_tangents(iso):
    """``dep`` (an exact zero that depends on the differentiated values, as the output
    error's rollout passes it) only changes how forward mode traces the loop: the state
    and its tangent with respect to a friction parameter are the same bits as without."""
    cfg = default_plant_config(friction_law="smooth", delay=0)
    q, qd, qdd, load = iso(jnp.asarray(0.37))
    tau = torque(cfg.params, q, qd, qdd, load)

    def run(coulomb, with_dep):
        p = cfg.params.replace(screw_coulomb=coulomb)
        dep = 0.0 * jnp.sum(coulomb) if with_dep else None
        return plant_integrate(cfg.replace(params=p), q, qd, jnp.zeros(3), tau, load, DT, 6,
                               dep)

    c0 = jnp.asarray(cfg.params.screw_coulomb)
    out = {w: jax.jit(lambda c, w=w: jax.jvp(lambda x: run(x, w), (c,), (jnp.ones(3),)))(c0)
           for w in (False, True)}
    for a, b in zip(jax.tree.leaves(out[False]), jax.tree.leaves(out[True]), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert float(jnp.abs(out[True][1][1]).max()) > 0.0  # the friction moves the rates


# ----------------------------------------------------------------- actuators, friction


@pytest.mark.slow
def test_delay_and_saturation(default_run):
    cfg, r = default_run
    # delay 1: the command of sample k is applied over period k + 1, clipped at the limit
    lim = float(cfg.torque_limit)
    np.testing.assert_array_equal(r.tau[1:], np.clip(r.tau_cmd[:-1], -lim, lim))
    np.testing.assert_array_equal(r.tau[0], np.zeros(3))


@pytest.mark.slow
def test_saturation_clips(ideal_run):
    cfg, r = ideal_run
    lim = float(cfg.torque_limit)
    # no delay: the applied torque is the command, clipped at the limit
    np.testing.assert_array_equal(r.tau, np.clip(r.tau_cmd, -lim, lim))
    assert (np.abs(r.tau_cmd) > lim).any()  # the limit was reached, so the clip was exercised


def test_lugre_bristle_update_is_the_exact_solution():
    from ctrl.rig.plant import _lugre_update

    lp = fr.LuGreParams(sigma0=jnp.full(3, 240.0), sigma1=jnp.full(3, 0.4),
                        fc=jnp.full(3, 0.3), fs=jnp.full(3, 0.36), vs=jnp.full(3, 5.0),
                        b=jnp.full(3, 1e-3))
    z0 = jnp.array([1e-3, -2e-3, 0.0])
    v = jnp.array([0.7, 40.0, 0.0])  # slow, fast, at rest
    h = 1e-4
    # reference: many explicit RK4 steps of dz/dt = v - sigma0 |v| z / g(v) at constant v
    m = 2000

    def rk4(_, z):
        k1 = fr.lugre_state_derivative(z, v, lp)
        k2 = fr.lugre_state_derivative(z + 0.5 * h / m * k1, v, lp)
        k3 = fr.lugre_state_derivative(z + 0.5 * h / m * k2, v, lp)
        k4 = fr.lugre_state_derivative(z + h / m * k3, v, lp)
        return z + h / m / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    z = jax.jit(lambda z: jax.lax.fori_loop(0, m, rk4, z))(z0)
    # RK4 at a h / m <= 0.002 has relative error ~1e-12; the closed form is exact
    np.testing.assert_allclose(_lugre_update(z0, v, lp, h), z, rtol=1e-10, atol=1e-16)
    # after a long time at constant v the force is the Stribeck curve g(v) sign(v) + b v
    zl = _lugre_update(z0, v, lp, 10.0)
    g = lp.fc + (lp.fs - lp.fc) * jnp.exp(-((v / lp.vs) ** 2))
    np.testing.assert_allclose(fr.lugre_force(zl, v, lp)[:2], (g * jnp.sign(v) + lp.b * v)[:2],
                               rtol=1e-12)


# ------------------------------------------------------------------------- sensors


@pytest.mark.slow
def test_sensor_statistics(default_run):
    cfg, r = default_run
    s = SensorConfig.default()
    # encoders: whole counts, within half a count of the truth
    step = 2 * np.pi / float(s.encoder_counts)
    theta, _ = jax.jit(screw_state)(cfg.params, jnp.asarray(r.q))
    counts = r.meas.theta / step
    np.testing.assert_allclose(counts, np.round(counts), atol=1e-6)  # rounding of theta/step
    assert np.abs(r.meas.theta - np.asarray(theta)).max() <= 0.5 * step * (1 + 1e-6)
    # torque: measured = (1 + g) applied + noise; a per-screw regression recovers both.
    # Std estimates from N samples have relative error ~ 1/sqrt(2N) (1.6 % here): 10 %
    # tolerance is > 6 sigma
    for i in range(3):
        res = r.meas.tau[:, i] - r.tau[:, i]
        g = np.polyfit(r.tau[:, i], res, 1)
        assert abs(g[0]) < 4 * float(s.torque_gain_error)  # gain error ~ N(0, 1 %)
        noise = res - np.polyval(g, r.tau[:, i])
        assert abs(noise.std() / float(s.torque_noise) - 1) < 0.1
    assert abs((r.meas.load - r.load).std() / float(s.load_noise) - 1) < 0.1
    # AHRS: first differences remove the slow bias; white noise doubles in variance
    d = np.diff(r.meas.attitude - r.q[:, None, :], axis=0)
    assert abs(d.std() / (np.sqrt(2) * float(s.ahrs_noise)) - 1) < 0.1


@pytest.mark.slow
def test_per_sample_draws_are_independent_unit_normals():
    """The 17 normals of a sample (16 for the sensors, 1 for the loading system) come from
    one vector draw: across 20000 samples each has unit variance (relative std error
    1/sqrt(2N) = 0.5 %: 3 % is 6 sigma) and no two fields correlate, nor a field with
    the next sample's (sample correlation ~ N(0, 1/N): 5/sqrt(N) is a 5-sigma bound)."""
    from ctrl.rig.closed_loop import _draws
    from ctrl.rig.sensors import N_SENSOR_DRAWS, SensorNoise

    n = 20000
    noise, xi = jax.vmap(lambda k: _draws(jax.random.PRNGKey(7), k))(jnp.arange(n))
    z = np.concatenate([np.asarray(x).reshape(n, -1) for x in noise] + [np.asarray(xi)[:, None]],
                       axis=1)
    assert z.shape == (n, N_SENSOR_DRAWS + 1)
    np.testing.assert_allclose(z.std(axis=0), 1.0, atol=0.03)
    c = np.corrcoef(np.concatenate([z[1:], z[:-1]], axis=1), rowvar=False)
    assert np.abs(c - np.eye(c.shape[0]))[~np.eye(c.shape[0], dtype=bool)].max() < 5 / np.sqrt(n)
    # the unpacking is a partition of the vector, field by field
    v = jnp.arange(float(N_SENSOR_DRAWS))
    s = SensorNoise.from_normals(v)
    flat = np.concatenate([np.asarray(x).ravel() for x in s])
    np.testing.assert_array_equal(np.sort(flat), np.asarray(v))


@pytest.mark.slow
def test_different_seed_different_noise(default_run, default_run_seed1):
    _, a = default_run
    _, b = default_run_seed1
    ra = a.meas.load - a.load
    rb = b.meas.load - b.load
    # independent noise: sample correlation ~ N(0, 1/N); 5/sqrt(N) is a 5-sigma bound
    corr = np.corrcoef(ra, rb)[0, 1]
    assert abs(corr) < 5 / np.sqrt(ra.size)
    assert not np.array_equal(a.meas.tau, b.meas.tau)


@pytest.mark.slow
def test_same_seed_same_run(iso, collector, default_run):
    _, a = default_run
    _, b = _default_run(iso, collector, 0)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
        np.testing.assert_array_equal(x, y)


# --------------------------------------------------------------------- calibration


@pytest.mark.slow
def test_calibrated_torque_maxima_within_10_percent_of_paper(default_run):
    _, r = default_run
    n1 = 1000  # the first cycle is the warm-up (start transient of the PD)
    maxima = r.meas.tau[n1:].max(axis=0)
    rel = maxima / np.asarray(PAPER_TORQUE_MAX) - 1
    assert np.all(np.abs(rel) < 0.10), (maxima, rel)


def test_true_params_differ_from_paper():
    p0, pt = ident.default_params(), default_true_params()
    assert float(pt.slider_mass) == pytest.approx(1.05 * float(p0.slider_mass), rel=1e-15)
    assert np.all(np.asarray(pt.screw_coulomb) > 0.1) and np.all(np.asarray(pt.screw_coulomb)
                                                                  < 0.4)


def test_static_params_is_the_plants_static_law():
    """The static oracle's parameters give the plant's own friction torque: for the stribeck
    law exactly model_params' torque (same sharp widths, same levels); for the lugre law, at
    steady sliding, the bristles' steady-state force equals the Stribeck curve with that
    width (to 1e-9 N m at |v| >= 3 rad/s = 12 widths, where tanh(v / w) = 1 - 1e-10)."""
    import jax.numpy as jnp

    import ident
    from ctrl.rig.plant import model_params, static_params
    from ctrl.rig.true_rig import default_plant_config
    from ident.model import friction as fr

    prof = ident.iso14242_walking()
    t = prof.sample(200)
    q, qd, qdd = prof.angles(t)
    load = prof(t)[3]
    cfg = default_plant_config()
    a = ident.model.regressor.predict_torque(static_params(cfg), q, qd, qdd, load)
    b = ident.model.regressor.predict_torque(model_params(cfg), q, qd, qdd, load)
    np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert float(static_params(cfg).screw_width) == float(cfg.sign_width) != float(
        cfg.params.screw_width)
    lcfg = default_plant_config(friction_law="lugre")
    p = static_params(lcfg)
    v = jnp.concatenate([jnp.linspace(-40.0, -3.0, 50), jnp.linspace(3.0, 40.0, 50)])
    for i in range(3):
        lp = fr.LuGreParams(sigma0=lcfg.lugre_sigma0[i], sigma1=lcfg.lugre_sigma1[i],
                            fc=p.screw_coulomb[i], fs=p.screw_coulomb[i] + p.screw_stribeck[i],
                            vs=p.screw_stribeck_velocity, b=p.screw_viscous[i])
        g = lp.fc + (lp.fs - lp.fc) * jnp.exp(-((v / lp.vs) ** 2))
        z_ss = jnp.sign(v) * g / lp.sigma0
        f_ss = fr.lugre_force(z_ss, v, lp)
        f_st = fr.stribeck(v, p.screw_coulomb[i], p.screw_stribeck[i],
                           p.screw_stribeck_velocity, p.screw_viscous[i], p.screw_width)
        np.testing.assert_allclose(np.asarray(f_ss), np.asarray(f_st), atol=1e-9)
