"""Adaptive sub-stepping of the plant and batches split across devices.

The plant integrates calm periods (every screw fast, the platforms turning) with
``coarse_substeps`` RK4 sub-steps and the periods near reversals with ``substeps``
(:func:`ctrl.rig.plant.plant_substeps`); :func:`ctrl.rig.closed_loop.simulate_batch` splits a
batch of runs across devices (:mod:`ctrl.rig.parallel`).
"""

import dataclasses
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import ident
from ctrl.rig.closed_loop import simulate
from ctrl.rig.plant import PlantConfig, plant_readout, plant_substeps
from ctrl.rig.sensors import SensorConfig
from ctrl.rig.true_rig import default_collector, default_plant_config
from ident.core.runtime import (
    ENV_CACHE,
    ENV_DEVICES,
    compile_cache_dir,
    configure_host_devices,
    enable_compile_cache,
    host_devices_flag,
)
from ident.model.leg_kinematics import kinematics
from ident.model.transmission import screw_state

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def iso():
    return ident.iso14242_walking()


@pytest.mark.slow
def test_calm_periods_get_the_coarse_count(iso):
    cfg = default_plant_config()
    assert (cfg.substeps, cfg.coarse_substeps) == (6, 1)
    t = jnp.arange(0.0, iso.period, 1e-3)
    q, qd, _, _ = jax.vmap(iso)(t)
    n = np.asarray(jax.vmap(lambda a, b: plant_substeps(cfg, a, b))(q, qd))
    # the criterion recomputed from its definition
    _, thd = screw_state(cfg.params, q, qd)
    omega = kinematics(cfg.params, q, qd, jnp.zeros_like(q)).omega
    calm = (np.abs(np.asarray(thd)).min(axis=1) >= 5.0) & (
        np.linalg.norm(np.asarray(omega), axis=1) >= 0.3)
    np.testing.assert_array_equal(n, np.where(calm, 1, 6))
    # the ISO cycle has both kinds: most periods calm, the reversals not
    assert 0.02 < (n == 6).mean() < 0.2
    # the readout's screw angles are the encoders' (one kinematics serves both)
    th, n1 = plant_readout(cfg, q[10], qd[10])
    np.testing.assert_allclose(th, screw_state(cfg.params, q[10])[0], rtol=0, atol=1e-12)
    assert int(n1) == n[10]
    fixed = dataclasses.replace(cfg, coarse_substeps=0)
    assert int(plant_substeps(fixed, q[10], qd[10])) == 6


@pytest.mark.slow
def test_adaptive_is_as_accurate_as_fixed(iso):
    """Closed loop over 0.6 s (eight screw reversals), ideal sensors, against 24 fixed sub-steps.

    The error of the integration sits near the reversals, where both schemes take 6
    sub-steps; the calm periods add almost nothing with one. Tolerance: the adaptive error
    within 1.5x the fixed one (plus 1e-9 rad for rounding) and below 5e-6 rad, a tenth
    of an encoder count (4.8e-5 rad).
    """
    ctl = default_collector(iso)
    base = default_plant_config(substeps=24, coarse_substeps=0)

    def run(cfg):
        r = simulate(cfg, ctl, iso, 0.6, jax.random.PRNGKey(0), SensorConfig.ideal())
        return np.asarray(screw_state(cfg.params, r.q)[0])

    ref = run(base)
    err_fixed = np.abs(run(dataclasses.replace(base, substeps=6)) - ref).max()
    err_adapt = np.abs(run(dataclasses.replace(base, substeps=6, coarse_substeps=1)) - ref).max()
    assert err_adapt <= 1.5 * err_fixed + 1e-9, (err_adapt, err_fixed)
    assert err_adapt < 5e-6


def test_config_validation():
    cfg = default_plant_config()
    with pytest.raises(ValueError, match="coarse_substeps"):
        dataclasses.replace(cfg, coarse_substeps=7)
    with pytest.raises(ValueError, match="coarse_substeps"):
        dataclasses.replace(cfg, coarse_substeps=-1)
    with pytest.raises(ValueError, match="lugre"):
        dataclasses.replace(cfg, friction_law="lugre")  # coarse_substeps 1 by default
    assert default_plant_config(friction_law="lugre").coarse_substeps == 0
    assert default_plant_config(substeps=1).coarse_substeps == 1
    assert isinstance(cfg, PlantConfig)


