"""Feedforward table: predicted motor torques over one cycle as CSV (for a rig controller
that cannot run Python)."""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from ident.core.atomic import atomic_write_text
from ident.model.params import Params
from ident.model.profiles import Profile
from ident.model.regressor import predict_torque_chunked
from ident.model.workspace import WorkspaceError, check_workspace

__all__ = ["FEEDFORWARD_HEADER", "feedforward_table"]

FEEDFORWARD_HEADER = ("phase", "t_s", "fe_rad", "aa_rad", "ier_rad", "load_N", "tau1_Nm",
                      "tau2_Nm", "tau3_Nm")


def feedforward_table(params: Params, profile: Profile, n_phase: int, path,
                      overwrite: bool = False) -> Path:
    """Predicted motor torques over one cycle as CSV, for a controller without Python.

    Columns (header row, then ``n_phase`` rows at phases k / n_phase, k = 0..n_phase-1):
    ``phase`` [1] in [0, 1), ``t_s`` [s] = phase * period, ``fe_rad``, ``aa_rad``, ``ier_rad``
    [rad] gait angles, ``load_N`` [N] axial load, ``tau1_Nm``..``tau3_Nm`` [N m] motor torques
    of screws 1-3 (physical sign: positive = torque the motor supplies): the dynamics
    (:func:`ident.model.regressor.predict_torque`) at the profile's analytic rates and
    accelerations, after :func:`ident.model.workspace.check_workspace` of the whole cycle. Numbers
    use the shortest round-trip representation, so a reader gets the float64 values back.

    Args:
        params: parameters (for example ``load_fit(path)[0]``).
        profile: the cycle (for example ``ident.iso14242_walking()``).
        n_phase: number of phase samples (>= 2).
        path: target CSV file.
        overwrite: replace an existing file.

    Returns:
        The path written.

    Raises:
        ValueError: ``n_phase`` < 2.
        WorkspaceError: the profile leaves the workspace.
        FileExistsError: ``path`` exists and ``overwrite`` is False.
    """
    if int(n_phase) != n_phase or n_phase < 2:
        raise ValueError(f"n_phase: expected an integer >= 2, got {n_phase!r}")
    phase = np.arange(int(n_phase)) / int(n_phase)
    t = phase * profile.period
    q, qd, qdd, load = profile(t)
    rep = check_workspace(params, q, what=f"profile {profile.name!r}")
    if not rep.ok:
        raise WorkspaceError(rep.message)
    tau = predict_torque_chunked(params, q, qd, qdd, load)  # the fit's program
    q, load = np.asarray(q), np.asarray(load)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(FEEDFORWARD_HEADER)
    for k in range(len(phase)):
        w.writerow([repr(float(x)) for x in (phase[k], t[k], *q[k], load[k], *tau[k])])
    return atomic_write_text(path, buf.getvalue(), overwrite=overwrite)
