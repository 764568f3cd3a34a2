"""Dynamics: an independent Lagrange formulation, energy balance, identities, closed forms.

The reference is ``tests/lagrange_reference.py`` (each body's pose as a function of q, its
energy, Lagrange's equations by autodiff); it shares no code with ``ident.model.leg_kinematics`` or
``ident.model.dynamics``.
"""

import jax
import jax.numpy as jnp
import lagrange_reference as lr
import numpy as np
import pytest

import ident
from ident.core.linalg3 import fuse_outputs, sincos
from ident.model import friction as fr
from ident.model.dynamics import (
    forward_dynamics,
    inverse_dynamics,
    inverse_dynamics_core,
    mass_matrix,
    torque,
)
from ident.model.params import FIELD_DOCS

DEG = np.pi / 180
EPS = np.finfo(np.float64).eps
GEOMETRY = ("lever_length", "platform_radius", "base_radius", "heights", "screw_lead")

N = 32  # every batch below has this many samples: one compilation per function


def _lagrange_one(p, q, qd, qdd):
    """Lagrange reference for one sample: motor torques and d^2 T / d qd^2."""
    hess = jax.hessian(lr.kinetic_energy, argnums=2)(p, q, qd)
    return lr.motor_torques(p, q, qd, qdd), hess


def _laws_dissipation(p, q, qd, load):
    """Friction power [W] per part from the friction laws' own moments and velocities."""
    omega = lr.angular_velocity(p, q, qd)
    pose, vel = lr.body_velocities(p, q, qd)
    e, e_dot = pose["e"][0], vel["e"][0]  # (3 legs, xyz); platform 2 moves identically
    omega_l = jnp.cross(e, e_dot)  # spin-free lever
    w_a = omega_l - omega  # spherical joint: lever relative to platform
    m_hip = fr.load_dependent_moment(omega, load, p.hip_radius, p.hip_mu, p.thrust_radius,
                                     p.thrust_mu, p.platform_mass, p.gravity, p.omega_width)
    T_a = p.spherical_coulomb * fr.smooth_unit(w_a, p.omega_width) + p.spherical_viscous * w_a
    T_b = (p.universal_coulomb * fr.smooth_unit(omega_l, p.omega_width)
           + p.universal_viscous * omega_l)
    Ld = vel["L"][0]
    thd = jax.jvp(lambda x: lr.screw_angles(p, x), (q,), (qd,))[1]
    f_slider = fr.coulomb(Ld, p.slider_coulomb, p.slider_width) + fr.viscous(Ld, p.slider_viscous)
    t_screw = fr.stribeck(thd, p.screw_coulomb, p.screw_stribeck, p.screw_stribeck_velocity,
                          p.screw_viscous, p.screw_width)
    return {
        "friction_hip": 2.0 * jnp.dot(m_hip, omega),  # two platforms
        "friction_joints": 2.0 * (jnp.sum(T_a * w_a) + jnp.sum(T_b * omega_l)),  # six levers
        "friction_slider": jnp.sum(f_slider * Ld),  # slider_* act on both sliders of screw i
        "friction_screw": jnp.sum(t_screw * thd),
    }


def _energy_one(p, q, qd, qdd, load):
    """d(T + V)/dt along the motion (a jvp in time: q-dot = qd, qd-dot = qdd), the screw
    rates theta-dot and the laws' dissipation, for one sample."""
    def energy(x, xd):
        return lr.kinetic_energy(p, x, xd) + lr.potential_energy(p, x)

    dE = jax.jvp(energy, (q, qd), (qd, qdd))[1]
    thd = jax.jvp(lambda x: lr.screw_angles(p, x), (q,), (qd,))[1]
    return dE, thd, _laws_dissipation(p, q, qd, load)


_torque = jax.jit(torque)
_mass = jax.jit(mass_matrix)
_lagrange = jax.jit(jax.vmap(_lagrange_one, in_axes=(None, 0, 0, 0)))
_energy = jax.jit(jax.vmap(_energy_one, in_axes=(None, 0, 0, 0, 0)))


