"""What the online estimators measure: the tracked regressor columns of a log, sample by sample.

The tracked parameters are the linear-in-parameters friction and load terms of the default
model (``ident.model.regressor``): the eq. 16 pair c_F [m], c_0 [N m] and the screw Coulomb
[N m] and viscous [N m s/rad] torques, eight coordinates (:data:`TRACKED_NAMES`). Everything
else (inertias, masses, geometry, the smooth-sign widths) is held at an offline fit
``params``: its torque is the regressor's offset tau0, so each sample measures

    y = tau - tau0(q, qd, qdd, F) = H(q, qd, qdd, F) theta + noise,   H (3, 8),

with (q, qd, qdd, F, tau) from :func:`ident.workflow.signal.ident_data_from_log` (the
identification's own smoothing, timing alignment and forward kinematics) and (H, tau0) from
:func:`ident.model.regressor.regressor` of :func:`tracked_spec`. Excitation gating: row i of
a sample is used only while screw i turns at least ``min_screw_speed`` (the smoothed screw
rate): at rest its Coulomb column carries no information, and near reversals the plant
sticks, which the smooth-sign model cannot represent (docs/identification.md).

The specimen's friction factor follows from c_F and c_0 with *assumed* radii and platform
mass (:func:`specimen_mu`): mu_h = (c_F - c_0 / (m_m g)) / r_h.
"""

from __future__ import annotations

import math
from functools import partial
from typing import NamedTuple

import jax
import numpy as np

from ident.core.aot import exported_jit
from ident.core.chunks import map_chunks
from ident.model.params import Params
from ident.model.regressor import (
    IdentSpec,
    coordinate_names,
    coordinate_scales,
    linear_coords,
    regressor,
)
from ident.model.transmission import screw_state
from ident.workflow.signal import ident_data_from_log

__all__ = ["TRACKED", "TRACKED_NAMES", "TRACKED_UNITS", "DEFAULT_MIN_SCREW_SPEED",
           "DEFAULT_TRACK_CUTOFF_HZ", "TrackData",
           "tracked_spec", "tracked_values", "tracked_scales", "track_data",
           "track_data_from_log", "specimen_mu", "check_torque_gain"]

TRACKED = (("hip_mu", ()), ("thrust_mu", ()),
           ("screw_coulomb", (0,)), ("screw_coulomb", (1,)), ("screw_coulomb", (2,)),
           ("screw_viscous", (0,)), ("screw_viscous", (1,)), ("screw_viscous", (2,)))
"""The (field, index) entries of the tracked coordinates (hip_mu, thrust_mu -> c_F, c_0)."""
TRACKED_NAMES = ("c_F", "c_0", "screw_coulomb[0]", "screw_coulomb[1]", "screw_coulomb[2]",
                 "screw_viscous[0]", "screw_viscous[1]", "screw_viscous[2]")
TRACKED_UNITS = ("m", "N m", "N m", "N m", "N m", "N m s/rad", "N m s/rad", "N m s/rad")
DEFAULT_TRACK_CUTOFF_HZ = 120.0
"""[Hz] derivative bandwidth of the tracker. Higher than the identification's 20 Hz: on the
simulated rig (default sensors, 1 kHz) the residual of a fit with the true parameters is
0.017-0.027 N m RMS per screw at 20 Hz (the smoothed acceleration misses the closed loop's
fast motion), 0.006-0.008 N m at 80 Hz and 0.0052-0.0056 N m at 120 Hz, where it is the
torque sensor's 0.005 N m white noise (the cycle-to-cycle difference of the residual is
that noise at every cutoff). Measured with ``tests``' rig, 3 cycles, seed 0."""
DEFAULT_MIN_SCREW_SPEED = 10.0
"""[rad/s] a screw's torque row is used above this speed (as ``PrepConfig.min_screw_speed``)."""


def tracked_spec() -> IdentSpec:
    """The :class:`~ident.model.regressor.IdentSpec` of the eight tracked coordinates."""
    spec = IdentSpec(linear=TRACKED)
    assert coordinate_names(spec) == TRACKED_NAMES
    return spec


def tracked_values(params: Params) -> np.ndarray:
    """The tracked coordinates (8,) of ``params`` (c_F [m], c_0 [N m], Coulomb, viscous)."""
    return np.asarray(linear_coords(tracked_spec(), params))


def tracked_scales(params: Params) -> np.ndarray:
    """Column scales (8,) of the tracked coordinates (``coordinate_scales``): the filters work
    on u = theta / scale, so that every coordinate is of order one."""
    return coordinate_scales(tracked_spec(), params)


class TrackData(NamedTuple):
    """The tracked measurement of N samples (numpy).

    Attributes:
        k: (N,) int64 test-sample index of each row (block start + row within the block).
        H: (N, 3, 8) [N m per coordinate unit] the tracked regressor columns.
        y: (N, 3) [N m] measured torque less the offline model's other terms, tau - tau0.
        mask: (N, 3) bool, rows that pass the excitation gate.
        theta_d: (N, 3) [rad/s] smoothed screw rates (the gate's input).
        load: (N,) [N] axial load of the samples.
    """

    k: np.ndarray
    H: np.ndarray
    y: np.ndarray
    mask: np.ndarray
    theta_d: np.ndarray
    load: np.ndarray


@exported_jit(static_argnames=("spec",))
def _columns(params, spec, q, qd, qdd, load, tau):
    Y, tau0 = regressor(params, spec, q, qd, qdd, load)
    _, thd = jax.vmap(lambda a, b: screw_state(params, a, b))(q, qd)
    return Y, tau - tau0, thd


