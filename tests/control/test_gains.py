"""Gain design: stated poles on the linearised model, margins, coupled-loop checks."""

import control
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ident
from ctrl.control import gains as G
from ctrl.control.estimators import alpha_beta_gains
from ctrl.rig.collect import reflected_inertia as collect_reflected_inertia


@pytest.fixture(scope="module")
def params():
    return ident.default_params()


@pytest.fixture(scope="module")
def design(params):
    return G.design_gains(params, profile=ident.iso14242_walking(), n_profile=24)


def test_continuous_poles_are_the_stated_ones(design):
    # pole placement on 1/(m s^2) is exact up to float64 round-off of a quadratic's roots
    # (~1e-15 relative); 1e-9 is the tolerance
    target = np.sort_complex(design.target_poles)
    for i in range(3):
        got = np.sort_complex(design.poles_continuous[i])
        np.testing.assert_allclose(got, target, rtol=1e-9)
        # and independently of python-control: roots of m s^2 + kd s + kp
        m = design.inertia[i, i]
        np.testing.assert_allclose(np.sort_complex(np.roots([m, design.kd[i], design.kp[i]])),
                                   target, rtol=1e-9)


def test_gains_closed_form(design):
    # kp = m w^2, kd = 2 zeta w m for the second-order loop (same round-off argument)
    w = 2 * np.pi * design.bandwidth_hz
    m = np.diag(design.inertia)
    np.testing.assert_allclose(design.kp, m * w**2, rtol=1e-9)
    np.testing.assert_allclose(design.kd, 2 * design.damping * w * m, rtol=1e-9)


def test_discrete_loop_stable_with_positive_margins(design):
    assert design.stable
    assert np.all(np.abs(design.poles_discrete) < 1)
    # the design targets (module docstring) with a little slack: >= 6 dB and >= 30 deg
    assert np.all(design.gain_margin_db > 6.0)
    assert np.all(design.phase_margin_deg > 30.0)
    assert design.mimo_radius_max < 1


def test_margins_agree_with_the_frequency_response(design):
    # evaluate L(e^{j w dt}) directly: |L| = 1 at the gain crossover with phase -180 + PM,
    # phase -180 deg at the phase crossover with |L| = 1 / GM. The margins come from a
    # polynomial root solve: 1e-6 covers its round-off at these scales.
    for i in range(3):
        loop = G.discrete_loop(design.inertia[i, i], design.kp[i], design.kd[i],
                               design.estimator, design.delay_samples)
        z_gc = np.exp(2j * np.pi * design.gain_crossover_hz[i] * design.dt)
        l_gc = complex(loop(z_gc))
        assert abs(abs(l_gc) - 1) < 1e-6
        assert abs(np.rad2deg(np.angle(l_gc)) - (-180 + design.phase_margin_deg[i])) < 1e-6
        z_pc = np.exp(2j * np.pi * design.phase_crossover_hz[i] * design.dt)
        l_pc = complex(loop(z_pc))
        assert abs(l_pc.imag) < 1e-6 * abs(l_pc) and l_pc.real < 0
        assert abs(-20 * np.log10(abs(l_pc)) - design.gain_margin_db[i]) < 1e-6
        # the frequency-response method of python-control gives the same margins
        gm, pm, *_ = control.stability_margins(loop, method="frd")
        assert abs(20 * np.log10(gm) - design.gain_margin_db[i]) < 1e-3
        assert abs(pm - design.phase_margin_deg[i]) < 1e-3


def test_mimo_state_space_matches_siso_loops(design):
    # two independent constructions of the sampled loop: the hand-built coupled state
    # space with a diagonal inertia must have exactly the union of the SISO closed-loop poles
    # of python-control (eigenvalues of a 15x15 matrix vs polynomial roots: 1e-7 absolute
    # on |z| <= 1 covers the root-finding conditioning of repeated poles)
    m = np.diag(np.diag(design.inertia))
    got = np.sort_complex(G.discrete_mimo_poles(m, design.kp, design.kd, design.estimator,
                                                design.delay_samples))
    ref = []
    for i in range(3):
        loop = G.discrete_loop(m[i, i], design.kp[i], design.kd[i], design.estimator,
                               design.delay_samples)
        ref.extend(control.feedback(loop, 1).poles())
    # the MIMO state also carries the filter's position state, whose pole the TF cancels
    ref = np.sort_complex(np.asarray(ref))
    for r in ref:
        assert np.min(np.abs(got - r)) < 1e-7
    assert got.size == 3 * (4 + design.delay_samples)