@pytest.fixture(scope="module")
def no_friction(params):
    return params.replace(hip_mu=0.0, thrust_mu=0.0)


@pytest.fixture(scope="module")
def with_friction(params):
    """Every friction law active (eq. 16 as in the paper, the others at plausible levels)."""
    return params.replace(
        spherical_coulomb=0.01, spherical_viscous=1e-3, universal_coulomb=0.02,
        universal_viscous=2e-3, slider_coulomb=[5.0, 6.0, 7.0], slider_viscous=[10.0, 20.0, 30.0],
        screw_coulomb=[0.10, 0.12, 0.08], screw_viscous=[1e-3, 2e-3, 1.5e-3],
        screw_stribeck=[0.05, 0.04, 0.06],
    )


@pytest.fixture(scope="module")
def states():
    """N random states (q, qd, qdd, load) inside the workspace (a box around the ISO ranges)."""
    k1, k2, k3, k4 = jax.random.split(jax.random.PRNGKey(7), 4)
    n = N
    lo, hi = jnp.array([-25.0, -10.0, -15.0]) * DEG, jnp.array([30.0, 10.0, 12.0]) * DEG
    q = jax.random.uniform(k1, (n, 3), minval=lo, maxval=hi)
    qd = 2.0 * jax.random.normal(k2, (n, 3))  # ISO peak rates ~2 rad/s
    qdd = 20.0 * jax.random.normal(k3, (n, 3))  # ISO peak accelerations ~20 rad/s^2
    load = jax.random.uniform(k4, (n,), minval=0.0, maxval=3000.0)
    assert ident.check_workspace(ident.default_params(), q).ok
    return q, qd, qdd, load


@pytest.fixture(scope="module")
def cycle(iso):
    """N samples (t, q, qd, qdd, load) of one ISO 14242-1 cycle."""
    t = iso.sample(N)
    return (t, *iso(t))


@pytest.fixture(scope="module")
def lagrange(no_friction, states):
    """Lagrange torques (friction off) and kinetic-energy Hessians at the random states."""
    return _lagrange(no_friction, *states[:3])


def _rel(a, b, axis=None):
    """max |a - b| relative to max |b| (per sample when axis is given)."""
    a, b = np.asarray(a), np.asarray(b)
    return np.max(np.abs(a - b), axis=axis) / np.max(np.abs(b), axis=axis)


# --- independent second formulation -------------------------------------------------------


@pytest.mark.slow
def test_inverse_dynamics_matches_lagrange_equations(no_friction, states, lagrange):
    q, qd, qdd, _ = states
    tau = inverse_dynamics(no_friction, q, qd, qdd, jnp.zeros(N)).tau
    # two float64 formulations of the same mechanics (virtual power vs Lagrange's equations
    # by autodiff) differ by round-off amplified by J_theta^-T (cond ~ 1e2): ~2e-15 seen.
    # The requirement is 1e-9 relative; 1e-11 keeps a wide margin and still catches any
    # modelling difference (a lever-model change alone is ~1e-5 relative)
    assert _rel(tau, lagrange[0], axis=-1).max() < 1e-11


@pytest.mark.slow
def test_mass_matrix_is_the_hessian_of_the_kinetic_energy(params, states, lagrange):
    # T is exactly quadratic in qd: its Hessian is M; ~5e-16 seen (same margin as above).
    # (The masses do not depend on friction, so no_friction's Hessian is params'.)
    M = _mass(params, states[0])
    assert _rel(M, lagrange[1], axis=(-2, -1)).max() < 1e-12


@pytest.mark.slow
def test_mass_matrix_symmetric_positive_definite(params, cycle, states):
    M = np.concatenate([np.asarray(_mass(params, cycle[1])), np.asarray(_mass(params, states[0]))])
    scale = np.abs(M).max(axis=(-2, -1))
    # M = J_theta^T A is symmetric in exact arithmetic: round-off ~1e-16 of its entries
    assert (np.abs(M - np.swapaxes(M, -1, -2)).max(axis=(-2, -1)) < 1e-13 * scale).all()
    ev = np.linalg.eigvalsh(M)
    assert (ev[:, 0] > 0).all()
    # the smallest eigenvalue is the platform inertia (~0.5 kg m^2 for two platforms), far
    # from zero: the reflected masses only add to it
    assert ev[:, 0].min() > 0.1


