"""A synthetic identification log of the simulated rig: closed loop, checks, :class:`RunLog`.

:func:`generate_log` runs the data-collection PD on a plant for a warm-up plus the logged
cycles, in chunks of one cycle, refuses a diverged run and returns the measured signals as
a log (``ident.logs.runlog``), the warm-up dropped; :func:`generate_logs` does the same for
several seeds in one vmapped run. Writing files is the caller's concern.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from ctrl.rig.closed_loop import n_steps_of, simulate, simulate_batch, to_runlog
from ctrl.rig.collect import collect_pd_info
from ctrl.rig.plant import PlantConfig
from ctrl.rig.sensors import SensorConfig
from ctrl.rig.true_rig import default_collector
from ctrl.rig.types import Controller
from ident.model.profiles import Profile
from ident.model.workspace import WorkspaceError, check_workspace

__all__ = ["check_profile_workspace", "generate_log", "generate_logs"]

NOTES = "synthetic log of the simulated true rig"
"""The sidecar's default ``notes``."""


def generate_log(plant_cfg: PlantConfig, sensor_cfg: SensorConfig, profile: Profile,
                 cycles: int, seed: int, *, skip_cycles: int = 1,
                 collector: Controller | None = None,
                 progress: Callable[[int, int], None] | None = None,
                 control_rate_hz: float = 1000.0,
                 notes: str = NOTES,
                 extra: dict | None = None):
    """Simulate ``skip_cycles + cycles`` cycles and return the log of the last ``cycles``.

    Args:
        plant_cfg: the simulated rig (its ``params`` go into the sidecar as the truth).
        sensor_cfg: the sensors.
        profile: the motion profile; its period must hold whole control samples.
        cycles: logged cycles (>= 1).
        seed: PRNG seed of the run (``PRNGKey(seed)``), recorded in the sidecar.
        skip_cycles: warm-up cycles simulated and dropped (>= 0).
        collector: the data-collection controller; default
            :func:`ctrl.rig.true_rig.default_collector` of the profile.
        progress: called as ``progress(done_cycles, total_cycles)`` after each cycle.
        control_rate_hz: [Hz] control and log sample rate.
        notes: free text for the sidecar.
        extra: more keys for the sidecar's ``extra`` (e.g. the regenerating command).

    Returns:
        The :class:`ident.logs.runlog.RunLog` (time restarts at 0 s after the warm-up).

    Raises:
        ValueError: bad counts, a profile outside the rig's workspace or without whole
            samples per period, or a run that diverged or left the workspace.
    """
    chunk, collector, total = _prepare("generate_log", plant_cfg, profile, cycles,
                                       skip_cycles, collector, control_rate_hz)

    def on_chunk(done, n):
        if progress is not None:
            progress(round(done / chunk), total)

    sim = simulate(plant_cfg, collector, profile, total, jax.random.PRNGKey(seed), sensor_cfg,
                   control_rate_hz=control_rate_hz, chunk_steps=chunk, on_chunk=on_chunk)
    return _log_of(jax.device_get(sim), seed, plant_cfg, sensor_cfg, profile, collector,
                   skip_cycles, control_rate_hz, notes, extra)


def generate_logs(plant_cfg: PlantConfig, sensor_cfg: SensorConfig, profile: Profile,
                  cycles: int, seeds, *, skip_cycles: int = 1,
                  collector: Controller | None = None, control_rate_hz: float = 1000.0,
                  notes: str = NOTES,
                  extra: dict | None = None) -> list:
    """:func:`generate_log` for several seeds in one vmapped closed-loop run.

    The run is :func:`ctrl.rig.closed_loop.simulate_batch` over ``PRNGKey(seed)``, with the
    checks and the log of :func:`generate_log` per seed. A lone seed is simulated in two
    lanes (itself twice): XLA compiles a one-lane batch as a different program, while from
    two lanes on each lane's numbers do not depend on the batch (measured for 2, 3, 4, 5 and
    8 lanes), so a seed's log does not depend on which seeds share its run. The numbers
    differ from :func:`generate_log`'s by rounding (vectorised code; ``docs/sweep.md``).

    Returns:
        Per seed its :class:`ident.logs.runlog.RunLog`, or the ValueError of its run's checks
        (diverged, left the workspace).

    Raises:
        ValueError: as :func:`generate_log` before anything runs (counts, profile), or no
            seeds.
    """
    seeds = [int(s) for s in seeds]
    if not seeds:
        raise ValueError("generate_logs: seeds: expected at least one seed")
    chunk, collector, total = _prepare("generate_logs", plant_cfg, profile, cycles,
                                       skip_cycles, collector, control_rate_hz)
    lanes = seeds if len(seeds) > 1 else seeds * 2
    keys = jnp.stack([jax.random.PRNGKey(s) for s in lanes])
    sim = jax.device_get(simulate_batch(plant_cfg, collector, profile, total, keys,
                                        sensor_cfg, control_rate_hz=control_rate_hz,
                                        chunk_steps=chunk))
    out = []
    for i, seed in enumerate(seeds):
        one = jax.tree.map(lambda x, i=i: x[i], sim)
        try:
            out.append(_log_of(one, seed, plant_cfg, sensor_cfg, profile, collector,
                               skip_cycles, control_rate_hz, notes, extra))
        except ValueError as err:
            out.append(err)
    return out


