"""Regressor by autodiff and the base (identifiable) parameters.

Truth from mathematics: the torque is exactly affine in the linear coordinates (so
tau0 + Y theta must equal the dynamics for any theta, and central differences of a linear map
are exact), the c_F / c_0 map is a closed form, and the lumping coefficients of the
structural dependencies have closed forms from the geometry (derived in each test).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ident
from ident.fit.identifiability import identifiability, scaled_r_factor
from ident.model.dynamics import torque
from ident.model.regressor import (
    IdentSpec,
    coordinate_names,
    coordinate_scales,
    default_spec,
    full_spec,
    linear_coords,
    regressor,
    with_linear_coords,
)

N = 300  # 1.5 ISO cycles at 200 Hz: every structural property shows on any cycle piece


def _plant():
    """Paper parameters with every friction term and perturbed inertia (nonzero leaves)."""
    p = ident.default_params()
    return p.replace(
        platform_inertia=np.asarray(p.platform_inertia) * [1.06, 0.95, 1.04], slider_mass=3.2,
        lever_mass=1.38, screw_inertia=58e-6, hip_mu=0.08, thrust_mu=0.03,
        screw_coulomb=[0.12, 0.10, 0.09], screw_viscous=[1.8e-3, 1.5e-3, 2.2e-3],
        slider_coulomb=[15.0, 20.0, 25.0], slider_viscous=[40.0, 50.0, 60.0],
        spherical_coulomb=0.01, spherical_viscous=0.02, universal_coulomb=0.015,
        universal_viscous=0.01, screw_stribeck=[0.03, 0.02, 0.01])


@pytest.fixture(scope="module")
def states():
    prof = ident.iso14242_walking()
    return prof(prof.sample(N, cycles=1.5))


@pytest.fixture(scope="module")
def plant():
    return _plant()


@pytest.fixture(scope="module")
def full_regressor(plant, states):
    return regressor(plant, full_spec(), *states)


@pytest.mark.slow
def test_regressor_reproduces_the_dynamics(plant, states, full_regressor):
    """tau0 + Y theta = torque(params(theta)) for the plant and for random coordinates."""
    spec = full_spec()
    Y, tau0 = full_regressor
    assert Y.shape == (N, 3, spec.n_linear) and tau0.shape == (N, 3)
    tau = jax.jit(torque)(plant, *states)
    pred = tau0 + jnp.einsum("nkp,p->nk", Y, linear_coords(spec, plant))
    scale = float(jnp.max(jnp.abs(tau)))
    # float64 rounding of a sum of ~30 terms of size <= 1 N m: 1e-12 relative is 1e4 eps
    assert float(jnp.max(jnp.abs(pred - tau))) < 1e-12 * scale
    theta = linear_coords(spec, plant) * jax.random.uniform(
        jax.random.PRNGKey(1), (spec.n_linear,), minval=0.2, maxval=3.0)
    tau_r = jax.jit(torque)(with_linear_coords(plant, spec, theta), *states)
    pred_r = tau0 + jnp.einsum("nkp,p->nk", Y, theta)
    assert float(jnp.max(jnp.abs(pred_r - tau_r))) < 1e-12 * float(jnp.max(jnp.abs(tau_r)))


@pytest.mark.slow
def test_regressor_columns_match_central_differences(plant, states, full_regressor):
    """A central difference of a linear map is exact: each column to rounding level."""
    spec = full_spec()
    Y, _ = full_regressor
    theta = linear_coords(spec, plant)
    scales = coordinate_scales(spec, plant)
    tau_of = jax.jit(lambda th: torque(with_linear_coords(plant, spec, th), *states))
    for k in (0, 5, 9, 10, 13, 20, 23, 26, 29):  # inertia, lever, c_F, c_0, friction kinds
        h = scales[k]
        e = jnp.zeros(spec.n_linear).at[k].set(h)
        fd = (tau_of(theta + e) - tau_of(theta - e)) / (2 * h)
        err = float(jnp.max(jnp.abs(fd - Y[:, :, k])))
        # torque ~1 N m differenced over 2h: rounding 1e-15 / (2h / scale) -> 1e-12 relative
        assert err <= 1e-10 * max(float(jnp.max(jnp.abs(Y[:, :, k]))), 1e-300), (k, err)


@pytest.mark.slow
def test_regressor_does_not_depend_on_the_linear_values(plant, states, full_regressor):
    """Linearity: Y at the plant equals Y at the paper's (zero-friction) parameters."""
    Y0, _ = regressor(plant.replace(screw_coulomb=[0.0, 0.0, 0.0], slider_mass=1.0,
                                    hip_mu=0.5), full_spec(), *states)
    Y, _ = full_regressor
    assert float(jnp.max(jnp.abs(Y0 - Y))) < 1e-12 * float(jnp.max(jnp.abs(Y)))


