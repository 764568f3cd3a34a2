"""Sensor models of the rig: motor encoders, drive-current torque, AHRS, load cell.

Every random draw comes from a JAX PRNG key passed in, so a seed fixes the whole run.
``docs/true-rig.md`` gives the defaults of :class:`SensorConfig` and why.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ctrl.rig.config_dict import check_keys, check_number
from ctrl.rig.types import Measurement

__all__ = [
    "SensorConfig",
    "SensorState",
    "SensorNoise",
    "sensors_init",
    "draw_sensor_noise",
    "N_SENSOR_DRAWS",
    "measure_state",
    "measure_torque",
    "quantise",
]

_DEG = jnp.pi / 180.0


@dataclass(frozen=True)
class SensorConfig:
    """Sensor parameters (a pytree of float64 array leaves; see docs/true-rig.md).

    Attributes:
        encoder_counts: () [counts/rev] motor encoder resolution; 0 = no quantisation.
        torque_noise: () [N m] standard deviation of the measured-torque noise.
        torque_gain_error: () [1] standard deviation of the per-motor gain error drawn once
            per run (measured = (1 + g_i) applied + noise).
        ahrs_noise: () [rad] standard deviation of the AHRS white noise per axis.
        ahrs_bias_walk: () [rad/sqrt(s)] AHRS bias random-walk intensity per axis.
        ahrs_bias0: () [rad] standard deviation of the initial AHRS bias per axis.
        load_noise: () [N] standard deviation of the load-cell noise.
    """

    encoder_counts: jax.Array
    torque_noise: jax.Array
    torque_gain_error: jax.Array
    ahrs_noise: jax.Array
    ahrs_bias_walk: jax.Array
    ahrs_bias0: jax.Array
    load_noise: jax.Array

    @classmethod
    def default(cls) -> SensorConfig:
        """The documented defaults (docs/true-rig.md)."""
        return cls.make(encoder_counts=2.0**17, torque_noise=5e-3, torque_gain_error=0.01,
                        ahrs_noise=0.05 * _DEG, ahrs_bias_walk=0.03 * _DEG,
                        ahrs_bias0=0.0, load_noise=5.0)

    @classmethod
    def ideal(cls) -> SensorConfig:
        """Perfect sensors: the measurements equal the plant's truth."""
        return cls.make(encoder_counts=0.0, torque_noise=0.0, torque_gain_error=0.0,
                        ahrs_noise=0.0, ahrs_bias_walk=0.0, ahrs_bias0=0.0, load_noise=0.0)

    @classmethod
    def make(cls, **values) -> SensorConfig:
        """Build from plain numbers (converted to float64 arrays, checked >= 0)."""
        names = [f.name for f in dataclasses.fields(cls)]
        missing = [n for n in names if n not in values]
        unknown = [n for n in values if n not in names]
        if missing or unknown:
            raise ValueError(f"SensorConfig: missing {missing}, unknown {unknown}")
        out = {}
        for n in names:
            v = jnp.asarray(values[n], dtype=jnp.float64)
            if v.shape != ():
                raise ValueError(f"SensorConfig.{n}: expected a scalar, got shape {v.shape}")
            if not bool(jnp.isfinite(v)) or float(v) < 0:
                raise ValueError(f"SensorConfig.{n}: expected a finite value >= 0, got {v}")
            out[n] = v
        return cls(**out)

    def replace(self, **changes) -> SensorConfig:
        """A copy with some values changed (checked as in :meth:`make`)."""
        return SensorConfig.make(**{**self.to_dict(), **changes})

    def to_dict(self) -> dict[str, float]:
        """Plain floats, keyed by field name (SI)."""
        return {f.name: float(getattr(self, f.name)) for f in dataclasses.fields(self)}

    @classmethod
    def from_dict(cls, d) -> SensorConfig:
        """The inverse of :meth:`to_dict` (e.g. a log sidecar's ``extra.sensors``).

        Args:
            d: mapping of every field name to a number (SI, as :meth:`to_dict` writes).

        Returns:
            The :class:`SensorConfig` (checked as in :meth:`make`).

        Raises:
            ValueError: ``d`` is not a mapping, a key is missing or unknown, or a value is
                not a finite number >= 0 (the message names the key).
        """
        names = [f.name for f in dataclasses.fields(cls)]
        check_keys("SensorConfig.from_dict", d, names)
        for n in names:
            check_number("SensorConfig.from_dict", n, d[n])
        return cls.make(**d)


