"""Adaptive friction compensation: an augmented PD whose feedforward follows online estimates.

:func:`adaptive_feedforward` is the model feedforward of :func:`ctrl.control.controllers.
feedforward` (the previewed reference, the measured load) with the eight tracked friction
and load coordinates of :mod:`ident.track.data` (c_F, c_0, screw Coulomb and viscous)
replaced by the estimate of a random-walk Kalman filter (:mod:`ident.track.kalman`) that
runs inside the closed-loop ``lax.scan``; everything else (inertias, geometry) stays at the
offline fit. Per sample:

1. (Y, tau0) = the tracked regressor and offset of the offline model at the previewed
   reference (one forward-mode linearisation, :func:`ident.model.regressor.regressor`);
   the feedforward is tau0 + Y theta_hat;
2. the command is PD + feedforward;
3. the filter is updated with the pseudo-measurement z = command - tau0 = Y theta + PD
   torque: whatever the PD has to add is model error, so the estimate moves until the PD's
   share vanishes on average. Rows are gated on the reference screw speed (the viscous
   column of Y is the screw rate): no update while a screw is near rest (reversals, where
   the plant sticks and the smooth model is wrong).

:func:`drifting_oracle_feedforward` is the reference point: the feedforward of the plant's
true static friction drifted to the test time (``ctrl.rig.drift``), i.e. what a
compensation that knows the drift exactly would do.
"""

from __future__ import annotations

import jax.numpy as jnp

from ctrl.control.controllers import augmented_pd, plain_pd, preview
from ctrl.control.gains import GainDesign
from ctrl.rig.drift import drifted_params
from ctrl.rig.plant import PlantConfig, static_params
from ctrl.rig.types import Controller, Measurement, Reference
from ident.model.dynamics import torque
from ident.model.params import Params
from ident.model.regressor import linear_coords, regressor
from ident.track.data import DEFAULT_MIN_SCREW_SPEED, tracked_spec
from ident.track.kalman import KFState, kf_step

__all__ = ["AdaptiveSettings", "adaptive_feedforward", "augmented_adaptive",
           "drifting_oracle_feedforward", "augmented_drift_oracle"]

# column scales of the tracked coordinates when the offline value is zero (c_F [m], c_0
# [N m], Coulomb [N m], viscous [N m s/rad]): ident.model.regressor.TYPICAL_SCALES' sizes
_TYPICAL = (3e-3, 0.3, 0.1, 0.1, 0.1, 2e-3, 2e-3, 2e-3)


class AdaptiveSettings:
    """Settings of :func:`adaptive_feedforward` (plain Python numbers, hashable).

    Attributes:
        walk_rel: relative random-walk std per sqrt(second) of each tracked term (how fast
            the filter lets the friction move). The defaults were chosen on a 20-cycle
            warm-up of -30 % (time constant 5 s, 30 times faster than the issue's 600
            cycles): RMS error of the adaptive variant 1.53x the drifting oracle's over
            the run, 1.12x over its last quarter, against 3.2x / 1.17x with walk_rel 3e-3
            and 1.46x / 1.40x with 3e-2.
        prior_rel: relative std of the offline values at the start.
        noise_std: [N m] std of the pseudo-measurement (the PD torque's fluctuation).
        min_screw_speed: [rad/s] the excitation gate on the reference screw speed.
        hold_c0: keep c_0 (thrust bearing) at the offline fit.
    """

    def __init__(self, walk_rel: float = 1e-2, prior_rel: float = 0.02,
                 noise_std: float = 0.01, min_screw_speed: float = DEFAULT_MIN_SCREW_SPEED,
                 hold_c0: bool = True):
        for n, v in (("walk_rel", walk_rel), ("prior_rel", prior_rel),
                     ("noise_std", noise_std), ("min_screw_speed", min_screw_speed)):
            if not (isinstance(v, int | float) and v >= 0 and v == v):
                raise ValueError(f"AdaptiveSettings.{n}: expected a number >= 0, got {v!r}")
        if noise_std <= 0 or prior_rel <= 0:
            raise ValueError("AdaptiveSettings: noise_std and prior_rel must be > 0")
        self.walk_rel, self.prior_rel = float(walk_rel), float(prior_rel)
        self.noise_std, self.min_screw_speed = float(noise_std), float(min_screw_speed)
        self.hold_c0 = bool(hold_c0)

    def _key(self):
        return (self.walk_rel, self.prior_rel, self.noise_std, self.min_screw_speed,
                self.hold_c0)

    def __eq__(self, other):
        return isinstance(other, AdaptiveSettings) and self._key() == other._key()

    def __hash__(self):
        return hash(self._key())