def track_data(params: Params, q, qd, qdd, load, tau, k, *,
               min_screw_speed: float = DEFAULT_MIN_SCREW_SPEED) -> TrackData:
    """:class:`TrackData` of samples (q, qd, qdd (N, 3) [rad, rad/s, rad/s^2], load (N,) [N],
    tau (N, 3) [N m]) with test-sample indices k (N,), the offline fit ``params`` supplying
    every term that is not tracked (chunked: one compilation for every N)."""
    spec = tracked_spec()
    f = partial(_columns, params, spec)
    H, y, thd = map_chunks(f, *(np.asarray(a, dtype=np.float64)
                                for a in (q, qd, qdd, load, tau)))
    finite = np.isfinite(H).all(axis=-1) & np.isfinite(y)
    mask = (np.abs(thd) >= float(min_screw_speed)) & finite
    H = np.where(finite[..., None], H, 0.0)
    y = np.where(finite, y, 0.0)
    return TrackData(k=np.asarray(k, dtype=np.int64), H=H, y=y, mask=mask, theta_d=thd,
                     load=np.asarray(load, dtype=np.float64))


def track_data_from_log(log, params: Params, *, k0: int = 0, trim_s: float | None = None,
                        min_screw_speed: float = DEFAULT_MIN_SCREW_SPEED,
                        cutoff_hz: float = DEFAULT_TRACK_CUTOFF_HZ,
                        torque_gain=None) -> TrackData:
    """:class:`TrackData` of a run log (:class:`ident.logs.runlog.RunLog`).

    Args:
        log: the log (uniform sampling).
        params: the offline fit (inertias and everything not tracked).
        k0: test-sample index of the log's first sample.
        trim_s: [s] dropped at each end (the smoother's end transients); default that of
            :func:`ident.workflow.signal.ident_data_from_log`, 4 / cutoff_hz.
        min_screw_speed: [rad/s] the excitation gate.
        cutoff_hz: [Hz] the derivative smoother's bandwidth (:data:`DEFAULT_TRACK_CUTOFF_HZ`).
        torque_gain: (3,) [1] the torque measurement's gain per motor (measured torque =
            gain x applied torque), the logged torques are divided by it; None: 1. The
            absolute scale of the torques is not observable from torque data, so it comes
            from outside the tracker: the collection PD's replay of a log
            (``ctrl.sysid.output_error.replay_log``, ``replay_gain``; what ``hipsim track
            --torque-gain auto`` uses) or a calibration. Dividing after the smoothing and
            time alignment is the same as before them (both are linear in the torque).

    Returns:
        :class:`TrackData` of the kept samples, ``k`` = k0 + their row in the log.

    Raises:
        ValueError / FKError: as :func:`ident.workflow.signal.ident_data_from_log`.
    """
    data = ident_data_from_log(log, params, cutoff_hz=cutoff_hz, trim_s=trim_s)
    fs = float(log.sample_rate)
    trim = 4.0 / cutoff_hz if trim_s is None else float(trim_s)
    n0 = int(math.ceil(trim * fs - 1e-9))
    k = int(k0) + n0 + np.arange(data.q.shape[0])
    tau = np.asarray(data.tau) if torque_gain is None else \
        np.asarray(data.tau) / check_torque_gain(torque_gain)
    return track_data(params, data.q, data.qd, data.qdd, data.load, tau, k,
                      min_screw_speed=min_screw_speed)


def check_torque_gain(torque_gain, source: str = "torque_gain") -> np.ndarray:
    """The (3,) torque gains as floats, or ValueError naming ``source`` unless each is
    finite and within [0.5, 2] (a torque measurement more than a factor 2 off is a wrong
    unit or channel, not a gain error)."""
    g = np.asarray(torque_gain, dtype=np.float64)
    if g.shape != (3,) or not np.all(np.isfinite(g)) or np.any((g < 0.5) | (g > 2.0)):
        raise ValueError(f"{source}: expected three finite torque gains in [0.5, 2] (one per "
                         f"motor), got {np.asarray(torque_gain).tolist()}")
    return g


def specimen_mu(c_F, c_0, cov, params: Params):
    """The hip friction factor mu_h [1] and its std from c_F [m], c_0 [N m] and their (2, 2)
    covariance (or (..., 2, 2) with broadcasting inputs).

    Eq. 16 gives c_F = r_h mu_h + r_t mu_t and c_0 = r_t mu_t m_m g, so the thrust-bearing
    share of c_F is c_0 / (m_m g) and mu_h = (c_F - c_0 / (m_m g)) / r_h, a linear map
    a = (1, -1 / (m_m g)) / r_h with var(mu_h) = a^T cov a. Assumptions (stated in every
    table): the hip radius r_h, the platform mass m_m and g are those of ``params`` (not
    identifiable from torque); the thrust-bearing share comes from the estimated c_0.

    Returns:
        (mu_h, std) as numpy arrays of the broadcast shape.
    """
    gm = float(params.platform_mass * params.gravity)
    r_h = float(params.hip_radius)
    a = np.array([1.0, -1.0 / gm]) / r_h
    mu = (np.asarray(c_F) - np.asarray(c_0) / gm) / r_h
    var = np.einsum("i,...ij,j->...", a, np.asarray(cov), a)
    return mu, np.sqrt(np.maximum(var, 0.0))
