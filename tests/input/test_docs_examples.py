"""The worked converter example of docs/log-format.md runs as written and gives a valid log."""

from __future__ import annotations

import math
import os
import re
from pathlib import Path

import numpy as np
from inputlogs import make_log

from ident.logs.runlog import read_log

DOC = Path(__file__).resolve().parents[2] / "docs" / "log-format.md"


def test_worked_example_converts_a_logger_csv(tmp_path, monkeypatch):
    text = DOC.read_text()
    code = re.search(r"## Worked example.*?```python\n(.*?)```", text, re.S).group(1)
    log = make_log(source="rig", torque_timing="instant", load_timing="instant")
    deg, theta_top = math.pi / 180, 2 * math.pi * 1.0 / 0.01
    cols = {"time_ms": 1e3 * log.t}
    for i in range(3):
        cols[f"enc{i + 1}_deg"] = (theta_top - log.theta[:, i]) / deg
        cols[f"trq{i + 1}_Nmm"] = -log.tau[:, i] * 1e3
    cols["load_kN"] = log.load / 1e3
    for j in range(2):
        for k, a in enumerate(("fe", "aa", "ier")):
            cols[f"p{j + 1}_{a}_deg"] = log.attitude[:, j, k] / deg
    for k, a in enumerate(("fe", "aa", "ier")):
        cols[f"cmd_{a}_deg"] = log.ref_q[:, k] / deg
    cols["cmd_load_N"] = log.ref_load
    rows = np.column_stack(list(cols.values()))
    (tmp_path / "walk.csv").write_text(",".join(cols) + "\n" + "\n".join(
        ",".join(repr(float(v)) for v in r) for r in rows) + "\n")
    monkeypatch.chdir(tmp_path)
    exec(compile(code, str(DOC), "exec"), {})
    got = read_log(os.path.join("runs", "walk.parquet"))
    assert got.meta["torque_timing"] == "instant" and got.meta["source"] == "rig"
    # degrees and N mm there and back: a few ulps of the values (1e-9 is far below any slip)
    np.testing.assert_allclose(got.theta, log.theta, rtol=0, atol=1e-9)
    np.testing.assert_allclose(got.tau, log.tau, rtol=0, atol=1e-12)
