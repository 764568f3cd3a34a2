"""Small valid logs for the bad-input tests (helper module, not a test file).

``make_log`` builds a log whose screw angles are the inverse kinematics of its attitude, so
the consistency checks pass, with smooth motion and seeded noise in the rig's ranges; 300
samples keep every file operation in the millisecond range.
"""

from __future__ import annotations

import numpy as np

from ident.logs.runlog import RunLog, make_meta

FS = 1000.0


def make_log(n: int = 300, *, seed: int = 0, source: str = "rig", period: float | None = 0.3,
             torque_timing: str | None = "period", load_timing: str | None = "instant",
             **meta_kw) -> RunLog:
    """A plausible, self-consistent log of ``n`` samples at 1 kHz (default 0.3 s)."""
    from ident.model.params import default_params
    from ident.model.transmission import screw_state

    rng = np.random.default_rng(seed)
    t = np.arange(n) / FS
    w = 2 * np.pi * t / (period or 0.3)
    q = np.stack([0.3 * np.sin(w), 0.1 * np.sin(w + 1.0), 0.08 * np.sin(w + 2.0)], axis=1)
    theta = np.asarray(screw_state(default_params(), q)[0])
    tau = 0.3 * np.sin(w[:, None] + np.array([0.0, 2.1, 4.2])) + 0.1 \
        + 0.005 * rng.standard_normal((n, 3))
    att = np.stack([q, q], axis=1) + 1e-4 * rng.standard_normal((n, 2, 3))
    ref_load = 1650.0 + 1350.0 * np.sin(w)
    load = ref_load + 5.0 * rng.standard_normal(n)
    meta = make_meta("sine_test", period, source=source, seed=seed, notes="test log",
                     torque_timing=torque_timing, load_timing=load_timing, **meta_kw)
    return RunLog(t=t, theta=theta, tau=tau, load=load, attitude=att, ref_q=q,
                  ref_load=ref_load, meta=meta)


def replace_fields(log: RunLog, **fields) -> RunLog:
    """A copy of ``log`` with some array fields (and optionally ``meta``) replaced."""
    names = ("t", "theta", "tau", "load", "attitude", "ref_q", "ref_load")
    kw = {f: np.array(getattr(log, f)) for f in names}
    meta = fields.pop("meta", log.meta)
    kw.update(fields)
    return RunLog(**kw, meta=meta)