def adaptive_feedforward(params_offline: Params, lead_time: float = 0.0, dt: float = 1e-3,
                         settings: AdaptiveSettings | None = None,
                         name: str = "adaptive-feedforward") -> Controller:
    """The feedforward with online friction estimates (module doc); its torque is the
    feedforward alone, the filter is updated by :func:`augmented_adaptive`'s sum with the PD
    (which passes the PD torque through the state's ``"pd_tau"``).

    Args:
        params_offline: the offline fit (inertias, geometry, initial friction).
        lead_time: [s] reference preview, as :func:`ctrl.control.controllers.feedforward`.
        dt: [s] control period.
        settings: :class:`AdaptiveSettings`.
        name: label.

    Returns:
        A :class:`ctrl.rig.types.Controller` whose ``update`` takes the state's
        ``"pd_tau"`` (3,) [N m] (the PD torque of this sample) and returns the feedforward.
    """
    st = AdaptiveSettings() if settings is None else settings
    spec = tracked_spec()
    n_p = spec.n_linear
    free = jnp.asarray([0.0 if (st.hold_c0 and i == 1) else 1.0 for i in range(n_p)])

    def scales():
        th0 = linear_coords(spec, params_offline)
        return th0, jnp.where(jnp.abs(th0) > 0, jnp.abs(th0), jnp.asarray(_TYPICAL))

    def init(ref0: Reference, meas0):
        th0, s = scales()
        u0 = th0 / s
        P0 = jnp.diag((st.prior_rel * jnp.maximum(jnp.abs(u0), 1e-3)) ** 2 * free)
        return {"qdd_prev": ref0.qdd, "load_prev": ref0.load,
                "kf": KFState(x=u0, P=P0), "pd_tau": jnp.zeros(3)}

    def update(state, t, meas: Measurement, ref: Reference):
        th0, s = scales()
        r = preview(ref, (ref.qdd - state["qdd_prev"]) / dt, lead_time)
        load = meas.load + lead_time * (ref.load - state["load_prev"]) / dt
        Y, tau0 = regressor(params_offline, spec, r.q[None], r.qd[None], r.qdd[None],
                            load[None])
        Y, tau0 = Y[0], tau0[0]  # (3, P) [N m per unit], (3,) [N m]
        H = Y * s[None, :]
        kf = state["kf"]
        ff = tau0 + H @ kf.x
        # gate: the viscous column of screw i is its (reference) rate
        thd = jnp.stack([Y[i, 5 + i] for i in range(3)])
        mask = (jnp.abs(thd) >= st.min_screw_speed).astype(jnp.float64)
        q_walk = (st.walk_rel * jnp.maximum(jnp.abs(th0 / s), 1e-3)) ** 2 * dt * free
        z = ff + state["pd_tau"] - tau0
        kf, _ = kf_step(kf, H, z, jnp.diag(q_walk), jnp.full(3, st.noise_std**2), mask)
        return ff, {"qdd_prev": ref.qdd, "load_prev": ref.load, "kf": kf,
                    "pd_tau": state["pd_tau"]}

    return Controller(init=init, update=update, name=name)


def _pd_plus_adaptive(pd: Controller, ff: Controller, name: str) -> Controller:
    """PD + :func:`adaptive_feedforward`, the PD torque of each sample fed to the filter.

    The filter learns from the command it completes: its pseudo-measurement at sample k is
    the feedforward of sample k plus the PD torque of sample k - 1 (the PD's share of the
    previous command: the model error the PD had to cover), so the feedforward of sample
    k does not depend on its own PD term."""

    def init(ref0, meas0):
        return (pd.init(ref0, meas0), ff.init(ref0, meas0))

    def update(state, t, meas, ref):
        s_pd, s_ff = state
        tau_pd, s_pd = pd.update(s_pd, t, meas, ref)
        tau_ff, s_ff = ff.update(s_ff, t, meas, ref)
        s_ff = {**s_ff, "pd_tau": tau_pd}
        return tau_pd + tau_ff, (s_pd, s_ff)

    return Controller(init=init, update=update, name=name)


def augmented_adaptive(params_identified: Params, design: GainDesign,
                       pd: Controller | None = None,
                       settings: AdaptiveSettings | None = None) -> Controller:
    """PD + adaptive feedforward (the ``"augmented-adaptive"`` variant): the identified model
    with its friction and load terms followed online; lead time (d + 1/2) dt as every
    augmented variant; ``pd`` defaults to :func:`ctrl.control.controllers.plain_pd`."""
    pd = plain_pd(params_identified, design) if pd is None else pd
    lead = (design.delay_samples + 0.5) * design.dt
    ff = adaptive_feedforward(params_identified, lead_time=lead, dt=design.dt,
                              settings=settings)
    return _pd_plus_adaptive(pd, ff, "augmented-adaptive")


def drifting_oracle_feedforward(plant_cfg: PlantConfig, lead_time: float = 0.0,
                                dt: float = 1e-3,
                                name: str = "drift-oracle-feedforward") -> Controller:
    """Feedforward of the plant's true static friction (:func:`ctrl.rig.plant.static_params`)
    drifted to the time it acts on, t + lead_time (:func:`ctrl.rig.drift.drifted_params`);
    the previewed reference and measured load as :func:`ctrl.control.controllers.
    feedforward`. Without a drift it is that feedforward of the true parameters."""
    true = static_params(plant_cfg)

    def init(ref0: Reference, meas0):
        return {"qdd_prev": ref0.qdd, "load_prev": ref0.load}

    def update(state, t, meas: Measurement, ref: Reference):
        r = preview(ref, (ref.qdd - state["qdd_prev"]) / dt, lead_time)
        load = meas.load + lead_time * (ref.load - state["load_prev"]) / dt
        p = drifted_params(true, plant_cfg.drift, t + lead_time)
        return torque(p, r.q, r.qd, r.qdd, load), {"qdd_prev": ref.qdd, "load_prev": ref.load}

    return Controller(init=init, update=update, name=name)


def augmented_drift_oracle(plant_cfg: PlantConfig, design: GainDesign,
                           pd: Controller | None = None) -> Controller:
    """PD + :func:`drifting_oracle_feedforward` (the ``"augmented-drift-oracle"`` variant);
    the PD of every variant (:func:`ctrl.control.controllers.plain_pd` on the true
    geometry, which is the identified one's)."""
    pd = plain_pd(plant_cfg.params, design) if pd is None else pd
    lead = (design.delay_samples + 0.5) * design.dt
    ff = drifting_oracle_feedforward(plant_cfg, lead_time=lead, dt=design.dt)
    return augmented_pd(pd, ff, name="augmented-drift-oracle")
