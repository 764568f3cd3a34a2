"""Friction that drifts over a wear test: the plant's time-varying friction and block logs.

A :class:`DriftConfig` describes how the true rig's friction moves with the test time t [s]
(the plant's own clock, zero at :func:`ctrl.rig.plant.plant_init`):

- a screw warm-up: the screw Coulomb and viscous torques fall exponentially as the grease
  warms, ``c(t) = c0 (1 + warmup_coulomb (1 - exp(-t / warmup_tau)))`` (viscous alike);
- the hip specimen's friction factor ``mu_h`` (eq. 16): a step of ``mu_step`` (relative) at
  ``mu_step_time``, a ramp of ``mu_ramp`` from ``mu_ramp_start`` to ``mu_ramp_end``;
- slow linear trends (relative per second) of ``mu_h`` and the screw Coulomb torque.

The values are held over each control period (evaluated at its start). ``PlantConfig.drift``
= None (the default) is the rig without drift, bit for bit the plant as before. The drift is
recorded with the plant in a log's sidecar (``extra.plant.drift``); a block log of a long
test (``experiments.studies.tracking.simulate_blocks``) also records its test time
(``extra.block``), so that the truth at every sample is :func:`drifted_params` at
``block.start_s + t``.

The Stribeck excess, the slider and joint friction and the thrust bearing do not drift.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from ctrl.rig.config_dict import check_keys, check_number
from ident.model.params import Params

__all__ = ["DriftConfig", "DRIFT_PRESETS", "drift_factors", "drifted_params", "drift_preset",
           "drift_truth"]

_FIELDS = ("warmup_coulomb", "warmup_viscous", "warmup_tau", "mu_step", "mu_step_time",
           "mu_ramp", "mu_ramp_start", "mu_ramp_end", "trend_mu", "trend_coulomb")


@dataclass(frozen=True)
class DriftConfig:
    """Time-varying friction of the true rig (a pytree of () float64 leaves, SI).

    Attributes:
        warmup_coulomb: () [1] relative final change of the screw Coulomb torques (-0.3:
            30 % lower once warm).
        warmup_viscous: () [1] relative final change of the screw viscous coefficients.
        warmup_tau: () [s] warm-up time constant (> 0).
        mu_step: () [1] relative step of the hip friction factor mu_h ...
        mu_step_time: () [s] ... at this test time (the step applies from the period that
            starts at or after it).
        mu_ramp: () [1] relative change of mu_h along a linear ramp ...
        mu_ramp_start, mu_ramp_end: () [s] ... from this test time to this one (end > start).
        trend_mu: () [1/s] slow linear trend of mu_h (relative change per second).
        trend_coulomb: () [1/s] slow linear trend of the screw Coulomb torques.

    Raises:
        ValueError: a non-finite value, warmup_tau <= 0, a ramp whose end is not after its
            start, or a relative factor that reaches -1 (friction would vanish) at a
            step/warm-up's full size.
    """

    warmup_coulomb: jax.Array = 0.0  # noqa: RUF009 (float leaves, converted in __post_init__)
    warmup_viscous: jax.Array = 0.0  # noqa: RUF009
    warmup_tau: jax.Array = 1.0  # noqa: RUF009
    mu_step: jax.Array = 0.0  # noqa: RUF009
    mu_step_time: jax.Array = 0.0  # noqa: RUF009
    mu_ramp: jax.Array = 0.0  # noqa: RUF009
    mu_ramp_start: jax.Array = 0.0  # noqa: RUF009
    mu_ramp_end: jax.Array = 1.0  # noqa: RUF009
    trend_mu: jax.Array = 0.0  # noqa: RUF009
    trend_coulomb: jax.Array = 0.0  # noqa: RUF009

    def __post_init__(self):
        vals = {}
        for f in _FIELDS:
            v = getattr(self, f)
            if not isinstance(v, _NUMERIC) or isinstance(v, jax.core.Tracer | bool):
                if isinstance(v, str | bool):
                    raise ValueError(f"DriftConfig.{f}: expected a number, got {v!r}")
                return  # a tracer or a tree-op placeholder (jit, tree.map): not a value
            x = np.asarray(v, dtype=np.float64)
            if x.shape != () or not np.isfinite(x):
                raise ValueError(f"DriftConfig.{f}: expected a finite number, got {v!r}")
            vals[f] = float(x)
        if vals["warmup_tau"] <= 0:
            raise ValueError(f"DriftConfig.warmup_tau: expected > 0 s, got {vals['warmup_tau']}")
        if vals["mu_ramp_end"] <= vals["mu_ramp_start"]:
            raise ValueError(f"DriftConfig.mu_ramp_end: expected > mu_ramp_start "
                             f"({vals['mu_ramp_start']} s), got {vals['mu_ramp_end']} s")
        for f in ("warmup_coulomb", "warmup_viscous", "mu_step", "mu_ramp"):
            if vals[f] <= -1:
                raise ValueError(f"DriftConfig.{f}: expected a relative change > -1 (the "
                                 f"friction would vanish or change sign), got {vals[f]}")
        for f in _FIELDS:
            object.__setattr__(self, f, jnp.asarray(vals[f], dtype=jnp.float64))

    def to_dict(self) -> dict:
        """Plain-JSON description {field: number} (SI)."""
        return {f: float(np.asarray(getattr(self, f))) for f in _FIELDS}

    @classmethod
    def from_dict(cls, d) -> DriftConfig:
        """The inverse of :meth:`to_dict`; raises ValueError naming a missing/unknown key."""
        check_keys("DriftConfig.from_dict", d, _FIELDS)
        for f in _FIELDS:
            check_number("DriftConfig.from_dict", f, d[f])
        return cls(**{f: float(d[f]) for f in _FIELDS})

    def replace(self, **changes) -> DriftConfig:
        """A copy with fields changed (checked again)."""
        unknown = set(changes) - set(_FIELDS)
        if unknown:
            raise ValueError(f"DriftConfig.replace: unknown field(s) {sorted(unknown)}")
        return DriftConfig(**{**self.to_dict(), **changes})


_NUMERIC = (int, float, np.ndarray, np.generic, jax.Array)


jax.tree_util.register_dataclass(DriftConfig, data_fields=list(_FIELDS), meta_fields=[])


def drift_factors(drift: DriftConfig, t):
    """Relative factors at test time t [s] (any shape): (coulomb, viscous, mu_h), each of t's
    shape [1] (1 = the rig's nominal friction)."""
    t = jnp.asarray(t, dtype=jnp.float64)
    warm = -jnp.expm1(-t / drift.warmup_tau)  # 1 - exp(-t / tau), 0 at t = 0
    ramp = jnp.clip((t - drift.mu_ramp_start) / (drift.mu_ramp_end - drift.mu_ramp_start),
                    0.0, 1.0)
    step = jnp.where(t >= drift.mu_step_time, 1.0, 0.0)
    f_c = 1.0 + drift.warmup_coulomb * warm + drift.trend_coulomb * t
    f_b = 1.0 + drift.warmup_viscous * warm
    f_mu = 1.0 + drift.mu_step * step + drift.mu_ramp * ramp + drift.trend_mu * t
    return f_c, f_b, f_mu


def drifted_params(params: Params, drift: DriftConfig | None, t) -> Params:
    """``params`` with the friction drifted to test time t () [s] (``params`` if drift is None).

    screw_coulomb (3,) and screw_viscous (3,) scale by the warm-up (and trend) factors,
    hip_mu by the specimen's factor; every other leaf is unchanged. Traceable in t.
    """
    if drift is None:
        return params
    f_c, f_b, f_mu = drift_factors(drift, t)
    return params.replace(screw_coulomb=params.screw_coulomb * f_c,
                          screw_viscous=params.screw_viscous * f_b,
                          hip_mu=params.hip_mu * f_mu)


def drift_truth(params: Params, drift: DriftConfig | None, t) -> dict:
    """The drifting true values at times t (N,) [s], numpy: ``screw_coulomb`` (N, 3) [N m],
    ``screw_viscous`` (N, 3) [N m s/rad], ``hip_mu`` (N,) [1], ``c_F`` (N,) [m] =
    r_h mu_h + r_t mu_t and ``c_0`` (N,) [N m] = r_t mu_t m_m g (the identifiable pair of
    ``ident.model.regressor``)."""
    t = np.asarray(t, dtype=np.float64).reshape(-1)
    if drift is None:
        f_c = f_b = f_mu = np.ones_like(t)
    else:
        f_c, f_b, f_mu = (np.asarray(x) for x in drift_factors(drift, t))
    p = jax.tree.map(np.asarray, params)
    mu = float(p.hip_mu) * f_mu
    c_0 = float(p.thrust_radius * p.thrust_mu * p.platform_mass * p.gravity)
    return {"screw_coulomb": f_c[:, None] * p.screw_coulomb[None, :],
            "screw_viscous": f_b[:, None] * p.screw_viscous[None, :], "hip_mu": mu,
            "c_F": float(p.hip_radius) * mu + float(p.thrust_radius * p.thrust_mu),
            "c_0": np.full_like(t, c_0)}


DRIFT_PRESETS = ("none", "warmup", "mu-step", "mu-ramp")
"""Named drifts of :func:`drift_preset` (``hipsim compare --drift``)."""


def drift_preset(name: str, duration_s: float, size: float | None = None) -> DriftConfig | None:
    """A named drift over a test of ``duration_s`` [s].

    - ``"none"``: None (no drift);
    - ``"warmup"``: screw Coulomb and viscous ``size`` (default -0.3) with time constant
      duration / 4 (98 % of the change reached at the end);
    - ``"mu-step"``: mu_h steps by ``size`` (default +0.3) at duration / 2;
    - ``"mu-ramp"``: mu_h ramps by ``size`` (default +0.3) from duration / 4 to 3/4 of it.

    Raises:
        ValueError: an unknown name or a duration that is not positive.
    """
    if name not in DRIFT_PRESETS:
        raise ValueError(f"drift: expected one of {DRIFT_PRESETS}, got {name!r}")
    if not (np.isfinite(duration_s) and duration_s > 0):
        raise ValueError(f"drift: duration_s: expected > 0 s, got {duration_s}")
    d = float(duration_s)
    if name == "none":
        return None
    if name == "warmup":
        s = -0.3 if size is None else float(size)
        return DriftConfig(warmup_coulomb=s, warmup_viscous=s, warmup_tau=d / 4)
    s = 0.3 if size is None else float(size)
    if name == "mu-step":
        return DriftConfig(mu_step=s, mu_step_time=d / 2)
    return DriftConfig(mu_ramp=s, mu_ramp_start=d / 4, mu_ramp_end=3 * d / 4)
