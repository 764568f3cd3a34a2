"""experiments.cli.reversal_report on a small fake ReversalRun (no simulation, seconds).

The fake has the fields of ``ctrl.sysid.reversal.ReversalRun`` with synthetic arrays: three
screws reversing at different times in 0.6 s of "held-out" data, a smooth inverse model that
misses the reversals and an output-error model that misses them less; one parameter held by
the Fisher test (NaN std).
"""

import json
import math
from types import SimpleNamespace
from typing import NamedTuple

import numpy as np
import pytest

import ident
from ctrl.sysid.reversal import SimValidation
from experiments.cli.reversal_report import (
    SCHEMA,
    plot_friction_curve,
    plot_reversals,
    reversal_json,
    reversal_markdown,
)
from ident.fit.codes import IdentCode

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
NAMES = ("screw_coulomb[0]", "screw_coulomb[1]", "screw_coulomb[2]", "screw_stribeck[0]",
         "screw_stribeck[1]", "screw_stribeck[2]", "screw_stribeck_velocity", "screw_width")
HELD = ("screw_width",)


FakeSim = SimValidation  # the real validation record: only the ReversalRun is faked


class FakeOE(NamedTuple):
    names: tuple
    values: np.ndarray
    std: np.ndarray
    rel_std_cr: np.ndarray
    held: tuple
    code: IdentCode
    message: str
    iterations: int
    rms: np.ndarray
    n_windows: int
    elapsed_s: float
    params: object
    plant: object
    jacobian: str = "central"


class FakeRun(NamedTuple):
    structure: str
    inverse: object
    oe: object
    params: object
    plant: object
    torque_gain: np.ndarray
    replay_std: np.ndarray
    validation: dict
    info: object
    timings: dict
    notes: tuple


def _sim(name, t, speed, measured, width):
    sim = 0.3 * np.tanh(speed / width) + 1e-3 * speed
    e = measured - sim
    return FakeSim(name=name, t=t, measured=measured, simulated=sim, screw_speed=speed,
                   nrms_total=float(np.sqrt(np.sum(e**2) / np.sum(measured**2))),
                   nrms=np.sqrt(np.sum(e**2, 0) / np.sum(measured**2, 0)),
                   nrms_reversal=np.array([0.2, 0.25, math.nan]),
                   reversal_max_pct=np.array([30.0, 25.0, math.nan]), n_samples=t.size)


@pytest.fixture(scope="module")
def rr():
    t = np.arange(600) / 1000.0
    phase = np.array([0.1, 0.2, 0.35])
    speed = 30.0 * np.sin(2 * np.pi * 1.3 * (t[:, None] - phase[None, :]))
    rng = np.random.default_rng(0)
    measured = 0.3 * np.tanh(speed / 0.25) + 1e-3 * speed + 5e-3 * rng.standard_normal(
        speed.shape)
    values = np.array([0.33, 0.34, 0.31, 0.06, 0.055, 0.065, 5.2, 0.5])
    std = np.array([2e-3, 2e-3, 2e-3, 4e-3, 4e-3, 4e-3, 0.3, math.nan])
    rel = np.array([0.01, 0.01, 0.01, 0.07, 0.07, 0.07, 0.05, 3.2])
    base = ident.default_params()
    inv_params = base.replace(screw_coulomb=[0.32, 0.33, 0.30], screw_viscous=[1e-3] * 3,
                              screw_width=1.0)
    params = inv_params.replace(screw_coulomb=values[:3], screw_stribeck=values[3:6],
                                screw_stribeck_velocity=values[6], screw_width=values[7])
    plant = SimpleNamespace(friction_law="smooth", sign_width=0.25,
                            lugre_sigma0=np.full(3, 100.0), lugre_sigma1=np.ones(3))
    oe = FakeOE(names=NAMES, values=values, std=std, rel_std_cr=rel, held=HELD,
                code=IdentCode.SUCCESS,
                message="converged (7 Jacobian evaluations); not identifiable from this log "
                        "(relative Cramer-Rao std > 0.25), held at the start value: "
                        "screw_width",
                iterations=7, rms=np.array([6e-3, 7e-3, 6.5e-3]), n_windows=12, elapsed_s=3.5,
                params=params, plant=plant, jacobian="central")
    inverse = SimpleNamespace(methods=("ls",), fits={"ls": SimpleNamespace(params=inv_params)},
                              config={"min_screw_speed_rad_s": 10.0, "holdout_cycles": 2,
                                      "log_cycles": 6})
    validation = {"inverse model": _sim("inverse model", t, speed, measured, 1.0),
                  "stribeck": _sim("stribeck", t, speed, measured, 0.3)}
    return FakeRun(structure="stribeck", inverse=inverse, oe=oe, params=params, plant=plant,
                   torque_gain=np.array([1.01, 0.99, 1.002]),
                   replay_std=np.array([6e-3, 6e-3, 7e-3]), validation=validation, info=None,
                   timings={"replay": 0.1, "output_error": 3.5, "broken": math.nan},
                   notes=("a note",))


