"""The rig Monte Carlo's statistics (experiments.studies.rig_identification.summarise)."""

import numpy as np
import pytest

from experiments.studies.rig_identification import summarise


def test_summarise_statistics():
    truth = 2.0
    est = [2.02, 1.98, 2.04]  # errors +1, -1, +2 %
    k = [1.01, 0.99, 1.0]  # common factors: corrected errors 0, 0, +2 %
    res = [{"rows": [{"name": "x", "unit": "kg", "truth": truth, "estimate": e,
                      "corrected": e / f, "std_stated": 0.03, "std_noise": 0.01,
                      "inside_stated": True, "inside_noise": i}]}
           for e, f, i in zip(est, k, (True, False, False), strict=True)]
    (r,) = summarise(res)
    err = np.array([1.0, -1.0, 2.0])
    cor = 100 * (np.array(est) / np.array(k) - truth) / truth
    assert r["bias_pct"] == pytest.approx(err.mean())
    assert r["spread_pct"] == pytest.approx(err.std(ddof=1))
    assert r["spread_corrected_pct"] == pytest.approx(cor.std(ddof=1))
    assert r["std_noise_pct"] == pytest.approx(0.5)
    assert r["efficiency"] == pytest.approx(cor.std(ddof=1) / 0.5)
    assert r["coverage_stated"] == 1.0 and r["coverage_noise_only"] == pytest.approx(1 / 3)