jax.tree_util.register_dataclass(
    SensorConfig, data_fields=[f.name for f in dataclasses.fields(SensorConfig)],
    meta_fields=[])


class SensorState(NamedTuple):
    """Slow sensor states.

    Attributes:
        ahrs_bias: (2, 3) [rad] current AHRS bias of platform 1 and 2 (FE, AA, IER).
        torque_gain: (3,) [1] gain error g_i of each motor's torque measurement.
    """

    ahrs_bias: jax.Array
    torque_gain: jax.Array


def sensors_init(cfg: SensorConfig, key) -> SensorState:
    """Draw the run's fixed sensor errors (gain errors, initial AHRS bias)."""
    k1, k2 = jax.random.split(key)
    return SensorState(
        ahrs_bias=cfg.ahrs_bias0 * jax.random.normal(k1, (2, 3)),
        torque_gain=cfg.torque_gain_error * jax.random.normal(k2, (3,)),
    )


def quantise(theta, counts):
    """Round screw angles (..., 3) [rad] to whole encoder counts; counts = 0: unchanged."""
    ideal = counts <= 0
    step = 2 * jnp.pi / jnp.where(ideal, 1.0, counts)
    return jnp.where(ideal, theta, jnp.round(theta / step) * step)


class SensorNoise(NamedTuple):
    """The standard-normal draws of one control sample (unit variance, dimensionless).

    Drawn apart from their use (:func:`draw_sensor_noise`) so that a closed-loop run can draw
    a whole chunk of samples at once, vectorised, outside its sequential loop: the same bits
    as drawing them sample by sample, at a fraction of the cost. The fields are consecutive
    slices of one vector of :data:`N_SENSOR_DRAWS` normals (:meth:`from_normals`).

    Attributes:
        att: (2, 3) AHRS white noise of platform 1 and 2 (FE, AA, IER).
        load: () load-cell noise.
        walk: (2, 3) AHRS bias random-walk increments.
        torque: (3,) torque-measurement noise per motor.
    """

    att: jax.Array
    load: jax.Array
    walk: jax.Array
    torque: jax.Array


    @classmethod
    def from_normals(cls, z) -> SensorNoise:
        """Unpack (N_SENSOR_DRAWS,) normals: att z[0:6], load z[6], walk z[7:13], torque
        z[13:16]."""
        return cls(att=z[0:6].reshape(2, 3), load=z[6], walk=z[7:13].reshape(2, 3),
                   torque=z[13:16])


N_SENSOR_DRAWS = 16
"""Standard normals per control sample that the sensors read (:class:`SensorNoise`)."""


def draw_sensor_noise(key) -> SensorNoise:
    """The :class:`SensorNoise` of one sample: one vector draw of ``N_SENSOR_DRAWS`` normals.

    One threefry call for all of them: a key split per field cost 2.5x as much, more than
    the plant's own arithmetic in a batch of runs (``benchmarks/bench_sim.py``).
    """
    return SensorNoise.from_normals(jax.random.normal(key, (N_SENSOR_DRAWS,)))


def measure_state(cfg: SensorConfig, state: SensorState, noise: SensorNoise, theta, q, load,
                  tau_prev, dt):
    """Sensor readings at a control sample, and the sensor state of the next sample.

    Args:
        cfg: sensor parameters.
        state: sensor state at this sample.
        noise: this sample's draws (:func:`draw_sensor_noise`).
        theta: (3,) [rad] true screw angles.
        q: (3,) [rad] true gait angles (both platforms share them).
        load: () [N] true axial load.
        tau_prev: (3,) [N m] the measured torque of the previous period (passed through
            into :class:`~ctrl.rig.types.Measurement` for the controller).
        dt: [s] control period (for the bias random walk).

    Returns:
        (:class:`~ctrl.rig.types.Measurement`, next :class:`SensorState`).
    """
    att = q[None, :] + state.ahrs_bias + cfg.ahrs_noise * noise.att
    meas = Measurement(
        theta=quantise(theta, cfg.encoder_counts),
        attitude=att,
        load=load + cfg.load_noise * noise.load,
        tau=tau_prev,
    )
    bias = state.ahrs_bias + cfg.ahrs_bias_walk * jnp.sqrt(dt) * noise.walk
    return meas, state._replace(ahrs_bias=bias)


def measure_torque(cfg: SensorConfig, state: SensorState, noise: SensorNoise, tau):
    """Measured motor torque (3,) [N m]: (1 + g_i) tau_i + white noise (``noise.torque``)."""
    return (1.0 + state.torque_gain) * tau + cfg.torque_noise * noise.torque
