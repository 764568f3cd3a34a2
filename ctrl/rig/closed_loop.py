"""Closed-loop simulation of the rig: plant, sensors and a controller in one ``lax.scan``.

Row k pairs the truth of control period k with the measurements taken at its start; every
draw of sample k comes from ``fold_in(key, k)``, so chunking does not change a run.
``docs/true-rig.md`` gives the order of one sample and the chunked mode.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax import lax

from ctrl.rig.parallel import batch_map
from ctrl.rig.plant import PlantConfig, PlantState, plant_init, plant_readout, plant_step
from ctrl.rig.sensors import (
    N_SENSOR_DRAWS,
    SensorConfig,
    SensorNoise,
    SensorState,
    measure_state,
    measure_torque,
    sensors_init,
)
from ctrl.rig.types import Controller, Measurement, Reference
from ident.core.aot import exported_jit
from ident.core.transfer import to_device
from ident.model.profiles import Profile
from ident.model.transmission import screw_state

__all__ = ["SimCarry", "SimResult", "sim_init", "sim_run", "simulate", "simulate_batch",
           "n_steps_of", "to_runlog", "run_sensor_errors"]


class SimCarry(NamedTuple):
    """Everything carried from one control sample to the next.

    Attributes:
        plant: the plant state.
        sensors: the slow sensor states.
        ctrl: the controller's state (any pytree).
        tau_meas: (3,) [N m] the torque measured over the previous period.
    """

    plant: PlantState
    sensors: SensorState
    ctrl: Any
    tau_meas: jax.Array


class SimResult(NamedTuple):
    """Per control sample (leading axis N; with vmap, batch axes before it).

    Attributes:
        t: (N,) [s] sample times k / f_s.
        q, qd: (N, 3) [rad, rad/s] true gait state at t_k.
        qdd: (N, 3) [rad/s^2] true acceleration at t_k+ (see :mod:`ctrl.rig.plant`).
        load: (N,) [N] axial load applied over period k.
        tau: (N, 3) [N m] motor torque applied over period k (saturated, delayed).
        tau_cmd: (N, 3) [N m] the controller's command at t_k.
        z: (N, 3) [rad] LuGre bristle state at t_k (zeros for the other laws).
        meas: :class:`~ctrl.rig.types.Measurement` with (N, ...) leaves: encoder theta, AHRS
            attitude and load cell at t_k, and ``tau`` = the torque measured over period k.
        ref: :class:`~ctrl.rig.types.Reference` with (N, ...) leaves at t_k.
    """

    t: jax.Array
    q: jax.Array
    qd: jax.Array
    qdd: jax.Array
    load: jax.Array
    tau: jax.Array
    tau_cmd: jax.Array
    z: jax.Array
    meas: Measurement
    ref: Reference


def _reference(profile: Profile, t) -> Reference:
    q, qd, qdd, load = profile(t)
    return Reference(q=q, qd=qd, qdd=qdd, load=load)


def _draws(key, k) -> tuple[SensorNoise, jax.Array]:
    """Sample k's sensor draws and its hydraulic draw (), one vector of normals drawn with
    ``fold_in(key, k)``: the sensors' N_SENSOR_DRAWS first, the loading system's last."""
    z = jax.random.normal(jax.random.fold_in(key, k), (N_SENSOR_DRAWS + 1,))
    return SensorNoise.from_normals(z[:N_SENSOR_DRAWS]), z[N_SENSOR_DRAWS]


def _split_run_key(key):
    k_init, k_steps = jax.random.split(key)
    return k_init, k_steps


def run_sensor_errors(sensor_cfg: SensorConfig, key) -> SensorState:
    """The fixed sensor errors (torque gains, initial AHRS bias) of a run simulated with
    ``key`` (the key :func:`simulate` is given; ``jax.random.PRNGKey(seed)`` for a
    ``hipsim generate`` log): the truth for checking a calibration estimate."""
    return sensors_init(sensor_cfg, _split_run_key(key)[0])


@exported_jit(static_argnames=("controller", "control_rate_hz"))
def sim_init(plant_cfg: PlantConfig, controller: Controller, profile: Profile, key,
             sensor_cfg: SensorConfig, control_rate_hz: float = 1000.0) -> SimCarry:
    """The carry at sample 0: the plant on the reference at t = 0, the controller initialised.

    The controller's ``init`` sees the reference and the measurement of sample 0 (the same
    draw that sample 0's ``update`` sees).
    """
    dt = 1.0 / control_rate_hz
    k_init, k_steps = _split_run_key(key)
    ref0 = _reference(profile, jnp.asarray(0.0))
    x0 = plant_init(plant_cfg, ref0.q, ref0.qd, ref0.load)
    s0 = sensors_init(sensor_cfg, k_init)
    noise0, _ = _draws(k_steps, 0)
    theta0, _ = screw_state(plant_cfg.params, x0.q)
    meas0, _ = measure_state(sensor_cfg, s0, noise0, theta0, x0.q, x0.load, jnp.zeros(3), dt)
    return SimCarry(plant=x0, sensors=s0, ctrl=controller.init(ref0, meas0),
                    tau_meas=jnp.zeros(3))


@exported_jit(static_argnames=("controller", "n_steps", "control_rate_hz"))
def sim_run(plant_cfg: PlantConfig, controller: Controller, profile: Profile, key,
            sensor_cfg: SensorConfig, carry: SimCarry, k0, n_steps: int,
            control_rate_hz: float = 1000.0) -> tuple[SimCarry, SimResult]:
    """Run samples k0 .. k0 + n_steps - 1 from ``carry`` (one jitted ``lax.scan``).

    Args:
        plant_cfg, controller, profile, key, sensor_cfg: as :func:`simulate` (``key`` is the
            run's key, not a per-chunk one).
        carry: the carry at sample k0.
        k0: () integer, index of the first sample (may be traced).
        n_steps: number of samples (static).
        control_rate_hz: [Hz] control rate f_s (static).

    Returns:
        (carry at sample k0 + n_steps, :class:`SimResult` of the n_steps samples).
    """
    dt = 1.0 / control_rate_hz
    _, k_steps = _split_run_key(key)

    def step(c: SimCarry, xs):
        k, ref, noise, xi = xs
        t = k / control_rate_hz
        theta, n_sub = plant_readout(plant_cfg, c.plant.q, c.plant.qd)
        meas, sens = measure_state(sensor_cfg, c.sensors, noise, theta, c.plant.q, c.plant.load,
                                   c.tau_meas, dt)
        u, cs = controller.update(c.ctrl, t, meas, ref)
        x1, smp = plant_step(plant_cfg, c.plant, u, ref.load, xi, dt, n_sub)
        tau_meas = measure_torque(sensor_cfg, sens, noise, smp.tau)
        # t and ref are inputs of the chunk (None: empty leaves), filled in after the scan
        out = SimResult(t=None, q=smp.q, qd=smp.qd, qdd=smp.qdd, load=smp.load, tau=smp.tau,
                        tau_cmd=u, z=smp.z, meas=meas._replace(tau=tau_meas), ref=None)
        return SimCarry(plant=x1, sensors=sens, ctrl=cs, tau_meas=tau_meas), out

    ks = jnp.asarray(k0, dtype=jnp.int64) + jnp.arange(n_steps, dtype=jnp.int64)
    ts = ks / control_rate_hz
    # what does not depend on the state is computed for the whole chunk at once, vectorised,
    # outside the sequential loop: the reference and every random draw (the same values as
    # computing them sample by sample; the draws cost more than the plant when done per step)
    refs = jax.vmap(lambda t: _reference(profile, t))(ts)
    noise, xi = jax.vmap(lambda k: _draws(k_steps, k))(ks)
    carry, out = lax.scan(step, carry, (ks, refs, noise, xi))
    return carry, out._replace(t=ts, ref=refs)


def n_steps_of(profile: Profile, n_cycles: float, control_rate_hz: float = 1000.0) -> int:
    """Samples in ``n_cycles`` cycles; raises ValueError unless that is a whole number."""
    n = n_cycles * profile.period * control_rate_hz
    k = int(round(n))
    if k < 1 or abs(n - k) > 1e-9 * max(1.0, n):
        raise ValueError(
            f"n_cycles * period * control_rate = {n_cycles} * {profile.period} s * "
            f"{control_rate_hz} Hz = {n}: expected a whole number of samples >= 1")
    return k


def simulate(plant_cfg: PlantConfig, controller: Controller, profile: Profile, n_cycles,
             key, sensor_cfg: SensorConfig, control_rate_hz: float = 1000.0, *,
             chunk_steps: int | None = None,
             on_chunk: Callable[[int, int], None] | None = None) -> SimResult:
    """Closed-loop run of ``n_cycles`` cycles of ``profile`` from t = 0.

    Args:
        plant_cfg: the simulated rig.
        controller: any :class:`ctrl.rig.types.Controller` (a static argument of the compiled
            program: equal controllers share it).
        profile: the motion profile (the reference and the loading system's set point).
        n_cycles: number of cycles (static); n_cycles * period * rate must be whole.
        key: PRNG key of the run (every draw derives from it).
        sensor_cfg: the sensors (``SensorConfig.ideal()`` for the truth).
        control_rate_hz: [Hz] control and logging rate (static).
        chunk_steps: None: one scan over all samples. An integer: equal chunks of that
            many samples (the last one padded and cut), so any run length reuses one
            compiled program; results are identical either way up to compilation (the same
            per-sample arithmetic).
        on_chunk: called as ``on_chunk(done, total)`` after each chunk (host progress).

    Returns:
        :class:`SimResult` with N = n_cycles * period * rate samples.
    """
    return _chunked(sim_init, sim_run, plant_cfg, controller, profile, n_cycles, key, sensor_cfg,
                    control_rate_hz, chunk_steps, on_chunk)


def _program_profile(profile: Profile) -> Profile:
    """``profile`` under the default name: the name is a static field of the pytree but
    enters no computation, so runs of two profiles with the same period and shapes (e.g. a
    generation and its validation run, ``Profile.with_harmonics``) share their programs."""
    default = Profile.__dataclass_fields__["name"].default
    return profile if profile.name == default else dataclasses.replace(profile, name=default)


def _strong_floats(tree):
    """``tree`` with its weakly typed float leaves (Python floats, ``jnp.asarray(0.25)``) as
    float64 arrays: the same values and arithmetic (every float is float64 here), but a
    weak and a strong leaf are two signatures, so a configuration built in code and the same
    one read back from a sidecar (``PlantConfig.replace`` makes float64 arrays) would not
    share their compiled programs."""
    def strong(x):
        if isinstance(x, float) or (getattr(x, "weak_type", False)
                                    and jnp.issubdtype(x.dtype, jnp.floating)):
            return np.asarray(x, dtype=np.float64)
        return x

    return jax.tree.map(strong, tree)


def _chunked(init, run, plant_cfg, controller, profile, n_cycles, key, sensor_cfg,
             control_rate_hz, chunk_steps, on_chunk):
    n = n_steps_of(profile, n_cycles, control_rate_hz)
    profile = _program_profile(profile)
    plant_cfg, sensor_cfg = _strong_floats(plant_cfg), _strong_floats(sensor_cfg)
    carry = init(plant_cfg, controller, profile, key, sensor_cfg, control_rate_hz)
    if chunk_steps is None:
        _, res = run(plant_cfg, controller, profile, key, sensor_cfg, carry, 0, n,
                     control_rate_hz)
        if on_chunk is not None:
            on_chunk(n, n)
        return res
    if not (isinstance(chunk_steps, int) and chunk_steps >= 1):
        raise ValueError(f"chunk_steps: expected an integer >= 1 or None, got {chunk_steps!r}")
    parts = []
    for k0 in range(0, n, chunk_steps):
        carry, res = run(plant_cfg, controller, profile, key, sensor_cfg, carry, k0,
                         chunk_steps, control_rate_hz)
        parts.append(res)
        if on_chunk is not None:
            on_chunk(min(k0 + chunk_steps, n), n)
    axis = np.ndim(parts[0].t) - 1  # the time axis (after any vmap batch axes)
    if any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves(parts[0])):
        # inside a trace (simulate under jax.vmap or jit): joined in the traced program
        return jax.tree.map(lambda *xs: jnp.concatenate(xs, axis=axis)[
            (slice(None),) * axis + (slice(0, n),)], *parts)
    # joined on the host (device ops here would compile one program per leaf shape)
    return jax.tree.map(lambda *xs: to_device(np.take(
        np.concatenate([np.asarray(x) for x in xs], axis=axis), np.arange(n), axis=axis)),
        *parts)


@functools.partial(jax.jit, static_argnames=("controller", "control_rate_hz"))
def _sim_init_batch(plant_cfg, controller, profile, keys, sensor_cfg, control_rate_hz=1000.0):
    return batch_map(lambda k: sim_init(plant_cfg, controller, profile, k, sensor_cfg,
                                        control_rate_hz), keys)


@functools.partial(jax.jit, static_argnames=("controller", "n_steps", "control_rate_hz"))
def _sim_run_batch(plant_cfg, controller, profile, keys, sensor_cfg, carry, k0, n_steps,
                   control_rate_hz=1000.0):
    return batch_map(lambda k, c: sim_run(plant_cfg, controller, profile, k, sensor_cfg, c, k0,
                                          n_steps, control_rate_hz), keys, carry)


def simulate_batch(plant_cfg: PlantConfig, controller: Controller, profile: Profile, n_cycles,
                   keys, sensor_cfg: SensorConfig, control_rate_hz: float = 1000.0, *,
                   chunk_steps: int | None = None,
                   on_chunk: Callable[[int, int], None] | None = None) -> SimResult:
    """:func:`simulate` for a batch of keys (B, 2): one run per key, split across devices.

    The runs are those of ``jax.vmap`` over :func:`simulate` (the same per-run arithmetic),
    with the batch divided among the local devices by :func:`ctrl.rig.parallel.batch_map`: on a
    CPU shown as several devices (``ident.core.runtime.configure_host_devices``, which
    ``benchmarks/bench_sim.py`` calls) the slices run in parallel; with one device it is
    ``vmap``.

    Returns:
        :class:`SimResult` with leaves of shape (B, N, ...).
    """
    keys = jnp.asarray(keys)
    if keys.ndim != 2:
        raise ValueError(f"simulate_batch: expected keys of shape (B, 2), got {keys.shape}")
    return _chunked(_sim_init_batch, _sim_run_batch, plant_cfg, controller, profile, n_cycles,
                    keys, sensor_cfg, control_rate_hz, chunk_steps, on_chunk)


def to_runlog(sim: SimResult, profile: Profile, *, seed: int | None, plant_cfg: PlantConfig,
              sensor_cfg: SensorConfig, controller_name: str = "controller",
              controller_info: dict | None = None, skip_cycles: int = 0,
              control_rate_hz: float = 1000.0, notes: str = "", extra: dict | None = None):
    """An :class:`ident.logs.runlog.RunLog` of the measured signals of one simulated run.

    The log holds what the rig would record: encoder theta, measured torque, load cell, AHRS
    attitude, and the reference gait angles and load. The truth stays out of the table; the
    true parameters go into the sidecar's ``true_params`` (``hipsim.params/1`` dict) and the
    plant and sensor configuration into ``extra``.

    Args:
        sim: an un-batched :class:`SimResult`.
        profile: the profile that was run (name and period for the sidecar).
        seed: the run's seed (sidecar), or None.
        plant_cfg, sensor_cfg: the configuration that was run.
        controller_name: recorded in ``extra``.
        controller_info: the controller's settings as plain JSON (e.g.
            :func:`ctrl.rig.collect.collect_pd_info`), recorded as ``extra.collector``: what
            output-error identification (``ctrl.sysid``) needs to replay the run.
        skip_cycles: whole cycles to drop from the start (warm-up); the log's time restarts
            at 0 s there (the profile phase is unchanged).
        control_rate_hz: [Hz] the run's control rate (the log's sample rate).
        notes: free text for the sidecar.
        extra: more keys for the sidecar's ``extra``.

    Returns:
        The :class:`~ident.logs.runlog.RunLog`.
    """
    from ident.logs.runlog import RunLog, make_meta
    from ident.model.params_io import params_to_json_dict

    if np.ndim(sim.t) != 1:
        raise ValueError(f"to_runlog: expected one run (t of shape (N,)), got t of shape "
                         f"{np.shape(sim.t)}; index the batch first")
    skip = n_steps_of(profile, skip_cycles, control_rate_hz) if skip_cycles else 0
    n = np.shape(sim.t)[0] - skip
    if n < 2:
        raise ValueError(f"to_runlog: {np.shape(sim.t)[0]} samples, skipping {skip} leaves "
                         f"{n}; need at least 2")

    def cut(x):
        return np.asarray(x)[skip:]

    meta = make_meta(
        profile.name, profile.period, source="synthetic", sample_rate_hz=control_rate_hz,
        seed=seed, true_params=params_to_json_dict(plant_cfg.params), notes=notes,
        load_timing="period",  # the plant holds the load over each period (ctrl.rig.plant)
        extra={"plant": plant_cfg.to_dict(), "sensors": sensor_cfg.to_dict(),
               "controller": controller_name, "warmup_cycles": int(skip_cycles),
               **({"collector": controller_info} if controller_info is not None else {}),
               **(extra or {})})
    return RunLog(
        t=np.arange(n) / control_rate_hz, theta=cut(sim.meas.theta), tau=cut(sim.meas.tau),
        load=cut(sim.meas.load), attitude=cut(sim.meas.attitude), ref_q=cut(sim.ref.q),
        ref_load=cut(sim.ref.load), meta=meta)