@pytest.mark.slow
def test_forward_dynamics_inverts_inverse_dynamics(no_friction, with_friction, states):
    q, qd, qdd, load = states
    for p in (no_friction, with_friction):
        tau = inverse_dynamics(p, q, qd, qdd, load).tau
        back = forward_dynamics(p, q, qd, tau, load)
        # qdd ~ 20 rad/s^2 recovered through A^-1 (cond(A) ~ 1e2-1e3): ~1e-13 rad/s^2 seen
        assert _rel(back, qdd, axis=-1).max() < 1e-10


# --- energy ------------------------------------------------------------------------------




@pytest.mark.slow
def test_power_balance_over_an_iso_cycle(with_friction, cycle):
    p = with_friction
    _, q, qd, qdd, load = cycle
    res = inverse_dynamics(p, q, qd, qdd, load)
    dE, thd, laws = _energy(p, q, qd, qdd, load)
    p_motor = jnp.sum(res.tau * thd, -1)
    p_fric = jnp.sum(res.friction * thd, -1)
    # scale: the largest single power flow on the cycle (~1e2 W); each side is float64 to
    # ~1e-15 relative, the J^-T map adds cond ~1e2: 1e-11 of the scale is a safe bound
    scale = float(jnp.max(jnp.abs(res.tau) * jnp.abs(thd)))
    np.testing.assert_allclose(p_motor, dE + p_fric, rtol=0, atol=1e-11 * scale)
    # the friction power equals the dissipation of the laws' own moments and velocities,
    # part by part (eq. 16 moment . omega for both platforms, joints, sliders, screws)
    for name, want in laws.items():
        got = jnp.sum(getattr(res, name) * thd, -1)
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-11 * scale, err_msg=name)
        assert float(jnp.min(want)) > -1e-12 * scale, name  # friction only dissipates
    assert float(jnp.min(p_fric)) > 0  # every law is active on this moving cycle


# --- identities ----------------------------------------------------------------------------


@pytest.mark.slow
def test_screw_part_is_reflected_screw_inertia(params, cycle):
    _, q, qd, qdd, load = cycle
    res = inverse_dynamics(params, q, qd, qdd, load)
    ldd = ident.inverse_kinematics(params, q, qd, qdd).Ldd
    c = 2 * np.pi * float(params.screw_inertia) / float(params.screw_lead)
    assert abs(c * 1e3 - 34.50) < 5e-3  # 34.50 N mm per m/s^2 (MODEL.md, 4 digits)
    # the same product of the same L-ddot; L-ddot (~5 m/s^2) from a second compilation
    # differs by FMA contraction only: 1e-14 of the largest torque
    np.testing.assert_allclose(res.screw, c * ldd, rtol=0,
                               atol=1e-14 * float(jnp.abs(res.screw).max()))


def test_slider_gravity_floor_at_rest(params, states):
    q = states[0]
    z = jnp.zeros_like(q)
    res = inverse_dynamics(params, q, z, z, jnp.zeros(N))
    floor = float(params.screw_lead) / (2 * np.pi) * 2 * float(params.slider_mass) * float(
        params.gravity)
    assert abs(floor * 1e3 - 93.6) < 0.05  # 93.6 N mm per screw (MODEL.md, 3 digits)
    np.testing.assert_allclose(res.slider, floor, rtol=4 * EPS)  # p/(2 pi) 2 m_L (0 + g)


