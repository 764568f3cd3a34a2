"""``[generate] vmap``: the seeds of a task simulated in one vmapped closed-loop run.

XLA compiles the batched closed loop to other (vectorised) code than the one-run program, so
its numbers differ from ``generate_log``'s by rounding: about 1e-13 N m in the measured
torque over one cycle, where this test holds them to 1e-9 N m (the closed loop with
quantised encoders amplifies such differences over longer runs: docs/sweep.md). Everything
that is not a simulated number (samples, sidecar, seeds, row layout) is the same. A point of
a batch that fails is retried alone, through ``generate_log``: its row is then the per-point
path's, bit for bit. One logged cycle without warm-up keeps the two compiles small.
"""

import numpy as np

from experiments.sweep import tasks
from experiments.sweep.runner import run_sweep
from experiments.sweep.spec import parse_spec

SPEC = """
name = "vm"
stages = ["generate"]
[grid]
cycles = [1]
seed = { range = [0, 3] }
[generate]
warmup_cycles = 0
"""
QUIET = {"say": lambda s: None, "report": False}


def test_vmapped_seeds_agree_with_the_per_point_path(tmp_path, monkeypatch):
    per = run_sweep(parse_spec(SPEC), tmp_path / "per", **QUIET).table
    vspec = parse_spec(SPEC + "vmap = true\n[run]\nbatch = 2\n")  # tasks [0, 1], [2]

    real = tasks._log_columns
    failed = []

    def flaky(log):  # the batched log of seed 1 fails once: the retry runs it alone
        if log.meta["seed"] == 1 and not failed:
            failed.append(1)
            raise RuntimeError("injected")
        return real(log)

    monkeypatch.setattr(tasks, "_log_columns", flaky)
    vm = run_sweep(vspec, tmp_path / "vm", **QUIET).table
    assert failed and vm.column("status").to_pylist() == ["ok"] * 3
    assert vm.column("attempts").to_pylist() == [1, 2, 1]
    assert vm.column("task").to_pylist() == [0, 0, 1]
    assert vm.column("n_samples").to_pylist() == per.column("n_samples").to_pylist()
    a = np.array(per.column("log_tau_rms_max").to_pylist())
    b = np.array(vm.column("log_tau_rms_max").to_pylist())
    assert b[1] == a[1]  # the retried point: generate_log's numbers exactly
    np.testing.assert_allclose(b, a, rtol=1e-10, atol=0)

    # the logs themselves: the lone seed 2 (two lanes of itself) against generate_log
    from ctrl.rig.generate import generate_log

    settings = vspec.settings()
    axes = {**tasks_axes(vspec), "seed": 2}
    (log,) = tasks._rig_logs(settings, axes, [2])
    profile, plant, sensors = tasks._rig_setup(settings, axes)
    ref = generate_log(plant, sensors, profile, 1, 2, skip_cycles=0)
    differ = {k for k in ref.meta if log.meta.get(k) != ref.meta[k]}
    assert set(log.meta) == set(ref.meta) and differ <= {"table_sha256"}  # of the numbers
    for name in ("t", "theta", "ref_q", "ref_load"):
        assert np.array_equal(getattr(log, name), getattr(ref, name)), name
    for name, tol in (("tau", 1e-9), ("load", 1e-6), ("attitude", 1e-12)):
        np.testing.assert_allclose(getattr(log, name), getattr(ref, name), rtol=0, atol=tol,
                                   err_msg=name)


def tasks_axes(spec):
    from experiments.sweep.spec import expand

    return dict(expand(spec)[0].axes)
