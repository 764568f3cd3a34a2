"""Kinematics: analytic derivatives against autodiff, identities, workspace, FK, checks, jit."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import ident
from ident.model.leg_kinematics import joint_geometry, kinematics, slider_positions

DEG = np.pi / 180
_kin = jax.jit(kinematics)
_slider = jax.jit(slider_positions)


@pytest.fixture(scope="module")
def traj(params, iso):
    """Times (64,) [s] over one ISO cycle and the kinematics there."""
    t = iso.sample(64)
    k = _kin(params, *iso.angles(t))
    return t, k


@pytest.fixture(scope="module")
def rates(params, iso, traj):
    """Forward-mode time derivatives along the trajectory: d/dt of every kinematics field
    (a KinematicsResult of tangents) and of the platform-1 lever centres (64, 3, 3) [m/s]."""
    t, _ = traj
    c, _ = joint_geometry(params)

    def pose(t):
        k = kinematics(params, *iso.angles(t))
        base = jnp.concatenate(
            [jnp.broadcast_to(c[:, :2], k.L.shape[:-2] + (3, 2)), k.L[..., 0, :, None]], -1)
        return k, base + 0.5 * params.lever_length * k.e_lever  # row i = leg i

    return jax.jit(lambda t: jax.jvp(pose, (t,), (jnp.ones_like(t),))[1])(t)


@pytest.mark.slow
def test_jacobian_equals_autodiff_of_slider_positions(params, iso, traj):
    t, k = traj
    q = iso.angles(t)[0]
    jac = jax.jit(jax.vmap(jax.jacfwd(lambda q: slider_positions(params, q)[0])))(q)
    # J G ~ 0.1-0.4 m/rad from the same float64 formulas by two routes: round-off ~1e-16 m/rad
    np.testing.assert_allclose(jac[:, 0], k.J @ k.G, rtol=0, atol=1e-13)
    # platform 2 has the same Jacobian (L_2 = L_1 - (h1 - h2)): identical arithmetic
    np.testing.assert_allclose(jac[:, 1], jac[:, 0], rtol=0, atol=1e-15)


@pytest.mark.slow
def test_slider_velocity_and_acceleration_are_time_derivatives(traj, rates):
    _, k = traj
    dk, _ = rates
    # |Ld| <= 0.4 m/s, |Ldd| <= 5 m/s^2: float64 round-off is ~1e-16 relative; 1e-12 leaves room
    np.testing.assert_allclose(dk.L, jnp.broadcast_to(k.Ld[:, None, :], dk.L.shape), atol=1e-12)
    np.testing.assert_allclose(dk.Ld, k.Ldd, atol=1e-11)


@pytest.mark.slow
def test_platform_rates_are_time_derivatives(traj, rates):
    _, k = traj
    dk, _ = rates
    W = np.asarray(dk.R) @ np.swapaxes(np.asarray(k.R), -1, -2)  # skew(omega) = Rdot R^T
    omega = np.stack([W[:, 2, 1], W[:, 0, 2], W[:, 1, 0]], axis=-1)
    np.testing.assert_allclose(omega, k.omega, atol=1e-13)  # |omega| ~ 3 rad/s, round-off
    np.testing.assert_allclose(dk.omega, k.omega_dot, atol=1e-11)  # |omega_dot| ~ 30 rad/s^2


def test_lever_motion_is_time_derivative_of_lever_pose(traj, rates):
    _, k = traj
    dk, v_centre = rates
    e, w = np.asarray(k.e_lever), np.asarray(k.omega_lever)
    # spin-free lever: omega_l perpendicular to the lever, and e_dot = omega_l x e
    np.testing.assert_allclose(np.sum(w * e, -1), 0.0, atol=1e-14)  # unit e, |w| ~ 1 rad/s
    np.testing.assert_allclose(dk.e_lever, np.cross(w, e), atol=1e-12)
    np.testing.assert_allclose(dk.omega_lever, k.omega_lever_dot, atol=1e-10)  # ~10 rad/s^2
    np.testing.assert_allclose(v_centre, k.v_lever, atol=1e-12)  # |v| ~ 0.4 m/s
    np.testing.assert_allclose(dk.v_lever, k.a_lever, atol=1e-11)  # |a| ~ 5 m/s^2


def test_platform_heights_differ_by_h1_minus_h2_everywhere(params, traj, key):
    _, k = traj
    h = np.asarray(params.heights)
    # L ~ 0.6 m: a few ulps (1e-16 m each) of the two sums; 1e-15 m is exact to round-off
    np.testing.assert_allclose(k.L[:, 0] - k.L[:, 1], h[0] - h[1], rtol=0, atol=1e-15)
    q = jax.random.uniform(key, (64, 3), minval=-0.4, maxval=0.4)
    L, _ = _slider(params, q)
    np.testing.assert_allclose(L[:, 0] - L[:, 1], h[0] - h[1], rtol=0, atol=1e-15)


@pytest.mark.slow
def test_home_pose_without_offset_is_singular(params):
    assert ident.check_workspace(params, jnp.zeros(3)).ok  # the paper's 30 deg offset is fine
    p0 = ident.default_params(ident.Conventions(home_offset_deg=0.0))
    rep = ident.check_workspace(p0, jnp.zeros(3))
    assert not rep.ok
    assert "J_b" in rep.message
    assert rep.min_b_margin < 1e-12  # det J_b is exactly 0 up to round-off (1e-33 seen)
    with pytest.raises(ident.WorkspaceError, match="J_b"):
        ident.inverse_kinematics(p0, jnp.zeros(3), b_margin=1e-9)


# poses well inside the workspace (a generous box around the ISO ranges)
_pose = st.tuples(
    st.floats(-30.0, 35.0), st.floats(-12.0, 12.0), st.floats(-20.0, 15.0)
).map(lambda a: np.asarray(a) * DEG)


@pytest.mark.slow
@settings(max_examples=25, deadline=None)
@given(q=_pose)
def test_forward_kinematics_inverts_inverse_kinematics(params, q):
    rep = ident.check_workspace(params, q)
    assert rep.ok, rep.message  # the box is chosen inside the workspace: it must stay so
    k = ident.inverse_kinematics(params, q)
    fk = ident.forward_kinematics(params, k.L[0])
    assert int(fk.code) == ident.FKCode.CONVERGED, ident.FKCode.describe(fk.code)
    assert float(fk.residual) < 1e-12  # the FK tolerance on L [m]
    # error in q <= |(dL/dq)^-1| * residual tolerance; the final Newton step makes it smaller
    bound = np.linalg.norm(np.linalg.inv(np.asarray(k.J @ k.G)), 2) * 1e-12
    assert np.abs(np.asarray(fk.q) - q).max() <= bound


@pytest.mark.slow
def test_forward_kinematics_reports_failures(params, traj):
    _, k = traj
    L1 = k.L[:5, 0]
    far = ident.forward_kinematics(params, L1, q0=jnp.full(3, 2.5))
    assert (np.asarray(far.code) == ident.FKCode.OUTSIDE).all()
    short = ident.forward_kinematics(params, L1, max_iter=1)
    assert (np.asarray(short.code) == ident.FKCode.MAX_ITER).all()
    ok = ident.forward_kinematics(params, L1)
    assert (np.asarray(ok.code) == ident.FKCode.CONVERGED).all()


@pytest.mark.slow
def test_pose_outside_workspace_raises_naming_sample_and_leg(params):
    q = np.zeros((4, 3))
    q[2] = np.asarray([20.0, -10.0, 74.0]) * DEG  # leg 3 is too far from its screw
    k = _kin(params, jnp.asarray(q), jnp.zeros((4, 3)), jnp.zeros((4, 3)))
    rad = np.asarray(k.radicand)
    assert rad[2, 2] < 0 and (np.delete(rad.ravel(), 8) > 0).all()  # really eq. 2 fails there
    with pytest.raises(ident.WorkspaceError, match=r"sample 2, leg 3"):
        ident.inverse_kinematics(params, q)


def test_bad_inputs_raise_value_error(params):
    q = np.zeros((5, 3))
    q[3, 1] = np.nan
    with pytest.raises(ValueError, match=r"q: non-finite value nan at index \(3, 1\)"):
        ident.inverse_kinematics(params, q)
    with pytest.raises(ValueError, match=r"qd: non-finite"):
        ident.inverse_kinematics(params, np.zeros(3), qd=np.array([0.0, np.inf, 0.0]))
    with pytest.raises(ValueError, match=r"q: expected shape \(\.\.\., 3\)"):
        ident.inverse_kinematics(params, np.zeros((5, 2)))
    with pytest.raises(ValueError, match=r"do not broadcast"):
        ident.inverse_kinematics(params, np.zeros((5, 3)), qd=np.zeros((4, 3)))
    with pytest.raises(ValueError, match=r"L1: expected shape"):
        ident.forward_kinematics(params, np.zeros(4))


class _CompileCounter:
    """Counts XLA backend compilations while active (jax.monitoring, public API)."""

    def __enter__(self):
        self.n = 0
        jax.monitoring.register_event_duration_secs_listener(self._on_event)
        return self

    def _on_event(self, event, duration, **kwargs):
        if event == "/jax/core/compile/backend_compile_duration":
            self.n += 1

    def __exit__(self, *exc):
        jax.monitoring.unregister_event_duration_listener(self._on_event)


@pytest.mark.slow
def test_second_call_with_same_shapes_does_not_recompile(params, iso, traj):
    t, k = traj
    q, qd, qdd = iso.angles(t)  # the shapes of the module's trajectory: (64, 3)
    L1 = k.L[:5, 0]
    ident.inverse_kinematics(params, q, qd, qdd)  # warm-up: may compile
    ident.forward_kinematics(params, L1)
    p2 = params.replace(lever_length=0.33, heights=[0.9, 0.5])
    q2 = np.asarray(q) + 0.01  # (eager jnp arithmetic here would itself compile once)
    L2 = np.asarray(L1) + 1e-3
    with _CompileCounter() as c:
        ident.inverse_kinematics(params, q2, qd, qdd)  # new values, same shapes
        ident.inverse_kinematics(p2, q, qd, qdd)  # new parameter values: leaves, not statics
        ident.forward_kinematics(p2, L2, tol=1e-11, max_iter=20)  # new solver settings
    assert c.n == 0
    with _CompileCounter() as c:  # the counter does count: a new shape must compile
        ident.inverse_kinematics(params, q[:13], qd[:13], qdd[:13])
    assert c.n > 0


def test_host_screw_states_equal_the_vmapped_screw_state(params, iso, traj):
    """``screw_states`` (fixed-size chunks, one program for every N) is the vmapped
    ``screw_state`` on the same samples (to rounding: 1e-12 rad, 1e-10 rad/s)."""
    from ident.model.transmission import screw_state, screw_states

    q, qd, _ = (np.asarray(a) for a in iso.angles(np.asarray(traj[0])))
    th, thd = screw_states(params, q, qd)
    th_v, thd_v = jax.vmap(lambda a, b: screw_state(params, a, b))(q, qd)
    np.testing.assert_allclose(th, th_v, rtol=0, atol=1e-12)
    np.testing.assert_allclose(thd, thd_v, rtol=0, atol=1e-10)
    assert isinstance(th, np.ndarray) and th.shape == q.shape


def test_check_workspace_takes_one_pose_and_any_batch(params, iso, traj):
    q = np.asarray(iso.angles(np.asarray(traj[0]))[0])
    whole = ident.check_workspace(params, q)
    assert whole.ok, whole.message
    one = ident.check_workspace(params, q[0])
    assert one.ok and one.a_sample == 0
    batch = ident.check_workspace(params, q.reshape(-1, 1, 3))
    assert batch.min_a_margin == whole.min_a_margin
    with pytest.raises(ValueError, match=r"\(\.\.\., 3\)"):
        ident.check_workspace(params, q[:, :2])
