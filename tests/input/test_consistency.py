"""The torque-timing check of identification (issue 15): a log of instantaneous torques
stated as period means gets a warning naming the other timing; stated right, none.

Analytic log: the exact ISO motion, the model's own torque sampled at t_k, the rig's 5 mN m
torque noise. Measured on 4-cycle logs (TIMING_WORSE_BY): the wrong timing raises the
residual sum of squares by 2.0-2.5 %, the right one lowers it by as much, so the 1 % limit
separates them with a margin of twice itself.
"""

from __future__ import annotations

import numpy as np
import pytest

import ident
from ident.logs.runlog import RunLog, make_meta
from ident.model.dynamics import torque
from ident.workflow.identify_run import TIMING_WORSE_BY, identify_log
from ident.workflow.prepare import PrepConfig
from ident.workflow.signal import profile_screw_angles

N = 3000  # 3 cycles: 2 fitted, 1 held out


def _log(label: str) -> RunLog:
    p = ident.default_params()
    prof = ident.iso14242_walking()
    t = np.arange(N) / 1000.0
    q, qd, qdd, load = (np.asarray(v) for v in prof(t))
    rng = np.random.default_rng(0)
    tau = np.asarray(torque(p, q, qd, qdd, load)) + 0.005 * rng.standard_normal((N, 3))
    att = np.stack([q, q], 1) + 1e-3 * rng.standard_normal((N, 2, 3))
    return RunLog(t=t, theta=profile_screw_angles(p, prof, t)[0], tau=tau, load=load,
                  attitude=att, ref_q=q, ref_load=load,
                  meta=make_meta("iso14242-walking", 1.0, source="rig", torque_timing=label,
                                 load_timing="instant"))


@pytest.mark.slow  # two identifications (one compile) of a 3-cycle log
def test_a_wrongly_stated_torque_timing_is_flagged():
    prep = PrepConfig(cutoff_hz=50.0, holdout_cycles=1, torque_gains=False)
    wrong = identify_log(_log("period"), prep=prep)
    right = identify_log(_log("instant"), prep=prep)
    w, r = wrong.checks["timing"], right.checks["timing"]
    print(f"RSS(stated)/RSS(other) - 1: wrong {w['worse_by']:+.4f}, right {r['worse_by']:+.4f}")
    assert w["worse_by"] > TIMING_WORSE_BY and "'instant'" in w["warning"]
    assert r["worse_by"] < 0 and r["warning"] == ""
    assert any(n.startswith("WARNING: the sidecar's torque_timing") for n in wrong.notes)
    assert wrong.config["torque_timing"] == "period" and right.checks["attitude"]["ok"]
