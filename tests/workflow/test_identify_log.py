"""The library path from a log to a fit: identify_log, PrepConfig and the solver objects."""

import dataclasses

import jax
import numpy as np
import pytest

import ident
from ident.fit.solvers import (
    METHODS,
    SOLVERS,
    Adam,
    LeastSquares,
    LevenbergMarquardt,
    Solver,
    WeightedLeastSquares,
    solver_from_name,
)
from ident.workflow import PrepConfig

SHIPPED = "datasets/synthetic/iso14242-walking-seed0/log.csv"


@pytest.mark.slow
def test_library_defaults_give_the_cli_defaults_estimates(tmp_path):
    """``ident.identify_log(log)`` and ``hipsim identify log --model smooth`` (the inverse
    model alone; the CLI's default ``auto`` adds output error at the reversals, which is
    ``ctrl.identify_reversals``): the same fit.

    Both run the same float64 operations on the same inputs in one process (the CLI's extra
    simulated validation run only adds a validation set), so the estimates agree bit for bit;
    the export writes shortest round-trip floats, so reading params.json back loses nothing."""
    from experiments.cli import main

    run = ident.identify_log(SHIPPED)
    assert run.methods == ("wls",) and run.cutoff is not None and run.gains is not None
    fit = run.fits["wls"]
    assert fit.code == ident.IdentCode.SUCCESS, fit.message  # the defaults give a physical fit
    out = tmp_path / "run"
    assert main(["identify", SHIPPED, "--model", "smooth", "--out", str(out),
                 "--no-progress"]) == 0
    params, rec = ident.load_fit(out / "params.json")
    assert rec.method == "wls" and rec.names == fit.names
    np.testing.assert_array_equal([r["value"] for r in rec.identified], fit.theta)
    np.testing.assert_array_equal(rec.covariance, fit.cov)
    for a, b in zip(jax.tree_util.tree_leaves(params), jax.tree_util.tree_leaves(fit.params),
                    strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.parametrize("kw, match", [
    ({"derivatives": "spline"}, "PrepConfig.derivatives"),
    ({"cutoff_hz": "fast"}, "PrepConfig.cutoff_hz"),
    ({"cutoff_hz": -1.0}, "PrepConfig.cutoff_hz"),
    ({"cutoff_hz": True}, "PrepConfig.cutoff_hz"),
    ({"cutoff_hz": float("inf")}, "PrepConfig.cutoff_hz"),
    ({"cutoff_candidates": ()}, "PrepConfig.cutoff_candidates"),
    ({"cutoff_candidates": (50.0, -1.0)}, "PrepConfig.cutoff_candidates"),
    ({"cutoff_candidates": ("x",)}, "PrepConfig.cutoff_candidates"),
    ({"min_screw_speed": -1.0}, "PrepConfig.min_screw_speed"),
    ({"min_screw_speed": float("nan")}, "PrepConfig.min_screw_speed"),
    ({"reversal_guard_s": -0.001}, "PrepConfig.reversal_guard_s"),
    ({"reversal_guard_s": float("inf")}, "PrepConfig.reversal_guard_s"),
    ({"torque_gains": "yes"}, "PrepConfig.torque_gains"),
    ({"torque_calibration_std": -0.1}, "PrepConfig.torque_calibration_std"),
    ({"torque_calibration_std": float("nan")}, "PrepConfig.torque_calibration_std"),
    ({"holdout_cycles": -1}, "PrepConfig.holdout_cycles"),
    ({"holdout_cycles": 1.5}, "PrepConfig.holdout_cycles"),
    ({"reversal_speed": -5.0}, "PrepConfig.reversal_speed"),
])
def test_prep_config_names_bad_values(kw, match):
    with pytest.raises(ValueError, match=match):
        PrepConfig(**kw)


def test_prep_config_defaults_and_guard():
    p = PrepConfig()
    assert (p.derivatives, p.cutoff_hz, p.min_screw_speed, p.torque_gains,
            p.holdout_cycles) == ("butter", "auto", 10.0, True, 2)
    assert PrepConfig(reversal_guard_s=0.015).guard_samples(1000.0) == 15
    assert PrepConfig(cutoff_candidates=[50, 100]).cutoff_candidates == (50.0, 100.0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.min_screw_speed = 0.0


def test_identify_log_rejects_bad_options_before_reading(tmp_path):
    missing = tmp_path / "missing.csv"
    with pytest.raises(TypeError, match="PrepConfig"):
        ident.identify_log(missing, prep={"min_screw_speed": 0})
    with pytest.raises(ValueError, match="model"):
        ident.identify_log(missing, model="quadratic")
    with pytest.raises(ValueError, match="duplicate"):
        ident.identify_log(missing, solvers=("wls", WeightedLeastSquares()))
    with pytest.raises(TypeError, match="solver"):
        ident.identify_log(missing, solvers=(3,))


def test_solver_name_table_round_trips():
    assert METHODS == ("ls", "wls", "lm", "adam")
    for name, solver in SOLVERS.items():
        assert solver.method == name
        assert solver_from_name(name) == solver
        assert type(solver)(**solver.to_dict()) == solver  # settings are plain values
    assert [type(SOLVERS[m]) for m in METHODS] == [LeastSquares, WeightedLeastSquares,
                                                   LevenbergMarquardt, Adam]
    with pytest.raises(ValueError, match=r"method: expected one of .*'svd'"):
        solver_from_name("svd")


def test_wrong_solver_type_is_a_clear_error():
    data = ident.IdentData(*(np.zeros((10, 3)),) * 3, np.zeros(10), np.zeros((10, 3)))
    with pytest.raises(TypeError, match=r"solver_from_name\('ls'\)"):
        ident.identify(data, "ls")
    with pytest.raises(TypeError, match="got dict"):
        ident.identify(data, {"method": "ls"})
    with pytest.raises(TypeError, match="base class"):
        Solver()
    with pytest.raises(ValueError, match="LevenbergMarquardt.max_steps"):
        LevenbergMarquardt(max_steps=0)
    with pytest.raises(ValueError, match="Adam.learning_rate"):
        Adam(learning_rate=float("nan"))
    with pytest.raises(TypeError):
        LeastSquares(1e-8)  # keyword-only settings


def test_extra_validation_takes_a_run_or_a_function_that_returns_one():
    """A validation run may still be in the making (``hipsim identify`` simulates it in a
    worker thread): a function of no arguments stands for it and is called when the run is
    needed; the validation is that of the run itself. Anything else is refused by name."""
    from ident.logs.runlog import read_log

    log = read_log(SHIPPED)
    short = log  # the fitting log itself as the extra run: only how it is passed differs
    calls = []

    def later():
        calls.append(1)
        return short

    a = ident.identify_log(log, extra_validation=[("again", short)])
    b = ident.identify_log(log, extra_validation=[("again", later)])
    assert calls == [1]
    va, vb = a.validation["wls"][-1], b.validation["wls"][-1]
    assert va.name == vb.name == "again"
    np.testing.assert_array_equal(va.nrms, vb.nrms)
    with pytest.raises(ValueError, match=r"extra_validation\[0\] \(again\): the function "
                                         r"returned str, expected a RunLog"):
        ident.identify_log(log, extra_validation=[("again", lambda: "log.csv")])
    with pytest.raises(ValueError, match=r"extra_validation\[0\]: expected a \(name, RunLog\)"):
        ident.identify_log(log, extra_validation=[("again", 3)])