def test_markdown_table_names_and_held(rr):
    md = reversal_markdown(rr)
    assert md.startswith("## Friction at the reversals (output error)\n")
    assert "| parameter | estimate | std | 95 % interval |" in md
    for n in NAMES:
        assert f"`{n}`" in md
    assert "screw 1 Coulomb level [N m]" in md
    held_rows = [line for line in md.splitlines() if line.startswith("|")
                 and "`screw_width`" in line]
    assert len(held_rows) == 1 and "held: not identifiable from this log" in held_rows[0]
    assert md.count("held: not identifiable from this log") == 1
    assert "12 windows" in md and "19-27 %" in md
    assert "Jacobians: central differences of the compiled residual (step 0.001" in md
    assert "| inverse model |" in md and "| stribeck |" in md
    header = next(line for line in md.splitlines() if line.startswith("| parameter"))
    assert "truth" not in header and "inside" not in header  # no truth given
    assert "nan" not in md.lower()


def test_markdown_truth_column(rr):
    from ctrl.rig.true_rig import default_plant_config

    plant = default_plant_config()
    md = reversal_markdown(rr, true_params=plant.params, true_plant=plant)
    assert "| truth | inside 95 % |" in md
    rows = {n: line for line in md.splitlines() for n in NAMES
            if line.startswith("|") and f"`{n}`" in line}
    # true width 0.25 (the plant's sign_width), held: truth shown, no verdict
    assert "| 0.25 | - |" in rows["screw_width"]
    assert rows["screw_stribeck_velocity"].rstrip().endswith("| yes |")  # 5 in 5.2 +- 0.59
    assert "nan" not in md.lower()


def test_json_round_trip_without_nan(rr):
    d = reversal_json(rr)
    text = json.dumps(d, allow_nan=False)
    back = json.loads(text)
    assert back["schema"] == SCHEMA and back["structure"] == "stribeck"
    assert back["names"] == list(NAMES) and back["held"] == list(HELD)
    assert back["code"] == 0 and back["code_name"] == "SUCCESS"
    np.testing.assert_array_equal(back["values"], rr.oe.values)
    k = NAMES.index("screw_width")
    assert back["std"][k] is None
    np.testing.assert_array_equal(np.delete(back["std"], k).astype(float),
                                  np.delete(rr.oe.std, k))
    np.testing.assert_array_equal(back["rel_std_cr"], rr.oe.rel_std_cr)
    assert back["n_windows"] == 12 and back["iterations"] == 7
    assert back["jacobian"] == "central"
    np.testing.assert_array_equal(back["torque_gain"], rr.torque_gain)
    v = back["validation"]["inverse model"]
    assert v["nrms_reversal"][2] is None and v["reversal_max_pct"][:2] == [30.0, 25.0]
    assert set(v) == {"n_samples", "nrms_total", "nrms", "nrms_reversal", "reversal_max_pct"}
    assert back["timings"]["broken"] is None and back["notes"] == ["a note"]
    assert "nan" not in text.lower()


def test_held_std_is_none_or_held_never_nan(rr):
    md = reversal_markdown(rr)
    d = reversal_json(rr)
    k = NAMES.index("screw_width")
    assert d["std"][k] is None
    assert "nan" not in json.dumps(d, allow_nan=False).lower()
    row = next(line for line in md.splitlines() if line.startswith("|")
               and "`screw_width`" in line)
    assert "held" in row and "nan" not in row.lower()


@pytest.mark.parametrize("which", ["reversals", "friction"])
def test_plots_write_png_atomically(rr, tmp_path, which):
    from ctrl.rig.true_rig import default_plant_config

    path = tmp_path / f"{which}.png"
    if which == "reversals":
        plot_reversals(rr, path)
    else:
        plant = default_plant_config()
        plot_friction_curve(rr, path, true_params=plant.params, true_plant=plant)
    data = path.read_bytes()
    assert len(data) > 1000 and data.startswith(PNG_MAGIC)
    assert [p.name for p in tmp_path.iterdir()] == [path.name]  # no temporary file left
    # a second write replaces the file, again leaving nothing else behind
    (plot_reversals if which == "reversals" else plot_friction_curve)(rr, path)
    assert path.read_bytes().startswith(PNG_MAGIC)
    assert [p.name for p in tmp_path.iterdir()] == [path.name]


def test_smooth_run_without_output_error(rr, tmp_path):
    """Structure "smooth": no OEFit, only the inverse model validated; and no validation."""
    smooth = rr._replace(structure="smooth", oe=None,
                         validation={"inverse model": rr.validation["inverse model"]})
    md = reversal_markdown(smooth)
    assert "No output-error stage" in md and "| inverse model |" in md
    d = json.loads(json.dumps(reversal_json(smooth), allow_nan=False))
    assert d["names"] == [] and d["code"] is None and list(d["validation"]) == ["inverse model"]
    plot_reversals(smooth, tmp_path / "r.png")
    plot_friction_curve(smooth, tmp_path / "f.png")
    empty = smooth._replace(validation={})
    assert "no validation by simulation" in reversal_markdown(empty)
    plot_reversals(empty, tmp_path / "e.png")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["e.png", "f.png", "r.png"]
    assert all(p.read_bytes().startswith(PNG_MAGIC) for p in tmp_path.iterdir())
