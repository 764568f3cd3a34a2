"""The drifting rig's configuration and truth, the adaptive and drifting-oracle variants."""

import math

import jax
import numpy as np
import pytest

from ctrl.rig.drift import DriftConfig, drift_factors, drift_preset, drift_truth, drifted_params
from ctrl.rig.plant import PlantConfig, plant_at
from ctrl.rig.true_rig import default_plant_config


def test_drift_factors_are_the_stated_laws():
    d = DriftConfig(warmup_coulomb=-0.3, warmup_viscous=-0.2, warmup_tau=100.0, mu_step=0.3,
                    mu_step_time=50.0, mu_ramp=0.1, mu_ramp_start=60.0, mu_ramp_end=80.0,
                    trend_mu=1e-4, trend_coulomb=-1e-5)
    t = np.array([0.0, 49.999, 50.0, 70.0, 100.0])
    f_c, f_b, f_mu = (np.asarray(x) for x in drift_factors(d, t))
    warm = 1 - np.exp(-t / 100.0)
    np.testing.assert_allclose(f_c, 1 - 0.3 * warm - 1e-5 * t, rtol=1e-14)
    np.testing.assert_allclose(f_b, 1 - 0.2 * warm, rtol=1e-14)
    ramp = np.clip((t - 60) / 20, 0, 1)
    np.testing.assert_allclose(f_mu, 1 + 0.3 * (t >= 50) + 0.1 * ramp + 1e-4 * t, rtol=1e-14)


def test_drifted_params_and_truth_agree():
    p = default_plant_config().params
    d = drift_preset("warmup", 600.0)
    assert math.isclose(float(d.warmup_tau), 150.0)
    q = drifted_params(p, d, 300.0)
    f = 1 - 0.3 * (1 - math.exp(-2.0))
    np.testing.assert_allclose(np.asarray(q.screw_coulomb), f * np.asarray(p.screw_coulomb),
                               rtol=1e-14)
    assert drifted_params(p, None, 5.0) is p
    tr = drift_truth(p, drift_preset("mu-step", 10.0), np.array([4.9, 5.0]))
    np.testing.assert_allclose(tr["hip_mu"], float(p.hip_mu) * np.array([1.0, 1.3]),
                               rtol=1e-14)
    c_f = float(p.hip_radius * p.hip_mu * 1.3 + p.thrust_radius * p.thrust_mu)
    assert math.isclose(tr["c_F"][1], c_f, rel_tol=1e-14)


def test_bad_drifts_are_named():
    with pytest.raises(ValueError, match="warmup_tau"):
        DriftConfig(warmup_tau=0.0)
    with pytest.raises(ValueError, match="mu_ramp_end"):
        DriftConfig(mu_ramp_start=5.0, mu_ramp_end=5.0)
    with pytest.raises(ValueError, match="mu_step"):
        DriftConfig(mu_step=-1.0)
    with pytest.raises(ValueError, match="drift"):
        drift_preset("sideways", 10.0)
    with pytest.raises(ValueError, match="PlantConfig.drift"):
        default_plant_config().replace(drift={"mu_step": 0.3})


def test_plant_description_without_drift_is_unchanged_and_with_it_round_trips():
    cfg = default_plant_config()
    assert "drift" not in cfg.to_dict()
    assert plant_at(cfg, 3.0) is cfg
    d = DriftConfig(mu_step=0.3, mu_step_time=2.0)
    dc = cfg.replace(drift=d)
    back = PlantConfig.from_dict(dc.to_dict(), dc.params)
    assert back.drift.to_dict() == d.to_dict()
    assert PlantConfig.from_dict(cfg.to_dict(), cfg.params).drift is None
    bad = {**dc.to_dict(), "drift": {"mu_step": 0.3}}
    with pytest.raises(ValueError, match="key 'drift'"):
        PlantConfig.from_dict(bad, dc.params)
    # the drift is a pytree of the plant: the compiled closed loop takes it as data
    leaves = jax.tree.leaves(dc)
    assert len(leaves) == len(jax.tree.leaves(cfg)) + 10


@pytest.mark.slow
def test_adaptive_feedforward_learns_a_fast_warmup_in_the_closed_loop():
    import ident
    from ctrl.control.adaptive import augmented_adaptive
    from ctrl.control.gains import design_gains
    from ctrl.rig.closed_loop import n_steps_of, sim_init, sim_run
    from ctrl.rig.plant import static_params
    from ctrl.rig.sensors import SensorConfig
    from ident.track.data import tracked_values

    profile = ident.iso14242_walking()
    plant = default_plant_config()
    fixed = static_params(plant)
    drifting = plant.replace(drift=DriftConfig(warmup_coulomb=-0.3, warmup_viscous=-0.3,
                                               warmup_tau=0.3))
    c = augmented_adaptive(fixed, design_gains(fixed, profile=profile))
    key, sensors = jax.random.PRNGKey(0), SensorConfig.default()
    n = n_steps_of(profile, 2)
    carry, res = sim_run(drifting, c, profile, key, sensors,
                         sim_init(drifting, c, profile, key, sensors), 0, n)
    assert np.all(np.isfinite(np.asarray(res.q)))
    kf = carry.ctrl[1]["kf"]
    th0 = tracked_values(fixed)
    est = np.asarray(kf.x) * np.abs(th0)  # the filter's scale: |offline value| (all nonzero)
    f_c = float(drift_factors(drifting.drift, n / 1000.0)[0])  # 0.7 at 2 s = 6.7 tau
    truth = th0[2:5] * f_c
    # the fixed model is 30 % / 0.7 = 43 % too high by now; the online estimate of the screw
    # Coulomb torques is within 5 % (measured +0.2, +0.3, -2.9 %: the lag of a 0.3 s warm-up
    # and the PD-torque pseudo-measurement's bias)
    np.testing.assert_allclose(est[2:5], truth, rtol=0.05)
    assert float(np.asarray(kf.x)[1]) == 1.0  # c_0 held at the offline fit
