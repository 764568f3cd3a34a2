"""The summary: per-configuration statistics from known rows, tables and plots written."""

import math

import numpy as np
import pyarrow as pa
import pytest

from experiments.sweep.report import configuration_stats, write_report
from experiments.sweep.spec import parse_spec

SPEC = parse_spec("""
name = "rep"
stages = ["generate", "identify"]
[grid]
seed = { range = [0, 4] }
torque_noise = [0.01, 0.02]
[generate]
source = "exact"
""")


def _table():
    rows = []
    for i, (sigma, seed) in enumerate((s, k) for s in (0.01, 0.02) for k in range(4)):
        err = [1.0, 3.0, -1.0, 5.0][seed] * sigma * 100  # mean 2 sigma*100, known std
        rows.append({"point": i, "status": "ok" if (sigma, seed) != (0.02, 3) else "error",
                     "error": "" if (sigma, seed) != (0.02, 3) else "boom",
                     "seed": seed, "torque_noise": sigma, "method": "ls",
                     "err_pct__a": err, "in95__a": seed != 3,
                     "est__a": 10.0 + seed * sigma, "crb__a": sigma, "time_point_s": 0.1})
    return pa.Table.from_pylist(rows)


def test_statistics_per_configuration():
    st = configuration_stats(_table(), ["torque_noise"])
    assert [r["torque_noise"] for r in st] == [0.01, 0.02]
    a, b = st
    assert (a["n_ok"], a["n_error"], b["n_ok"], b["n_error"]) == (4, 0, 3, 1)
    # seed errors 1, 3, -1, 5 (x sigma x 100): mean 2, sample std sqrt(20/3)
    assert a["bias_pct:a"] == pytest.approx(2.0, rel=1e-12)
    assert a["spread_pct:a"] == pytest.approx(math.sqrt(20 / 3), rel=1e-12)
    assert a["coverage:a"] == 0.75
    # sigma 0.02 without the failed seed 3: errors (1, 3, -1) x 2, mean 2
    assert b["bias_pct:a"] == pytest.approx(2.0, rel=1e-12)
    assert b["coverage:a"] == 1.0  # the failed seed 3 is left out
    # est = 10 + seed sigma: std over seeds 0..3 is sigma std(0..3) = sigma sqrt(5/3)
    assert a["spread_over_crb:a"] == pytest.approx(np.std(np.arange(4), ddof=1), rel=1e-9)


def test_summary_and_plots_are_written(tmp_path):
    path = write_report(SPEC, _table(), tmp_path, wall_s=1.0, run_s=0.5, executor="local")
    text = path.read_text()
    assert "8 points, 7 ok, 1 with errors" in text
    assert "| 0.01 | +2.000 |" in text  # bias table row
    assert "point 7: boom" in text
    png = tmp_path / "plots" / "vs_torque_noise.png"
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_the_draw_band_is_averaged_and_tabulated(tmp_path):
    rows = [{"point": i, "status": "ok", "error": "", "seed": i, "torque_noise": 0.01,
             "rms_m2_deg": 0.002, "rms_ratio": 0.01 * (i + 1),
             "draw_rms_ratio_p2_5": 0.008 + 0.002 * i, "draw_rms_ratio_p97_5": 0.02 + 0.01 * i}
            for i in range(2)]
    (st,) = configuration_stats(pa.Table.from_pylist(rows), ["torque_noise"])
    assert st["rms_ratio"] == pytest.approx(0.015)
    assert st["draw_rms_ratio_p2_5"] == pytest.approx(0.009)
    assert st["draw_rms_ratio_p97_5"] == pytest.approx(0.025)
    spec = parse_spec('name = "d"\n[grid]\nseed = [0, 1]\n[compare]\ndraws = 4\n')
    text = write_report(spec, pa.Table.from_pylist(rows), tmp_path, wall_s=1.0, run_s=0.5,
                        executor="local").read_text()
    assert "ratio 2.5-97.5 %" in text and "| 0.015 | 0.009-0.025 | 2 |" in text
