"""LuGre friction compensation (ctrl.control.friction_observer and its variants).

Fast tests: the observer's exact bristle update and hold-mean force against a fine RK4
integration, the steady sliding friction against the static Stribeck curve, the feedforward
controller against its parts, the variant table's builders against the direct ones, and the
input checks. One slow test runs the comparison on the ``"lugre"`` rig (two ISO cycles).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from ctrl.compare import variants as V
from ctrl.compare.comparison import run_comparison
from ctrl.compare.variants import PLATFORM
from ctrl.control import controllers as C
from ctrl.control import friction_observer as FO
from ctrl.control.gains import design_gains
from ctrl.rig.true_rig import default_plant_config, default_true_params
from ctrl.rig.types import Measurement, Reference
from ident.model import friction as fr
from ident.model.transmission import screw_state

DT = 1e-3


@pytest.fixture(scope="module")
def true_params():
    return default_true_params()


@pytest.fixture(scope="module")
def lugre_plant(true_params):
    return default_plant_config(true_params, friction_law="lugre")


@pytest.fixture(scope="module")
def lp(true_params, lugre_plant):
    return FO.lugre_params_of(true_params, FO.lugre_model_of_plant(lugre_plant))


@pytest.fixture(scope="module")
def design(true_params, iso):
    return design_gains(true_params, profile=iso)


def _rk4(z, v, lp, h, n):
    """n RK4 steps of dz/dt = lugre_state_derivative(z, v) at constant v over h [s].

    Returns (z at h, the Simpson-rule mean of lugre_force(z(t), v) over [0, h]) (n even).
    """
    s = h / n

    def step(j, c):
        z, acc = c
        f = lambda y: fr.lugre_state_derivative(y, v, lp)  # noqa: E731
        k1 = f(z)
        k2 = f(z + s / 2 * k1)
        k3 = f(z + s / 2 * k2)
        k4 = f(z + s * k3)
        w = jnp.where(j == 0, 1.0, jnp.where(j % 2 == 1, 4.0, 2.0))
        return z + s / 6 * (k1 + 2 * k2 + 2 * k3 + k4), acc + w * fr.lugre_force(z, v, lp)

    z1, acc = jax.lax.fori_loop(0, n, step, (z, jnp.zeros_like(z)))
    return z1, (acc + fr.lugre_force(z1, v, lp)) * s / (3 * h)


def test_lugre_params_of_maps_the_static_fields(true_params, lp, lugre_plant):
    np.testing.assert_array_equal(lp.sigma0, lugre_plant.lugre_sigma0)
    np.testing.assert_array_equal(lp.sigma1, lugre_plant.lugre_sigma1)
    np.testing.assert_array_equal(lp.fc, true_params.screw_coulomb)
    np.testing.assert_array_equal(lp.fs, true_params.screw_coulomb + true_params.screw_stribeck)
    np.testing.assert_array_equal(lp.vs, true_params.screw_stribeck_velocity)
    np.testing.assert_array_equal(lp.b, true_params.screw_viscous)


def test_exact_update_equals_fine_rk4(lp):
    # speeds over the whole range: both signs, the Stribeck region (|v| ~ vs = 5 rad/s), the
    # fast sliding of the ISO cycle (up to 173 rad/s), v = 0 and 1e-14 rad/s (the a h < 1e-12
    # branch); the initial states from -1.4 to +1.4 times the largest steady deflection
    v = jnp.array([-150.0, -20.0, -5.0, -0.3, -1e-3, 0.0, 1e-14, 2e-2, 1.0, 4.0, 60.0, 170.0])
    z0 = jnp.linspace(-1.4, 1.4, v.size) * float(jnp.max(lp.fs / lp.sigma0))
    v3, z3 = jnp.repeat(v[:, None], 3, 1), jnp.repeat(z0[:, None], 3, 1)
    for h in (DT, DT / 6):  # the observer's step and the plant's sub-step
        exact = FO.lugre_bristle_update(z3, v3, lp, h)
        ref, f_mean = _rk4(z3, v3, lp, h, 8000)
        # dz/dt = v - a z is linear in z at constant v: both share the fixed point v / a,
        # and RK4's relative error per step on the transient, x^5 / 120 (x = a h / 8000),
        # accumulates to (a h) x^4 / 120 e^(-a h) of |z0 - z_ss| <= 3.4e-3 rad at the end:
        # below 1e-18 rad for every a h. What is left is rounding, at most 8000 eps |z| =
        # 2e-15 rad (measured 2e-17): 1e-14 rad
        np.testing.assert_allclose(exact, ref, rtol=0, atol=1e-14)
        # the hold mean of the force: composite Simpson's error is x^4 / 180 of the mean
        # fourth derivative, (a h)^-1 of the transient's initial force sigma1 a |z0 - z_ss|
        # <= 190 N m (at 170 rad/s, a h = 141, x = 0.018): <= 7e-10 N m (measured 5e-10,
        # 16 times less than with 4000 steps: Simpson's order); 2e-9 N m
        f_exact, z_end = FO.lugre_hold_mean(z3, v3, lp, h)
        np.testing.assert_array_equal(z_end, exact)
        np.testing.assert_allclose(f_exact, f_mean, rtol=0, atol=2e-9)
    # at v = 0 the state is held; the update of a steady state is the identity
    np.testing.assert_array_equal(FO.lugre_bristle_update(z3, 0 * v3, lp, DT), z3)


def test_steady_sliding_gives_the_sharp_stribeck_curve(lp):
    v = jnp.array([-170.0, -30.0, -5.0, -1.0, -0.05, -1e-3, 1e-3, 0.05, 1.0, 5.0, 30.0, 170.0])
    v3 = jnp.repeat(v[:, None], 3, 1)
    z_ss = FO.lugre_steady_state(v3, lp)
    # the steady state is a fixed point of the update (to rounding of e^(-a h) ~ 1e-16)
    np.testing.assert_allclose(FO.lugre_bristle_update(z_ss, v3, lp, DT), z_ss, rtol=1e-14,
                               atol=0)
    f_ss = fr.lugre_force(z_ss, v3, lp)
    f_hold = FO.lugre_hold_mean(z_ss, v3, lp, DT)[0]
    # the static curve with an infinitely sharp sign: a width of 1e-30 rad/s makes tanh
    # exactly +-1 at |v| >= 1e-3 rad/s
    static = fr.stribeck(v3, lp.fc, lp.fs - lp.fc, lp.vs, lp.b, 1e-30)
    # sigma0 z_ss = g sign(v) to rounding, dz/dt = v - a z_ss = 0 to rounding: the latter
    # is a few eps |v|, times sigma1 4e-14 N m at 170 rad/s, the former ulps of 0.5 N m: 1e-13
    np.testing.assert_allclose(f_ss, static, rtol=0, atol=1e-13)
    np.testing.assert_allclose(f_hold, static, rtol=0, atol=1e-13)
    # from rest (z = 0) the observer converges to it where |v| >= 1 rad/s: after 50 ms the
    # transient is e^(-sigma0 |v| / g 0.05) < e^(-30) of it
    fast = np.abs(np.asarray(v)) >= 1.0
    z = jnp.zeros_like(v3)
    for _ in range(50):
        z = FO.lugre_bristle_update(z, v3, lp, DT)
    np.testing.assert_allclose(fr.lugre_force(z, v3, lp)[fast], static[fast], rtol=0,
                               atol=1e-12)
    np.testing.assert_allclose(FO.lugre_hold_mean(z, v3, lp, DT)[0][fast], static[fast],
                               rtol=0, atol=1e-12)


def _sample(params, profile, k, load=1200.0, theta_offset=0.0):
    t = jnp.asarray(k * DT)
    q, qd, qdd = profile.angles(t)
    ref = Reference(q=q, qd=qd, qdd=qdd, load=jnp.asarray(load))
    theta = screw_state(params, q)[0] + theta_offset
    meas = Measurement(theta=theta, attitude=jnp.stack([q, q]) + 1e-4,
                       load=jnp.asarray(load + 3.0), tau=jnp.zeros(3))
    return ref, meas


def _run(controller, inputs):
    """init on inputs[0], then update on every input; (taus (K, 3), states), jitted."""

    @jax.jit
    def go(refs, meass):
        s = controller.init(jax.tree.map(lambda x: x[0], refs),
                            jax.tree.map(lambda x: x[0], meass))

        def step(s, xs):
            tau, s = controller.update(s, 0.0, xs[1], xs[0])
            return s, (tau, s)

        return jax.lax.scan(step, s, (refs, meass))[1]

    refs = jax.tree.map(lambda *x: jnp.stack(x), *[r for r, _ in inputs])
    meass = jax.tree.map(lambda *x: jnp.stack(x), *[m for _, m in inputs])
    return go(refs, meass)


def test_feedforward_is_the_rest_plus_the_observer(true_params, lugre_plant, lp, iso):
    model = FO.lugre_model_of_plant(lugre_plant)
    lead = 1.5 * DT
    inputs = [_sample(true_params, iso, k) for k in range(400, 406)]
    taus, states = _run(FO.lugre_feedforward(true_params, model, lead, DT), inputs)
    rest, _ = _run(C.feedforward(FO.screw_friction_free(true_params), lead, DT), inputs)
    # the same torque computation plus F_hat: 1e-12 N m is rounding of the sum
    np.testing.assert_allclose(taus - states["f_hat"], rest, rtol=0, atol=1e-12)
    # F_hat: the hold mean from the state of the previous sample, driven by the previewed
    # reference screw rate (jitted against eager: rounding, 1e-12)
    refs = [r for r, _ in inputs]
    z = states["z"]
    for k in range(1, len(refs)):
        jerk = (refs[k].qdd - refs[k - 1].qdd) / DT
        r = C.preview(refs[k], jerk, lead)
        v = screw_state(true_params, r.q, r.qd)[1]
        f, z_next = FO.lugre_hold_mean(z[k - 1], v, lp, DT)
        np.testing.assert_allclose(z[k], z_next, rtol=1e-12, atol=1e-18)
        np.testing.assert_allclose(states["f_hat"][k], f, rtol=1e-12, atol=1e-15)


def test_feedforward_in_steady_sliding_and_measured_speed(true_params, lugre_plant, lp, iso,
                                                          design):
    model = FO.lugre_model_of_plant(lugre_plant)
    # a frozen reference with zero acceleration: the previewed screw rate is the same every
    # sample, the observer starts in its steady state and stays there: F_hat = Stribeck
    ref, meas = _sample(true_params, iso, 250)
    ref = ref._replace(qdd=jnp.zeros(3))
    lead = 1.5 * DT
    _, states = _run(FO.lugre_feedforward(true_params, model, lead, DT), [(ref, meas)] * 3)
    r = C.preview(ref, jnp.zeros(3), lead)
    v = screw_state(true_params, r.q, r.qd)[1]
    assert np.all(np.abs(v) > 1.0)
    static = fr.stribeck(v, lp.fc, lp.fs - lp.fc, lp.vs, lp.b, 1e-30)
    np.testing.assert_allclose(states["f_hat"], jnp.broadcast_to(static, (3, 3)), atol=1e-14)
    # measured speed: encoder angles on a ramp at that rate; the alpha-beta filter starts on
    # it (init) and is exact on a ramp, so the same steady friction
    inputs = [(ref, meas._replace(theta=meas.theta + k * DT * v)) for k in range(4)]
    _, sm = _run(FO.lugre_feedforward(true_params, model, lead, DT, speed="measured",
                                      est=design.estimator), inputs)
    np.testing.assert_allclose(sm["est"].v, jnp.broadcast_to(v, (4, 3)), rtol=1e-9)
    np.testing.assert_allclose(sm["f_hat"], jnp.broadcast_to(static, (4, 3)), atol=1e-9)
    with pytest.raises(ValueError, match="est"):
        FO.lugre_feedforward(true_params, model, lead, DT, speed="measured")
    with pytest.raises(ValueError, match="speed"):
        FO.lugre_feedforward(true_params, model, lead, DT, speed="estimated")


def test_variant_table_builds_the_direct_controllers(true_params, lugre_plant, design, iso):
    # the existing variants: the table entry (the unchanged lambda) and build_variant give
    # bit for bit the torque of the direct builder the table called before the LuGre
    # variants were added (each compiled on its own: one program per controller, as in a
    # run; sharing one program lets XLA fuse the copies differently, ~1e-13 N m)
    identified = true_params.replace(screw_stribeck=jnp.zeros(3))
    inputs = [_sample(true_params, iso, k, theta_offset=2e-4) for k in range(300, 303)]
    want = _run(C.augmented_friction(identified, design), inputs)[0]
    np.testing.assert_array_equal(
        _run(V.VARIANTS["augmented-friction"](identified, true_params, design), inputs)[0], want)
    np.testing.assert_array_equal(
        _run(V.build_variant("augmented-friction", identified, true_params, design),
             inputs)[0], want)
    # the LuGre variants: the identified one with the true model is the oracle
    model = FO.lugre_model_of_plant(lugre_plant)
    a = _run(V.build_variant("augmented-lugre", true_params, true_params, design,
                             identified_lugre=model), inputs)[0]
    b = _run(V.build_variant("augmented-lugre-oracle", true_params, true_params, design,
                             true_plant=lugre_plant), inputs)[0]
    np.testing.assert_array_equal(a, b)
    assert np.all(np.isfinite(a)) and not np.array_equal(a, want)


def test_missing_lugre_inputs_are_named(true_params, lugre_plant, design, iso):
    with pytest.raises(ValueError, match="identified_lugre"):
        V.build_variant("augmented-lugre", true_params, true_params, design)
    with pytest.raises(ValueError, match="true_plant"):
        V.build_variant("augmented-lugre-oracle", true_params, true_params, design)
    stribeck_rig = default_plant_config(true_params)
    with pytest.raises(ValueError, match="friction_law 'lugre'.*'stribeck'"):
        V.build_variant("augmented-lugre-oracle", true_params, true_params, design,
                        true_plant=stribeck_rig)
    with pytest.raises(ValueError, match="not 'lugre'"):
        C.augmented_lugre_oracle(stribeck_rig, design)
    # run_comparison checks before compiling anything
    with pytest.raises(ValueError, match="identified_lugre"):
        run_comparison(true_params, lugre_plant, iso, design=design,
                       variants=("plain-pd", "augmented-lugre"))
    with pytest.raises(ValueError, match="friction_law 'lugre'"):
        run_comparison(true_params, stribeck_rig, iso, design=design,
                       variants=("augmented-lugre-oracle",))
    assert not set(V.VARIANT_INPUTS) & set(V.DEFAULT_VARIANTS)


@pytest.mark.slow
def test_lugre_oracle_beats_the_static_oracle_on_the_lugre_rig(true_params, lugre_plant,
                                                               design, iso):
    from ctrl.rig.plant import static_params

    variants = ("plain-pd", "augmented-friction", "augmented-oracle", "augmented-lugre-oracle")
    res = run_comparison(static_params(lugre_plant), lugre_plant, iso, n_cycles=2, seed=0,
                         design=design, variants=variants)
    rms = {v: float(res.metrics[v].rms_norm_deg[PLATFORM]) for v in variants}
    # identified = the plant's static law (what the static oracle feeds forward): (b) and
    # (c) are one controller (two lanes of the bank: rounding)
    assert rms["augmented-friction"] == pytest.approx(rms["augmented-oracle"], rel=1e-9)
    # the static oracle misses the presliding (bristle) torque at every screw reversal,
    # sigma1 dz/dt up to sigma1 |v| and the lag of the bristle deflection, which the
    # observer with the true parameters reproduces: measured on these 2 cycles 3.27e-4
    # against 1.055e-3 deg, a factor 3.2 (docs/controllers.md, 3 cycles: the same); 0.5
    # leaves a margin of 1.6 and fails for an observer that only matches the point value
    # at the end of each step (3 cycles: 8.7e-4 deg, a factor 1.2)
    assert rms["augmented-lugre-oracle"] < 0.5 * rms["augmented-oracle"]
    assert rms["augmented-oracle"] < rms["plain-pd"]
