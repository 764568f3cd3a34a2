"""``[compare] draws``: the row's band of variant (b) over parameter draws.

The draws themselves are ``ctrl.compare``'s (tests/control/test_compare.py); here the
columns the row gets from them, without a simulation.
"""

import math

import numpy as np

from experiments.sweep.tasks import _GROUPS, DRAW_QUANTILES, draw_columns


def test_draw_band_columns():
    rms = np.array([4.0, 1.0, 3.0, 2.0, 100.0])
    failed = np.array([False, False, False, False, True])  # a non-finite run: left out
    row = draw_columns(rms, failed, 8.0, 5)
    assert row["draw_n"] == 5 and row["draw_failed"] == 1 and row["draw_note"] == ""
    for q in DRAW_QUANTILES:
        tag = f"p{q:g}".replace(".", "_")
        assert row[f"draw_rms_m2_deg_{tag}"] == np.percentile([1.0, 2.0, 3.0, 4.0], q)
        assert row[f"draw_rms_ratio_{tag}"] == row[f"draw_rms_m2_deg_{tag}"] / 8.0
    assert set(row) == {"draw_n", "draw_failed", "draw_note", "draw_rms_m2_deg_p2_5",
                        "draw_rms_m2_deg_p50", "draw_rms_m2_deg_p97_5", "draw_rms_ratio_p2_5",
                        "draw_rms_ratio_p50", "draw_rms_ratio_p97_5"}
    assert any(k.startswith(_GROUPS["tracking"]) for k in row)  # kept with "tracking"


def test_no_draws_give_nan_and_say_why():
    row = draw_columns(None, None, 8.0, 20, "no draws: the fit cannot be exported (x)")
    assert row["draw_failed"] == 20 and row["draw_note"].startswith("no draws")
    assert math.isnan(row["draw_rms_ratio_p97_5"]) and math.isnan(row["draw_rms_m2_deg_p50"])
    every = draw_columns(np.array([1.0, 2.0]), np.array([True, True]), 8.0, 2)
    assert every["draw_failed"] == 2 and math.isnan(every["draw_rms_m2_deg_p2_5"])