def test_load_law_coordinates_closed_form(plant):
    spec = default_spec()
    th = np.asarray(linear_coords(spec, plant))
    names = coordinate_names(spec)
    r_h, mu_h, r_t, mu_t = 0.015, 0.08, 0.064, 0.03
    g_m = 20.0 * 9.8
    assert th[names.index("c_F")] == pytest.approx(r_h * mu_h + r_t * mu_t, rel=1e-15)
    assert th[names.index("c_0")] == pytest.approx(r_t * mu_t * g_m, rel=1e-15)
    back = with_linear_coords(ident.default_params(), spec, th)
    for f in ("hip_mu", "thrust_mu", "slider_mass", "platform_inertia", "screw_viscous",
              "lever_inertia"):
        # one division and one subtraction: a few ulp
        np.testing.assert_allclose(np.asarray(getattr(back, f)), np.asarray(getattr(plant, f)),
                                   rtol=1e-14)


@pytest.mark.parametrize("entry, match", [
    (("hip_radius", ()), "cannot be identified"),
    (("platform_mass", ()), "thrust bearing"),
    (("no_such_field", ()), "unknown field"),
    (("screw_coulomb", (3,)), "out of range"),
    (("screw_width", ()), "nonlinear field"),
    (("lever_length", ()), "geometry"),
])
def test_spec_rejects_bad_entries(entry, match):
    with pytest.raises(ValueError, match=match):
        IdentSpec(linear=(entry,))


def test_spec_rejects_duplicates_and_is_hashable():
    with pytest.raises(ValueError, match="duplicate"):
        IdentSpec(linear=(("slider_mass", ()), ("slider_mass", [])))
    assert hash(default_spec()) == hash(IdentSpec())  # static argument of jit


@pytest.fixture(scope="module")
def default_report(plant, states):
    Y, _ = regressor(plant, default_spec(), *states)
    return identifiability(Y, default_spec(), ident.default_params(), states[3])


@pytest.mark.slow
def test_default_base_parameters(default_report):
    """MODEL.md: 14 base parameters; the lever's spin, I_yy and mass are not separable."""
    rep = default_report
    assert rep.rank == 14 == rep.svd_rank
    assert rep.dependent_names == ("lever_dI", "lever_inertia[2]", "lever_mass")
    # structural zeros sit at rounding level, the weakest excited direction far above
    s = rep.singular_values / rep.singular_values[0]
    assert s[13] > 1e-5 and s[14] < 1e-14
    # MODEL.md: condition number of order 1e3 after scaling by nominal values
    assert 1e2 < rep.condition_number < 1e4
    text = rep.text()
    assert "c_F = hip_radius*hip_mu + thrust_radius*thrust_mu" in text
    assert "platforms move identically" in text and "F_e >= 0 at all" in text
    assert "lever_inertia[2]: has no effect on the torque" in text
    assert "lever_dI: has no effect on the torque" in text