def _prepare(who, plant_cfg, profile, cycles, skip_cycles, collector, rate):
    """The checks before a run: (steps per cycle, collector, cycles in all)."""
    for name, v, lo in (("cycles", cycles, 1), ("skip_cycles", skip_cycles, 0)):
        if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < lo:
            raise ValueError(f"{who}: {name}: expected an integer >= {lo}, got {v!r}")
    chunk = n_steps_of(profile, 1, rate)  # raises without whole samples per cycle
    check_profile_workspace(plant_cfg.params, profile, rate)
    collector = default_collector(profile) if collector is None else collector
    return chunk, collector, int(skip_cycles) + int(cycles)


def _log_of(sim, seed, plant_cfg, sensor_cfg, profile, collector, skip_cycles, rate, notes,
            extra):
    """The checked log of one run (host arrays)."""
    _check_run(sim, plant_cfg, rate)
    return to_runlog(sim, profile, seed=int(seed), plant_cfg=plant_cfg, sensor_cfg=sensor_cfg,
                     controller_name=collector.name, controller_info=_info(collector),
                     skip_cycles=int(skip_cycles), control_rate_hz=rate, notes=notes,
                     extra=extra)


def check_profile_workspace(params, profile: Profile, control_rate_hz: float = 1000.0) -> None:
    """Refuse a profile whose reference leaves the rig's workspace, before anything runs.

    Checks one cycle at the control rate (every sample the controller will be asked to
    reach), so the collection gains are never designed on an unreachable pose.

    Raises:
        WorkspaceError: naming the profile, the first sample (and its time in the cycle),
            the leg and the limit crossed (:func:`ident.model.workspace.check_workspace`).
    """
    n = max(2, int(round(float(profile.period) * control_rate_hz)))
    t = np.arange(n) / control_rate_hz
    q_ref, _, _ = profile.angles(t)
    rep = check_workspace(params, q_ref, what=f"profile {profile.name!r} on the rig")
    if not rep.ok:
        raise WorkspaceError(f"{rep.message} (sample k is t = k / {control_rate_hz:g} Hz into "
                             "the cycle); the rig cannot follow this profile: reduce its "
                             "amplitudes or check its units (degrees?)")


def _info(controller: Controller) -> dict | None:
    """:func:`ctrl.rig.collect.collect_pd_info` of a collection PD; None for another one."""
    try:
        return collect_pd_info(controller)
    except TypeError:
        return None


def _check_run(sim, plant_cfg: PlantConfig, rate: float) -> None:
    """Refuse a diverged run (e.g. too few sub-steps for the friction's stiffness)."""
    bad = ~np.all(np.isfinite(np.asarray(sim.q)) & np.isfinite(np.asarray(sim.qd)), axis=-1)
    if bad.any():
        k = int(np.argmax(bad))
        raise ValueError(f"the simulation diverged at sample {k} (t = {k / rate:.3f} s): "
                         f"non-finite state; increase the plant's substeps (now "
                         f"{plant_cfg.substeps})")
    rep = check_workspace(plant_cfg.params, np.asarray(sim.q), what="the simulated rig")
    if not rep.ok:
        raise ValueError(f"{rep.message}; the run is not usable (unstable control or too "
                         f"few substeps, now {plant_cfg.substeps})")
