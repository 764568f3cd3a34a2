"""The calibrated default "true" rig: its parameters and plant configuration.

The true rig carries the screw and slider friction the paper declares but never quantifies,
with the screw Coulomb torques calibrated by simulation to the paper's measured torque
maxima; ``docs/true-rig.md`` gives every value, why, and the calibration.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ctrl.rig.collect import collect_gains, collect_pd
from ctrl.rig.plant import PlantConfig
from ctrl.rig.sensors import SensorConfig
from ident.model.params import Params, default_params
from ident.model.profiles import Profile, iso14242_walking

__all__ = [
    "PAPER_TORQUE_MAX",
    "CALIBRATED",
    "default_true_params",
    "default_plant_config",
    "default_collector",
    "torque_maxima",
    "calibrate_screw_coulomb",
]

PAPER_TORQUE_MAX = (0.850, 0.806, 0.743)
"""[N m] the paper's measured motor-torque maxima per screw over an ISO 14242-1 cycle."""

CALIBRATED = {"screw_coulomb": (0.3118, 0.3148, 0.2896)}
"""[N m] result of :func:`calibrate_screw_coulomb` (rounded to 0.1 mN m)."""


def default_true_params() -> Params:
    """The calibrated true rig (table in docs/true-rig.md), SI."""
    p = default_params()
    return p.replace(
        slider_mass=1.05 * p.slider_mass,
        screw_inertia=1.05 * p.screw_inertia,
        platform_inertia=1.03 * p.platform_inertia,
        screw_coulomb=list(CALIBRATED["screw_coulomb"]),
        screw_viscous=[1.0e-3] * 3,
        screw_stribeck=[0.06] * 3,
        screw_stribeck_velocity=5.0,
        slider_coulomb=[15.0] * 3,
        slider_viscous=[30.0] * 3,
    )


def default_plant_config(params: Params | None = None, friction_law: str = "stribeck",
                         delay: int = 1, substeps: int = 6,
                         coarse_substeps: int | None = None) -> PlantConfig:
    """The default simulated rig (docs/true-rig.md) around ``params`` (default: true rig).

    Sub-stepping is adaptive (:func:`ctrl.rig.plant.plant_substeps`): ``substeps`` near reversals,
    ``coarse_substeps`` (default 1; 0 with ``"lugre"``, which needs ``substeps`` throughout)
    in calm periods, which start with every screw above 5 rad/s = 4 sign widths + 4 rad/s of
    margin for the speed a screw can lose within 1 ms (the ISO cycle's screw accelerations
    reach 2.7e3 rad/s^2), and |omega| above 0.3 rad/s (eq. 16 smoothing: its stiffness
    grows as 1 / |omega|).
    """
    if coarse_substeps is None:
        coarse_substeps = 0 if friction_law == "lugre" else 1
    return PlantConfig(
        params=default_true_params() if params is None else params,
        sign_width=jnp.asarray(0.25),
        lugre_sigma0=jnp.full(3, 240.0),
        lugre_sigma1=jnp.full(3, 0.4),
        torque_limit=jnp.asarray(3.8),
        hydraulic_tau=jnp.asarray(0.015),
        hydraulic_noise=jnp.asarray(20.0),
        friction_law=friction_law,
        delay=delay,
        substeps=substeps,
        coarse_substeps=coarse_substeps,
    )


def default_collector(profile: Profile, nominal: Params | None = None,
                      bandwidth_hz: float = 20.0, damping: float = 0.9,
                      velocity_cutoff_hz: float = 200.0, control_rate_hz: float = 1000.0):
    """The data-collection PD with gains designed on the nominal (paper) parameters."""
    nominal = default_params() if nominal is None else nominal
    kp, kd = collect_gains(nominal, profile, bandwidth_hz, damping)
    return collect_pd(nominal, kp, kd, velocity_cutoff_hz, control_rate_hz)


def torque_maxima(plant_cfg: PlantConfig, profile: Profile | None = None, seed: int = 0,
                  sensor_cfg: SensorConfig | None = None, measured: bool = False,
                  controller=None) -> np.ndarray:
    """Per-screw torque maxima (3,) [N m] over the second cycle of a closed-loop run.

    Args:
        plant_cfg: the rig.
        profile: default ISO 14242-1 walking.
        seed: PRNG seed of the run.
        sensor_cfg: default ideal sensors.
        measured: maxima of the measured torque (else of the applied torque).
        controller: default :func:`default_collector` of the profile.
    """
    from ctrl.rig.closed_loop import n_steps_of, simulate

    profile = iso14242_walking() if profile is None else profile
    sensor_cfg = SensorConfig.ideal() if sensor_cfg is None else sensor_cfg
    controller = default_collector(profile) if controller is None else controller
    n1 = n_steps_of(profile, 1)
    res = simulate(plant_cfg, controller, profile, 2, jax.random.PRNGKey(seed), sensor_cfg,
                   chunk_steps=n1)
    tau = res.meas.tau if measured else res.tau
    return np.asarray(tau)[n1:].max(axis=0)


def calibrate_screw_coulomb(params: Params | None = None, targets=PAPER_TORQUE_MAX,
                            iterations: int = 4, **plant_kwargs):
    """Screw Coulomb torques (3,) [N m] that make :func:`torque_maxima` equal ``targets``.

    Args:
        params: the rig to calibrate (default :func:`default_true_params`); its
            ``screw_coulomb`` is the starting point.
        targets: (3,) [N m] torque maxima to reach.
        iterations: fixed-point iterations c_i <- c_i + (target_i - max_i).
        **plant_kwargs: passed to :func:`default_plant_config`.

    Returns:
        (coulomb (3,), maxima (3,) reached, history list of (coulomb, maxima)).
    """
    p = default_true_params() if params is None else params
    c = np.asarray(p.screw_coulomb, dtype=np.float64)
    targets = np.asarray(targets, dtype=np.float64)
    history = []
    for _ in range(iterations):
        cfg = default_plant_config(p.replace(screw_coulomb=c), **plant_kwargs)
        m = torque_maxima(cfg)
        history.append((c.copy(), m))
        c = np.maximum(c + (targets - m), 0.0)
    cfg = default_plant_config(p.replace(screw_coulomb=c), **plant_kwargs)
    m = torque_maxima(cfg)
    history.append((c.copy(), m))
    return c, m, history