@pytest.mark.slow
def test_lumping_coefficients_closed_form(default_report):
    """Half the lever mass rides on the slider, half on the platform joint.

    - slider: beta = m_L + m_l / 2;
    - the three platform-side halves at radius e form, per platform, the inertia
      (m_l/2) sum_i (e^2 I - r_i r_i^T) = m_l e^2 diag(3/4, 3/4, 3/2) (platform frame);
    - the lever's transverse inertia about its centre, I_t = (I_xx + I_yy)/2, minus that of
      the two half masses at +-l/2, 2 (m_l/2)(l/2)^2: beta = I_t - m_l l^2 / 4.
    """
    rep = default_report
    e, l_ = 0.144, 0.328
    L = dict(zip(rep.base_names, rep.lumping, strict=True))
    dep = list(rep.dependent_names)
    m = dep.index("lever_mass")
    expect = {"slider_mass": 0.5, "platform_inertia[0]": 0.75 * e**2,
              "platform_inertia[1]": 0.75 * e**2, "platform_inertia[2]": 1.5 * e**2,
              "lever_I_t": -(l_**2) / 4}
    for name, c in expect.items():
        # exact dependency, coefficients from a P x P least squares: ~1e-12 relative
        assert L[name][m] == pytest.approx(c, rel=1e-9), name
    assert np.all(rep.lumping[:, dep.index("lever_dI")] == 0.0)  # no effect at all
    for name in ("c_F", "c_0", "screw_inertia", "screw_coulomb[0]", "screw_viscous[2]"):
        assert np.all(L[name] == 0.0), name  # untouched by the lever dependencies
    assert np.all(rep.dependent_residual < 1e-10)  # exact dependencies


def test_slider_viscous_is_the_screw_viscous_law(plant, states, full_regressor):
    """At the motor (p/2pi) b_s L-dot = (p/2pi)^2 b_s theta-dot: coefficient (p/2pi)^2."""
    Y, _ = full_regressor
    rep = identifiability(Y, full_spec(), ident.default_params(), states[3])
    k = (0.010 / (2 * np.pi)) ** 2
    for i in range(3):
        d = rep.dependent_names.index(f"slider_viscous[{i}]")
        b = rep.base_names.index(f"screw_viscous[{i}]")
        assert rep.lumping[b, d] == pytest.approx(k, rel=1e-9)
        assert np.count_nonzero(rep.lumping[:, d]) == 1
    # the slider Coulomb laws stay separable (different smooth-sign widths) but weakly so
    assert "slider_coulomb[0]" in rep.base_names
    assert any("slider_coulomb" in w for w in rep.weak)


@pytest.mark.slow
def test_constant_load_makes_c0_inseparable(plant, states):
    """Constant F_e: c_F F_e + c_0 is one number; c_0 lumps into c_F with coefficient 1/F."""
    f = 1234.5
    q, qd, qdd, _ = states
    load = jnp.zeros_like(states[3]) + f  # same array type as the cached trace
    Y, _ = regressor(plant, default_spec(), q, qd, qdd, load)
    rep = identifiability(Y, default_spec(), ident.default_params(), load)
    assert "c_0" in rep.dependent_names and "c_F" in rep.base_names
    b, d = rep.base_names.index("c_F"), rep.dependent_names.index("c_0")
    assert rep.lumping[b, d] == pytest.approx(1.0 / f, rel=1e-9)
    text = rep.text()
    assert "c_0: cannot be separated from c_F" in text
    assert "the load is constant" in text


def test_scaled_r_factor_matches_direct_qr(plant, states, full_regressor):
    """The tall-skinny QR gives the same R (up to row signs) as one QR of the stack."""
    Y, _ = full_regressor
    sc = coordinate_scales(full_spec(), plant)
    R1 = scaled_r_factor(Y, sc)
    R2 = np.linalg.qr(np.asarray(Y).reshape(-1, Y.shape[-1]) * sc, mode="r")
    # R^T R = A^T A is sign-free; rounding of the Gram entries ~ 1e-15 |A|^2
    np.testing.assert_allclose(R1.T @ R1, R2.T @ R2, atol=1e-12 * np.abs(R2.T @ R2).max())