def test_coupled_continuous_poles(design):
    # the coupled loop M theta'' + Kd theta' + Kp theta = 0 with Kp, Kd proportional to the
    # diagonal of M: its modes are w_n^2 scaled by the eigenvalues of M^-1 diag(M); check
    # against the generalised eigenproblem solved independently
    m = design.inertia
    lam = np.linalg.eigvals(np.linalg.solve(m, np.diag(np.diag(m))))
    w = 2 * np.pi * design.bandwidth_hz
    expect = np.sort(np.sqrt(lam.real) * w)
    np.testing.assert_allclose(np.sort(np.abs(design.mimo_poles))[::2], expect, rtol=1e-9)


@pytest.mark.slow
def test_reflected_inertia(params):
    # (a) independent implementation (ctrl.collect: J^-T M J^-1 from the mass matrix)
    q = jnp.asarray([[0.0, 0.0, 0.0], [0.3, -0.05, 0.1]])
    m = G.reflected_inertia(params, q)
    np.testing.assert_allclose(np.diagonal(m, axis1=-2, axis2=-1),
                               np.asarray(jax.jit(collect_reflected_inertia)(params, q)),
                               rtol=1e-10)
    np.testing.assert_allclose(m, np.swapaxes(m, -1, -2), rtol=1e-10, atol=1e-16)
    # (b) closed form with only the screw and sliders: I_L + 2 m_L (p / 2 pi)^2 on the diagonal
    bare = params.replace(platform_inertia=jnp.zeros(3), lever_mass=0.0,
                          lever_inertia=jnp.zeros(3))
    mb = G.reflected_inertia(bare, q[1])
    expect = 54.91e-6 + 2 * 3.0 * (0.010 / (2 * np.pi)) ** 2
    np.testing.assert_allclose(mb, expect * np.eye(3), rtol=1e-10, atol=1e-18)
    # the screw + sliders are 45 % of the diagonal at home (documented in ctrl.gains)
    home = G.reflected_inertia(params, jnp.zeros(3))
    np.testing.assert_allclose(expect / np.diag(home), 0.446, atol=0.005)


def test_smaller_delay_gives_larger_margins(params, design):
    d0 = G.design_gains(params, delay_samples=0)
    assert np.all(d0.phase_margin_deg > design.phase_margin_deg)
    assert np.all(d0.gain_margin_db > design.gain_margin_db)


def test_summary_and_gain_objects(design):
    s = design.summary()
    assert "gain margin" in s and "phase margin" in s and "stable" in s
    assert f"{design.kp[0]:.4f}" in s
    jg = design.joint_gains()
    np.testing.assert_array_equal(np.asarray(jg.kp), design.kp)
    ag = design.accel_gains()
    w = 2 * np.pi * design.bandwidth_hz
    np.testing.assert_allclose(np.asarray(ag.kp), w**2)
    np.testing.assert_allclose(np.asarray(ag.kd), 2 * design.damping * w)
    assert design.estimator == alpha_beta_gains(200.0, 0.7, 1e-3)


@pytest.mark.parametrize(
    "kwargs, match",
    [({"bandwidth_hz": 0.0}, "bandwidth_hz"), ({"damping": 1.2}, "damping"),
     ({"bandwidth_hz": 600.0}, "Nyquist"), ({"delay_samples": -1}, "delay_samples"),
     ({"q0": [0.0, 0.0]}, "q0")],
)
def test_bad_arguments(params, kwargs, match):
    with pytest.raises(ValueError, match=match):
        G.design_gains(params, **kwargs)