@pytest.mark.slow
def test_parts_sum_to_totals(with_friction, states):
    res = inverse_dynamics(with_friction, *states)
    scale = float(jnp.abs(res.tau).max())
    parts = res.platform + res.lever + res.slider + res.screw + res.friction
    # sums of five terms recomputed in another order: a few ulp of the largest term
    np.testing.assert_allclose(res.tau, parts, rtol=0, atol=1e-14 * scale)
    fparts = res.friction_hip + res.friction_joints + res.friction_slider + res.friction_screw
    np.testing.assert_allclose(res.friction, fparts, rtol=0, atol=1e-14 * scale)
    # the fast path is the same computation, batched or per sample under vmap
    np.testing.assert_allclose(_torque(with_friction, *states), res.tau, rtol=0,
                               atol=1e-14 * scale)
    per_sample = jax.jit(jax.vmap(inverse_dynamics_core, in_axes=(None, 0, 0, 0, 0)))(
        with_friction, *states)
    for name in res._fields:
        np.testing.assert_allclose(getattr(per_sample, name), getattr(res, name), rtol=0,
                                   atol=1e-14 * scale, err_msg=name)


def _only(params, **fields):
    """All masses, inertias and friction zero except ``fields`` (geometry kept)."""
    zero = {k: jnp.zeros(shape) for k, (_, shape, _) in FIELD_DOCS.items()
            if k not in GEOMETRY + ("gravity", "omega_width", "slider_width", "screw_width",
                                    "screw_stribeck_velocity", "hip_radius", "thrust_radius",
                                    "platform_mass")}
    zero.update(hip_mu=0.0, thrust_mu=0.0)
    return params.replace(**{**zero, **fields})


@pytest.mark.slow
def test_screw_friction_alone_is_the_one_dof_law(params, states):
    q, qd, qdd, load = states
    thd = _energy(params, q, qd, qdd, load)[1]  # theta-dot from the Lagrange module's poses
    b = jnp.asarray([2e-3, 3e-3, 4e-3])
    res = inverse_dynamics(_only(params, screw_viscous=b), q, qd, qdd, load)
    # every other part is an exact zero, so tau is the friction is the screw law bitwise
    np.testing.assert_array_equal(res.tau, res.friction)
    np.testing.assert_array_equal(res.friction, res.friction_screw)
    # theta-dot here comes from the Lagrange module's poses: equal to a few ulp
    np.testing.assert_allclose(res.tau, b * thd, rtol=1e-13)
    fc, width = jnp.asarray([0.1, 0.2, 0.3]), float(params.screw_width)
    res = inverse_dynamics(_only(params, screw_coulomb=fc), q, qd, qdd, load)
    np.testing.assert_array_equal(res.tau, res.friction_screw)
    np.testing.assert_allclose(res.tau, fc * np.tanh(np.asarray(thd) / width), rtol=1e-12)


# --- gradients -----------------------------------------------------------------------------