def test_configure_host_devices():
    env = {}
    n = configure_host_devices(env)
    assert n == min(os.cpu_count() or 1, 8) and env["XLA_FLAGS"] == host_devices_flag(n)
    env = {"XLA_FLAGS": "--xla_foo=1", ENV_DEVICES: "3"}
    assert configure_host_devices(env) == 3
    assert env["XLA_FLAGS"] == "--xla_foo=1 --xla_force_host_platform_device_count=3"
    env = {"XLA_FLAGS": "--xla_force_host_platform_device_count=5"}
    assert configure_host_devices(env) is None  # the user's choice stays
    with pytest.raises(ValueError, match=ENV_DEVICES):
        configure_host_devices({ENV_DEVICES: "two"})
    with pytest.raises(ValueError, match="integer >= 1"):
        host_devices_flag(0)


def test_compile_cache_folder(tmp_path):
    for off in ("off", "0", "No", " false ", "", "none"):
        assert compile_cache_dir({ENV_CACHE: off}) is None
        assert enable_compile_cache({ENV_CACHE: off}) is None
    assert compile_cache_dir({ENV_CACHE: str(tmp_path / "c")}) == tmp_path / "c"
    assert compile_cache_dir({"XDG_CACHE_HOME": str(tmp_path)}) == tmp_path / "hipsim" / "xla"
    # a folder that cannot be created leaves the cache off instead of failing the command
    blocker = tmp_path / "file"
    blocker.write_text("x")
    assert enable_compile_cache({ENV_CACHE: str(blocker / "sub")}) is None


_SPLIT = textwrap.dedent("""
    import os
    os.environ["HIPSIM_HOST_DEVICES"] = "2"
    from ident.core.runtime import configure_host_devices
    configure_host_devices()
    from ident.core.xla_options import backend_started
    assert not backend_started()  # importing ident sets flags, computes nothing
    import jax, numpy as np, ident
    from ctrl.rig.sensors import SensorConfig
    from ctrl.rig.closed_loop import simulate, simulate_batch
    from ctrl.rig.true_rig import default_collector, default_plant_config
    assert len(jax.devices()) == 2, jax.devices()
    prof = ident.iso14242_walking()
    cfg, ctl, sens = default_plant_config(), default_collector(prof), SensorConfig.default()
    keys = jax.random.split(jax.random.PRNGKey(5), 3)  # odd: one padded lane
    split = simulate_batch(cfg, ctl, prof, 0.05, keys, sens)
    lane = jax.vmap(lambda k: simulate(cfg, ctl, prof, 0.05, k, sens))(keys)
    assert split.tau.shape == (3, 50, 3), split.tau.shape
    for a, b in zip(jax.tree.leaves(split), jax.tree.leaves(lane)):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-12)
    print("split ok", float(np.abs(np.asarray(split.tau) - np.asarray(lane.tau)).max()))
""")


@pytest.mark.slow
def test_batch_split_over_two_devices_equals_vmap():
    """In a fresh process showing two CPU devices: the same runs as vmap, lane by lane.

    Tolerance 1e-12: each device runs the same per-lane arithmetic; only the code
    generation for a different batch width may round differently.
    """
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    r = subprocess.run([sys.executable, "-c", _SPLIT], capture_output=True, text=True,
                       env=env, cwd=ROOT, timeout=600)
    assert r.returncode == 0, r.stderr[-3000:]
    assert "split ok" in r.stdout


@pytest.mark.slow
def test_chunked_run_under_vmap_equals_the_unchunked_one():
    """``simulate`` with ``chunk_steps`` joins its chunks on the host, and inside a trace
    (``jax.vmap`` over seeds, as ``benchmarks/bench_sim.py``'s baseline does) in the traced
    program: exactly the samples of the vmapped run in one scan, and those of each seed's
    run alone within 1e-9 (a batched and an unbatched program round differently and the
    closed loop carries that forward: up to 6e-11 relative in the torques after 50
    samples, measured; the encoder readings are equal)."""
    prof = ident.iso14242_walking()
    cfg, ctl, sens = default_plant_config(), default_collector(prof), SensorConfig.default()
    keys = jax.random.split(jax.random.PRNGKey(7), 2)
    lanes = jax.vmap(lambda k: simulate(cfg, ctl, prof, 0.05, k, sens, chunk_steps=20))(keys)
    whole = jax.vmap(lambda k: simulate(cfg, ctl, prof, 0.05, k, sens))(keys)
    assert lanes.tau.shape == (2, 50, 3)  # 3 chunks of 20, the last one cut
    for a, b in zip(jax.tree.leaves(lanes), jax.tree.leaves(whole), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    one = simulate(cfg, ctl, prof, 0.05, keys[1], sens, chunk_steps=20)
    for a, b in zip(jax.tree.leaves(one), jax.tree.leaves(lanes), strict=True):
        np.testing.assert_allclose(np.asarray(b)[1], np.asarray(a), rtol=1e-9, atol=1e-9)
    np.testing.assert_array_equal(np.asarray(lanes.meas.theta)[1], np.asarray(one.meas.theta))
