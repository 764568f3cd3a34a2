"""Small valid logs and LabVIEW recordings for the tests (helper module, not a test file).

``make_log`` builds a log whose screw angles are the inverse kinematics of its attitude, so
the consistency checks pass, with smooth motion and seeded noise in the rig's ranges; 300
samples keep every file operation in the millisecond range. ``write_tdms`` writes a log as
a LabVIEW VI records it and ``tdms_mapping`` is its channel map (the TDMS import tests and
the README tour use both). ``tests/input`` is on the tests' import path (pyproject).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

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


def write_tdms(path: Path, log: RunLog, waveform: bool = True, *, operator: str = "test",
               channel_props: Callable[[str], dict] | None = None) -> Path:
    """``path``: ``log`` as a LabVIEW VI records it, in the units a rig's VI uses.

    Screw angles and AHRS attitude in degrees (``Motor1_Angle_deg``, ``AHRS1_FE_deg``),
    torques in N mm (``Motor1_Torque_Nmm``), load in kN (``Load_kN``), all in group
    ``Data``; the set points (``Ref_FE``... in degrees, ``Ref_Load`` in N) in group
    ``Setpoints``. ``waveform``: waveform channels (``wf_increment``) instead of a ``Time``
    channel. ``channel_props(name)``: extra properties of each channel (a start time, a
    unit string, another increment). The root object records ``operator``.
    """
    from nptdms import ChannelObject, GroupObject, RootObject, TdmsWriter

    wf = {"wf_increment": 1.0 / log.sample_rate, "wf_start_offset": 0.0} if waveform else {}
    deg = 180.0 / math.pi
    series = [] if waveform else [("Data", "Time", log.t)]
    for i in range(3):
        series += [("Data", f"Motor{i + 1}_Angle_deg", log.theta[:, i] * deg),
                   ("Data", f"Motor{i + 1}_Torque_Nmm", log.tau[:, i] * 1e3)]
    series.append(("Data", "Load_kN", log.load / 1e3))
    for j in range(2):
        for k, a in enumerate(("FE", "AA", "IER")):
            series.append(("Data", f"AHRS{j + 1}_{a}_deg", log.attitude[:, j, k] * deg))
    for k, a in enumerate(("FE", "AA", "IER")):
        series.append(("Setpoints", f"Ref_{a}", log.ref_q[:, k] * deg))
    series.append(("Setpoints", "Ref_Load", log.ref_load))
    chans = [ChannelObject(g, n, d, {**wf, **(channel_props(n) if channel_props else {})})
             for g, n, d in series]
    with TdmsWriter(path) as w:
        w.write_segment([RootObject({"operator": operator}), GroupObject("Data"),
                         GroupObject("Setpoints"), *chans])
    return path


def tdms_mapping(waveform: bool = True, *, profile: str = "sine_test", period_s: float = 1.0,
                 notes: str = "from LabVIEW") -> dict:
    """The channel map of a :func:`write_tdms` file (``hipsim.tdms-map/1``).

    Units by name (``"unit": "deg"``, ``"kN"``) and by factor (``"scale"``: N mm, and the
    AHRS degrees as a factor, so both spellings are read); ``t_s`` from the ``Time``
    channel unless ``waveform``.
    """
    rad = math.pi / 180.0
    ch = {} if waveform else {"t_s": {"channel": "Time"}}
    for i in range(3):
        ch[f"theta{i + 1}_rad"] = {"channel": f"Motor{i + 1}_Angle_deg", "unit": "deg"}
        ch[f"tau{i + 1}_Nm"] = {"channel": f"Motor{i + 1}_Torque_Nmm", "scale": 0.001}
    ch["load_N"] = {"channel": "Load_kN", "unit": "kN"}
    for j in range(2):
        for a in ("fe", "aa", "ier"):
            ch[f"{a}{j + 1}_rad"] = {"channel": f"AHRS{j + 1}_{a.upper()}_deg", "scale": rad}
    for a in ("fe", "aa", "ier"):
        ch[f"ref_{a}_rad"] = {"group": "Setpoints", "channel": f"Ref_{a.upper()}",
                              "unit": "deg"}
    ch["ref_load_N"] = {"group": "Setpoints", "channel": "Ref_Load"}
    return {"schema": "hipsim.tdms-map/1", "group": "Data", "channels": ch,
            "profile": {"name": profile, "period_s": period_s}, "notes": notes,
            "torque_timing": "period", "load_timing": "instant"}