@pytest.mark.slow
def test_gradients_wrt_every_physical_parameter_match_finite_differences(with_friction, cycle):
    # one moving sample of the cycle (reverse mode through a single state compiles in half
    # the time of a batch; the batched and vmapped paths are checked against it above)
    args = tuple(x[N // 3] for x in cycle[1:])
    w = jnp.asarray([0.7, -1.1, 0.9])

    @jax.jit
    def f(p):
        return jnp.sum(w * torque(p, *args))

    grad = jax.jit(jax.grad(f))(with_friction)
    f0 = float(f(with_friction))
    checked = 0
    for name in FIELD_DOCS:
        if name in GEOMETRY:
            continue
        value = np.asarray(getattr(with_friction, name), dtype=float)
        g = np.asarray(getattr(grad, name)).reshape(-1)
        assert np.isfinite(g).all(), name
        for i in range(value.size):
            x = value.reshape(-1).copy()
            x0 = x[i]
            h = 1e-5 * abs(x0)  # every leaf is nonzero in this configuration
            x[i] = x0 + h
            fp = float(f(with_friction.replace(**{name: x.reshape(value.shape)})))
            x[i] = x0 - h
            fm = float(f(with_friction.replace(**{name: x.reshape(value.shape)})))
            fd = (fp - fm) / (2 * h)
            # central differences: truncation h^2 f'''/6 ~ 1e-10 relative (f is linear in
            # most leaves, smooth in the widths), round-off eps |f| / h ~ 1e-11 |f| / |x|
            tol = 1e-7 * (abs(fd) + abs(f0) / abs(x0))
            assert abs(g[i] - fd) <= tol, (name, i, g[i], fd)
            checked += 1
    assert checked == sum(int(np.prod(s)) for k, (_, s, _) in FIELD_DOCS.items()
                          if k not in GEOMETRY)
    # Coulomb coefficients are informative on a moving trajectory (smooth sign)
    for name in ("screw_coulomb", "slider_coulomb", "spherical_coulomb", "universal_coulomb"):
        assert (np.abs(np.asarray(getattr(grad, name))) > 0).all(), name


# --- bad input -----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def valid(states):
    """Valid inputs as numpy arrays (each test spoils one entry), N samples."""
    return tuple(np.asarray(x) for x in states)


@pytest.mark.parametrize("arg, index, bad, match", [
    (0, (3, 1), np.nan, r"q: non-finite value nan at index \(3, 1\)"),
    (1, (0, 2), np.inf, r"qd: non-finite value inf at index \(0, 2\)"),
], ids=["nan_angle", "infinite_rate"])
def test_non_finite_state_is_rejected_naming_argument_and_index(params, valid, arg, index, bad,
                                                                 match):
    args = [x.copy() for x in valid]
    args[arg][index] = bad
    with pytest.raises(ValueError, match=match):
        inverse_dynamics(params, *args)


def test_nan_torque_is_rejected_by_forward_dynamics(params, valid):
    q, qd, _, load = valid
    tau = np.zeros((N, 3))
    tau[4, 0] = np.nan
    with pytest.raises(ValueError, match=r"tau: non-finite value nan at index \(4, 0\)"):
        forward_dynamics(params, q, qd, tau, load)


def test_infinite_load_is_rejected(params, valid):
    q, qd, qdd, load = valid
    load = load.copy()
    load[2] = np.inf
    with pytest.raises(ValueError, match=r"load: non-finite value inf at index \(2,\)"):
        inverse_dynamics(params, q, qd, qdd, load)


def test_negative_load_is_rejected(params, valid):
    q, qd, qdd, load = valid
    load = load.copy()
    load[1] = -10.0
    with pytest.raises(ValueError, match=r"load: negative axial load -10.0 N at index \(1,\)"):
        inverse_dynamics(params, q, qd, qdd, load)


def test_wrong_state_shape_is_rejected(params, valid):
    _, qd, qdd, load = valid
    with pytest.raises(ValueError, match=rf"q: expected shape \(\.\.\., 3\), got \({N}, 2\)"):
        inverse_dynamics(params, np.zeros((N, 2)), qd, qdd, load)


def test_load_shape_mismatch_is_rejected(params, valid):
    q, qd, qdd, _ = valid
    with pytest.raises(ValueError, match=r"load: shape \(4,\) does not broadcast"):
        inverse_dynamics(params, q, qd, qdd, np.zeros(4))


def test_trajectory_outside_the_workspace_is_rejected_naming_sample(params, valid):
    q, qd, qdd, load = valid
    q = q.copy()
    q[2] = np.array([20.0, -10.0, 74.0]) * DEG  # leg 3 cannot reach its screw
    with pytest.raises(ident.WorkspaceError, match=r"sample 2, leg 3"):
        inverse_dynamics(params, q, qd, qdd, load)


# --- the hot path's helpers ----------------------------------------------------------------


def test_sincos_matches_libm_and_differentiates_exactly():
    x = jnp.asarray(np.concatenate([np.linspace(-7.0, 7.0, 20001), [0.0, np.pi / 4, 1e4]]))
    s, c = jax.jit(sincos)(x)
    # fdlibm kernels after a 3-part Cody-Waite reduction: within 2 ulp of 1 (abs 2.2e-16)
    np.testing.assert_allclose(s, np.sin(np.asarray(x)), rtol=0, atol=2.3e-16)
    np.testing.assert_allclose(c, np.cos(np.asarray(x)), rtol=0, atol=2.3e-16)
    ds = jax.jit(jax.vmap(jax.grad(lambda y: sincos(y)[0])))(x)
    # the custom JVP returns the computed cosine (another compilation: 1 ulp of FMA freedom)
    np.testing.assert_allclose(ds, c, rtol=0, atol=EPS)


@pytest.mark.slow
def test_fuse_outputs_is_an_exact_identity_in_every_transform():
    x = jnp.linspace(-2.0, 2.0, 7)
    a, b = jax.jit(fuse_outputs)(x, 1.5)
    np.testing.assert_array_equal(a, x)
    np.testing.assert_array_equal(b, jnp.full(7, 1.5))

    def f(y):
        u, v = fuse_outputs(jnp.sin(y), y * y)
        return jnp.sum(u * v)

    want = np.cos(np.asarray(x)) * np.asarray(x) ** 2 + 2 * np.sin(np.asarray(x)) * np.asarray(x)
    np.testing.assert_allclose(jax.jit(jax.grad(f))(x), want, rtol=1e-15, atol=1e-16)
    np.testing.assert_allclose(jax.jacfwd(f)(x), want, rtol=1e-15, atol=1e-16)
    np.testing.assert_array_equal(jax.vmap(lambda y: fuse_outputs(y, 2.0)[1])(x),
                                  jnp.full(7, 2.0))


def test_a_long_batch_is_evaluated_in_chunks_with_the_one_pass_torque(with_friction, iso,
                                                                      monkeypatch):
    """Above 2 * TORQUE_CHUNK samples ``torque`` runs a ``lax.map`` over chunks (padded with
    the last sample): the same torques as one pass within 5e-14 of the largest (measured
    1.7e-14: the fused loops round differently in the loop body, and the torque is a sum of
    parts larger than it; the physics is the same), the padding dropped, and the derivative
    along the friction parameters the one-pass one within the same bound. The chunk is made
    small here (the rule is read when ``torque`` is traced), so the test compiles small
    loops; the benchmark runs 50,000."""
    from ident.model import dynamics as D

    monkeypatch.setattr(D, "TORQUE_CHUNK", 500)
    n = 2 * D.TORQUE_CHUNK + 123  # three chunks, the last mostly padding
    t = iso.sample(n, cycles=3.0)
    q, qd, qdd, load = (jnp.asarray(x) for x in iso(t))
    got = jax.jit(torque)(with_friction, q, qd, qdd, load)
    ref = jax.jit(D._torque_flat)(with_friction, q, qd, qdd, load)
    assert got.shape == (n, 3)
    jaxpr = str(jax.make_jaxpr(torque)(with_friction, q, qd, qdd, load))
    assert "scan" in jaxpr and "scan" not in str(jax.make_jaxpr(torque)(
        with_friction, q[:1000], qd[:1000], qdd[:1000], load[:1000]))  # chunked; one pass
    scale = float(jnp.abs(ref).max())
    assert float(jnp.abs(got - ref).max()) <= 5e-14 * scale
    short = torque(with_friction, q[:1000], qd[:1000], qdd[:1000], load[:1000])
    np.testing.assert_array_equal(short, D._torque_flat(with_friction, q[:1000], qd[:1000],
                                                        qdd[:1000], load[:1000]))  # one pass

    def along(f):  # d tau / d(scale of the screw Coulomb and the hip friction), forward mode
        def tau(a):
            p = with_friction.replace(screw_coulomb=a * with_friction.screw_coulomb,
                                      hip_mu=a * with_friction.hip_mu)
            return f(p, q, qd, qdd, load)
        return jax.jit(lambda: jax.jvp(tau, (1.0,), (1.0,))[1])()

    da, db = along(torque), along(D._torque_flat)
    assert float(jnp.abs(db).max()) > 0.01  # the friction moves the torque
    assert float(jnp.abs(da - db).max()) <= 5e-14 * float(jnp.abs(db).max())
