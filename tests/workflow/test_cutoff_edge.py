"""The cutoff cross-validation on the edge of its candidates: said, and widened on request.

issue 15: the selection landed on 30 Hz, the lowest candidate, without a word. A choice at
either end of the candidates tried is flagged (``CutoffChoice.edge`` / ``note()``, which the
identify report prints), and ``widen=n`` extends the range on that side.
"""

from types import SimpleNamespace

import numpy as np
import pytest

import ident
from ident.logs.runlog import read_log
from ident.workflow.cutoff import CutoffChoice, select_cutoff
from ident.workflow.prepare import PrepConfig

SHIPPED = "datasets/synthetic/iso14242-walking-seed0/log.csv"


def _choice(best, cands, widened=(), requested=None):
    k = len(cands)
    return CutoffChoice(cutoff_hz=best, candidates=np.asarray(cands, dtype=float),
                        cv_rms=np.ones((k, 3)), cv_nrms=np.ones(k), n_samples=np.ones(k),
                        folds="two folds", widened=widened,
                        requested=tuple(cands) if requested is None else requested)


def test_edge_and_note_of_a_choice():
    assert _choice(30.0, [30.0, 50.0, 100.0]).edge == "lowest"
    assert _choice(300.0, [30.0, 50.0, 300.0]).edge == "highest"
    inside = _choice(50.0, [30.0, 50.0, 300.0])
    assert inside.edge is None and inside.note() is None  # nothing to say
    low = _choice(30.0, [30.0, 50.0, 100.0])
    assert "30 Hz is the lowest candidate" in low.note()
    w = _choice(50.0, [33.3, 50.0, 75.0], widened=(33.3,), requested=(50.0, 75.0))
    assert w.edge is None and "widened to 33.3 Hz" in w.note()
    assert "inside the widened range" in w.note()
    assert w.to_json_dict()["widened_hz"] == [33.3] and w.to_json_dict()["edge"] is None


def test_widening_follows_the_error_down_to_the_optimum(monkeypatch):
    """The widening loop on a scorer whose error has its minimum at 100 Hz (no data needed:
    the loop, the factor and the stopping rules are what is tested)."""
    import ident.workflow.cutoff as C

    calls = []

    def fake_score(log, nominal, config, spec, fold_s, cands, progress):
        calls.append(tuple(cands))
        nrms = (np.log(cands / 100.0)) ** 2 + 0.01
        return np.ones((len(cands), 3)), nrms, np.full(len(cands), 1000)

    monkeypatch.setattr(C, "_score", fake_score)
    log = SimpleNamespace(sample_rate=1000.0, n_samples=4000, meta={"profile": {"period_s": 1}})
    c = C.select_cutoff(log, None, PrepConfig(cutoff_candidates=(250.0, 300.0)), widen=4)
    # 250 -> 166.7 -> 111.1 -> 74.1: 111 Hz wins inside the widened range after three steps
    assert c.widened == pytest.approx((250 / 1.5, 250 / 1.5**2, 250 / 1.5**3))
    assert c.cutoff_hz == pytest.approx(250 / 1.5**2) and c.edge is None
    assert len(calls) == 4 and "inside the widened range" in c.note()
    # widen=0 (the default): the edge is flagged, not moved
    c0 = C.select_cutoff(log, None, PrepConfig(cutoff_candidates=(250.0, 300.0)))
    assert c0.cutoff_hz == 250.0 and c0.edge == "lowest" and c0.widened == ()
    # the upper side stops below 0.45 fs: from 420 Hz the next step, 630 Hz, is past 450 Hz
    monkeypatch.setattr(C, "_score", lambda *a: (  # error falling with the cutoff
        np.ones((len(a[5]), 3)), 1.0 / a[5], np.full(len(a[5]), 1000)))
    c1 = C.select_cutoff(log, None, PrepConfig(cutoff_candidates=(100.0, 200.0, 420.0)),
                         widen=3)
    assert c1.cutoff_hz == 420.0 and c1.widened == () and c1.edge == "highest"
    assert "420 Hz is the highest candidate" in c1.note()


@pytest.mark.slow
def test_select_cutoff_flags_the_lowest_candidate_on_the_shipped_log():
    shipped = read_log(SHIPPED)
    # the shipped closed-loop log's optimum is near 150 Hz (test_torque_gain_cutoff): from
    # 250 and 300 Hz the lower one wins, on the edge of the range, and the choice says so
    c = select_cutoff(shipped, ident.default_params(),
                      PrepConfig(cutoff_candidates=(250.0, 300.0)))
    assert c.cutoff_hz == 250.0 and c.edge == "lowest" and c.widened == ()
    assert c.cv_nrms[0] < c.cv_nrms[1]
    assert "250 Hz is the lowest candidate" in c.note()
