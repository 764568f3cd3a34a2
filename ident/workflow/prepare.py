"""From a run log to fitting data: the processing settings and the one preparation chain.

:class:`PrepConfig` holds every choice between a log and :func:`ident.fit.driver.identify`
(derivatives, cutoff, sample selection, torque gains, hold-out); :func:`prepare_data` is the
chain itself, used by :func:`ident.workflow.identify_run.identify_log`, by the cutoff
cross-validation and by the cutoff-sensitivity refits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ident.core.chunks import map_chunks
from ident.core.errors import HipsimInputError
from ident.fit.data import IdentData
from ident.model.leg_kinematics import slider_positions
from ident.model.params import Params
from ident.model.regressor import IdentSpec
from ident.model.transmission import lead_per_radian, screw_state
from ident.workflow.signal import ident_data_from_log
from ident.workflow.torque_gain import TorqueGains, apply_torque_gains, estimate_torque_gains

__all__ = ["ATTITUDE_LIMIT_M", "AttitudeCheck", "CUTOFF_CANDIDATES", "DERIVATIVES",
           "LogConsistencyError", "PrepConfig", "PreparedData", "check_attitude", "prepare_data",
           "screw_speed_min", "moving_mask"]

CUTOFF_CANDIDATES = (30.0, 50.0, 70.0, 100.0, 150.0, 200.0, 300.0)
"""[Hz] cutoffs tried by the cross-validation by default (roughly geometric, 1.5x apart; at a
1 kHz log rate the top one is 0.3 times the sampling rate)."""

DERIVATIVES = ("butter", "kalman")
"""Derivative estimators (:func:`ident.workflow.signal.ident_data_from_log`)."""

MAX_CALIBRATION_STD = 0.2
"""Largest per-motor torque-calibration std [1] accepted: a drive's torque constant is known
to a few % even uncalibrated; 20 % is no calibration at all, and the first-order covariance
term that carries it into the intervals stops being meaningful well before."""

MIN_FIT_SAMPLES = 100
"""Fewest samples the sample selection may leave for a fit."""


def _finite_at_least(name: str, v, lo: float, unit: str) -> None:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v)
                                                                      and v >= lo):
        raise ValueError(f"PrepConfig.{name}: expected a finite value >= {lo:g}{unit}, got "
                         f"{v!r}")


@dataclass(frozen=True)
class PrepConfig:
    """How a run log becomes fitting data (the defaults are those of ``hipsim identify``).

    Attributes:
        derivatives: "butter" or "kalman" (:data:`DERIVATIVES`).
        cutoff_hz: [Hz] smoothing cutoff of the derivatives, or "auto": chosen by two-fold
            cross-validation of the torque prediction among ``cutoff_candidates``
            (:func:`ident.workflow.cutoff.select_cutoff`).
        cutoff_candidates: [Hz] the cutoffs "auto" tries (each must lie below half the
            log's sampling rate; checked against the log).
        min_screw_speed: [rad/s] fit only the samples where every screw turns faster than
            this (0: all); the velocity reversals, where the plant sticks, are left out.
        reversal_guard_s: [s] with ``min_screw_speed``, also leave out the samples this
            close to a slower one (:func:`moving_mask`; 0: none).
        torque_gains: first make the three torque measurements consistent
            (:func:`ident.workflow.torque_gain.estimate_torque_gains` on the fitting samples;
            the same scales go to the validation data).
        torque_calibration_std: [1] per-motor std of the torque-constant calibration; with
            ``torque_gains`` its common part (/ sqrt 3) is added to the linear fits'
            covariance (0: none).
        holdout_cycles: last whole cycles of the log kept out of the fit for validation.
        reversal_speed: [rad/s] threshold of the "moving" validation NRMS.

    Raises:
        ValueError: a field out of range, naming it and what was expected.
    """

    derivatives: str = "butter"
    cutoff_hz: float | str = "auto"
    cutoff_candidates: tuple[float, ...] = CUTOFF_CANDIDATES
    min_screw_speed: float = 10.0
    reversal_guard_s: float = 0.0
    torque_gains: bool = True
    torque_calibration_std: float = 0.01
    holdout_cycles: int = 2
    reversal_speed: float = 5.0

    def __post_init__(self):
        if self.derivatives not in DERIVATIVES:
            raise ValueError(f"PrepConfig.derivatives: expected one of {DERIVATIVES}, got "
                             f"{self.derivatives!r}")
        fc = self.cutoff_hz
        if not (fc == "auto" or (isinstance(fc, (int, float)) and not isinstance(fc, bool)
                                 and math.isfinite(fc) and fc > 0)):
            raise ValueError(f"PrepConfig.cutoff_hz: expected a positive number [Hz] or "
                             f"'auto', got {fc!r}")
        try:
            cands = tuple(float(c) for c in self.cutoff_candidates)
        except (TypeError, ValueError):
            raise ValueError(f"PrepConfig.cutoff_candidates: expected a sequence of "
                             f"numbers [Hz], got {self.cutoff_candidates!r}") from None
        if not cands or not all(math.isfinite(c) and c > 0 for c in cands):
            raise ValueError(f"PrepConfig.cutoff_candidates: expected at least one finite "
                             f"cutoff > 0 Hz, got {list(self.cutoff_candidates)}")
        object.__setattr__(self, "cutoff_candidates", cands)
        _finite_at_least("min_screw_speed", self.min_screw_speed, 0.0, " rad/s")
        _finite_at_least("reversal_guard_s", self.reversal_guard_s, 0.0, " s")
        if not isinstance(self.torque_gains, bool):
            raise ValueError(f"PrepConfig.torque_gains: expected a bool, got "
                             f"{self.torque_gains!r}")
        _finite_at_least("torque_calibration_std", self.torque_calibration_std, 0.0, "")
        if self.torque_calibration_std > MAX_CALIBRATION_STD:
            raise ValueError(f"PrepConfig.torque_calibration_std: expected a relative std in "
                             f"0 .. {MAX_CALIBRATION_STD:g} (a per-motor torque-constant "
                             f"calibration, typically 0.01), got {self.torque_calibration_std!r}"
                             " (a percentage given as a number?)")
        if not (isinstance(self.holdout_cycles, (int, np.integer))
                and not isinstance(self.holdout_cycles, bool) and self.holdout_cycles >= 0):
            raise ValueError(f"PrepConfig.holdout_cycles: expected an integer >= 0, got "
                             f"{self.holdout_cycles!r}")
        _finite_at_least("reversal_speed", self.reversal_speed, 0.0, " rad/s")

    def guard_samples(self, sample_rate: float) -> int:
        """The reversal guard in samples at ``sample_rate`` [Hz]."""
        return int(round(self.reversal_guard_s * float(sample_rate)))


class PreparedData(NamedTuple):
    """Outcome of :func:`prepare_data`.

    Attributes:
        data: :class:`~ident.fit.data.IdentData` (selected samples, rescaled torques).
        t: (N,) [s] the log time of each sample of ``data``.
        gains: the :class:`~ident.workflow.torque_gain.TorqueGains` applied, or None.
        n_processed: samples after the derivative trim, before the selection.
    """

    data: IdentData
    t: np.ndarray
    gains: TorqueGains | None
    n_processed: int


def prepare_data(log, nominal: Params, cutoff_hz: float, config: PrepConfig, *,
                 spec: IdentSpec | None = None, select: bool = True,
                 gains: TorqueGains | str | None = "estimate",
                 trim_s: float | None = None,
                 min_samples: int = MIN_FIT_SAMPLES) -> PreparedData:
    """One log (or part of one) -> fitting or validation data, with ``config``'s processing.

    Steps: derivatives (``config.derivatives`` at ``cutoff_hz``; the sidecar's torque and
    load timing), then with ``select`` the samples away from the velocity reversals
    (``config.min_screw_speed``, ``config.reversal_guard_s``), then the torque gains.

    Args:
        log: :class:`ident.logs.runlog.RunLog`.
        nominal: nominal parameters (geometry for the kinematics; the gains' fit).
        cutoff_hz: [Hz] the derivative cutoff (a number: "auto" is resolved by the caller).
        config: :class:`PrepConfig`.
        spec: linear structure of the torque-gain estimate (default
            :func:`ident.model.regressor.default_spec`).
        select: keep only the moving samples (fitting data); False keeps every sample
            (validation data).
        gains: ``"estimate"``: estimate the gains on the selected data when
            ``config.torque_gains``; a TorqueGains: apply those (validation data, with the
            fitting data's gains); None: leave the torques as measured.
        trim_s: [s] removed from each end (default 4 / cutoff_hz).
        min_samples: fewest samples the selection may leave (0: no check).

    Returns:
        :class:`PreparedData`.

    Raises:
        ValueError: bad options, too short a log, or (with ``select`` and a positive
            ``min_screw_speed``) fewer than ``min_samples`` samples left.
    """
    cutoff_hz = float(cutoff_hz)
    d = ident_data_from_log(log, nominal, method=config.derivatives, cutoff_hz=cutoff_hz,
                            trim_s=trim_s)
    n0 = (log.n_samples - d.n_samples) // 2
    t = np.asarray(log.t)[n0:n0 + d.n_samples]
    n_processed = d.n_samples
    if select and config.min_screw_speed > 0:
        keep = moving_mask(nominal, d, config.min_screw_speed,
                           config.guard_samples(log.sample_rate))
        if keep.sum() < min_samples:
            raise ValueError(
                f"min_screw_speed = {config.min_screw_speed} rad/s with a reversal guard of "
                f"{config.reversal_guard_s:g} s leaves {keep.sum()} of {d.n_samples} samples; "
                f"need at least {min_samples}")
        d, t = d.select(keep), t[keep]
    applied = None
    if isinstance(gains, str):
        if gains != "estimate":
            raise ValueError(f"gains: expected 'estimate', a TorqueGains or None, got "
                             f"{gains!r}")
        if config.torque_gains:
            applied = estimate_torque_gains(d, spec, nominal)
    elif gains is not None:
        applied = gains
    if applied is not None:
        d = apply_torque_gains(d, applied)
    return PreparedData(data=d, t=t, gains=applied, n_processed=n_processed)


def screw_speed_min(params: Params, data: IdentData) -> np.ndarray:
    """(N,) [rad/s] the smallest |theta-dot| over the three screws at each sample.

    In fixed-size chunks (:func:`ident.core.chunks.map_chunks`): one compilation for every N.
    """
    return map_chunks(lambda q, qd: _screw_speed_min(params, q, qd), data.q, data.qd)


def moving_mask(params: Params, data: IdentData, min_screw_speed: float,
                guard: int = 0) -> np.ndarray:
    """(N,) bool: the samples to fit, away from the velocity reversals.

    A sample is kept where every screw turns faster than ``min_screw_speed`` [rad/s] and no
    sample within ``guard`` samples either side is slower. The guard is for the derivative
    filter: a reversal's friction step puts a step into the acceleration, which a zero-phase
    low-pass smears over a few of its time constants on both sides, so the samples next to an
    excluded stretch carry acceleration errors that the speed test alone does not see
    (``docs/identification.md``, "Reversal guard"). ``data`` must be contiguous in time
    (select afterwards). ``min_screw_speed`` 0 keeps every sample.

    Raises:
        ValueError: ``min_screw_speed`` not finite and >= 0, ``guard`` not an integer >= 0.
    """
    if not (math.isfinite(min_screw_speed) and min_screw_speed >= 0):
        raise ValueError(f"min_screw_speed: expected a finite value >= 0 rad/s, got "
                         f"{min_screw_speed}")
    if not (isinstance(guard, (int, np.integer)) and guard >= 0):
        raise ValueError(f"guard: expected an integer >= 0 samples, got {guard!r}")
    n = data.n_samples
    if min_screw_speed == 0:
        return np.ones(n, dtype=bool)
    slow = (screw_speed_min(params, data) <= min_screw_speed).astype(np.int64)
    if guard == 0:
        return slow == 0
    c = np.concatenate([[0], np.cumsum(slow)])
    i = np.arange(n)
    lo, hi = np.maximum(i - guard, 0), np.minimum(i + guard + 1, n)
    return (c[hi] - c[lo]) == 0


@jax.jit
def _screw_speed_min(params, q, qd):
    thd = screw_state(params, q, qd)[1]
    return jnp.min(jnp.abs(thd), axis=1)


# ----------------------------------------------------------------- attitude vs screw angles


class LogConsistencyError(HipsimInputError):
    """Two measurements of one log contradict each other (the message names the likely cause
    and the numbers)."""


ATTITUDE_LIMIT_M = 3e-3
"""[m] largest RMS disagreement, per screw, between the slider height of the logged screw
angle and the one of the measured attitude (inverse kinematics, eq. 2). The AHRS's noise
(0.05 deg) and bias random walk (0.03 deg/sqrt(s): about 0.3 deg after 100 s) move the
inverse kinematics by under 0.3 mm per 0.1 deg (the slider sensitivity is below 0.2 m/rad),
so a sound log stays well under 1 mm; a homing offset of 1 cm, swapped screws or a screw
counted from its top end are many times above 3 mm."""

_MAX_CHECK_SAMPLES = 2000  # evenly spread: the statistics below need far fewer


class AttitudeCheck(NamedTuple):
    """Agreement of the measured attitude with the screw angles (:func:`check_attitude`).

    Attributes:
        ok: every RMS disagreement within ``limit_m``.
        rms_mm: (2, 3) [mm] RMS of (slider height of theta) - (slider height by inverse
            kinematics of platform j's attitude), platform j (row) and screw i (column).
        offset_mm: (2, 3) [mm] the median of the same differences.
        limit_m: [m] the limit used.
        cause: short code: "", "screw_offset", "screws_swapped", "screw_reversed",
            "attitude_platform1", "attitude_platform2", "attitude_workspace", "unexplained".
        message: the finding in words ("" when ok).
        n_checked: samples compared.
    """

    ok: bool
    rms_mm: np.ndarray
    offset_mm: np.ndarray
    limit_m: float
    cause: str
    message: str
    n_checked: int

    def to_json_dict(self) -> dict:
        """Plain JSON (for a run's config and report)."""
        return {"ok": bool(self.ok), "rms_mm": np.round(self.rms_mm, 4).tolist(),
                "offset_mm": np.round(self.offset_mm, 4).tolist(),
                "limit_mm": 1e3 * self.limit_m, "cause": self.cause, "message": self.message,
                "n_checked": int(self.n_checked)}


@jax.jit
def _ik_heights(params, q):
    L, rad = slider_positions(params, q)
    return L[..., 0, :], jnp.min(rad, axis=-1)


def _rms(x, axis=0):
    return np.sqrt(np.mean(np.square(x), axis=axis))


def check_attitude(log, params: Params, *, limit_m: float = ATTITUDE_LIMIT_M,
                   source: str = "log") -> AttitudeCheck:
    """Do the AHRS attitudes and the screw angles of ``log`` describe the same motion?

    Compares, on up to 2000 evenly spread samples, the slider height L_i = theta_i p / 2 pi
    of each logged screw angle with the one that inverse kinematics gives for each
    platform's measured gait angles. When they disagree, the usual causes are tried in
    turn, each a correction of the screw angles that must bring every screw within
    ``limit_m``: a constant offset of one or more screws (homing), two screws swapped, a
    screw counted from the other end (reversed sign plus an offset); when only one platform
    disagrees, that platform's AHRS columns are named (with the scale that maps the other
    platform's angles onto them, which exposes a scaled column).

    Args:
        log: :class:`ident.logs.runlog.RunLog`.
        params: geometry (nominal parameters).
        limit_m: [m] RMS limit per screw (:data:`ATTITUDE_LIMIT_M`).
        source: how the log is named in the message.

    Returns:
        :class:`AttitudeCheck` (never raises for a disagreement; the caller decides).
    """
    n = log.n_samples
    idx = np.unique(np.linspace(0, n - 1, min(n, _MAX_CHECK_SAMPLES)).astype(np.int64))
    c = float(lead_per_radian(params))
    L = np.asarray(log.theta, dtype=np.float64)[idx] * c  # (n, 3) [m]
    att = np.asarray(log.attitude, dtype=np.float64)[idx]  # (n, 2, 3)
    Lik, rad = [], []
    for j in range(2):
        a, r = map_chunks(lambda q: _ik_heights(params, q), att[:, j])
        Lik.append(a)
        rad.append(r)
    d = np.stack([L - Lik[0], L - Lik[1]])  # (2, n, 3)
    rms = 1e3 * _rms(d, axis=1)
    off = 1e3 * np.median(d, axis=1)
    lim = 1e3 * limit_m

    def result(cause, message):
        return AttitudeCheck(ok=cause == "", rms_mm=rms, offset_mm=off, limit_m=limit_m,
                             cause=cause, message=message, n_checked=int(idx.size))

    bad = rms > lim  # (2, 3)
    if not bad.any():
        return result("", "")
    table = "; ".join(f"platform {j + 1}: " + ", ".join(
        f"screw {i + 1} {rms[j, i]:.3g} mm" for i in range(3)) for j in range(2))
    head = (f"{source}: the screw angles disagree with the measured attitude (RMS slider-"
            f"height difference by inverse kinematics: {table}; limit {lim:g} mm)")
    for j in range(2):
        if (rad[j] < 0).mean() > 0.01:
            k = int(np.argmax(rad[j] < 0))
            return result("attitude_workspace", f"{head}: the attitude of platform {j + 1} "
                          f"leaves the workspace at sample {int(idx[k])} "
                          f"({100 * (rad[j] < 0).mean():.0f} % of the samples checked): its "
                          "AHRS columns are wrong (units? scale?)")
    if bad[0].any() != bad[1].any():  # one platform agrees with the screws: its AHRS is off
        jb = 0 if bad[0].any() else 1
        jg = 1 - jb
        cols = [f"{a}{jb + 1}_rad" for a in ("fe", "aa", "ier")]
        parts = []
        for k, col in enumerate(cols):
            g, b = att[:, jg, k], att[:, jb, k]
            s = float(g @ b / (g @ g)) if g @ g > 0 else float("nan")
            e = float(_rms(b - g))
            parts.append(f"{col} differs from platform {jg + 1}'s by {e:.3g} rad RMS "
                         f"(best scale {s:.4g})")
        return result(f"attitude_platform{jb + 1}",
                      f"{head}: platform {jg + 1}'s attitude agrees with the screws, so "
                      f"platform {jb + 1}'s AHRS columns are suspect: " + "; ".join(parts))
    ref = d[0] if rms[0].max() <= rms[1].max() else d[1]  # the better-agreeing platform
    Lk = L - ref  # the screw heights that platform's attitude implies
    # 1) constant offsets (homing)
    med = np.median(ref, axis=0)
    if (_rms(ref - med) <= lim / 1e3).all():
        which = [i for i in range(3) if abs(med[i]) > limit_m]
        if which:
            return result("screw_offset", f"{head}: likely cause: " + ", ".join(
                f"screw {i + 1} offset by about {1e3 * med[i]:+.1f} mm ({med[i] / c:+.4g} rad)"
                for i in which) + " (a homing or encoder-zero offset; with it removed every "
                "screw agrees within the limit)")
    # 2) two screws swapped
    for i, k in ((0, 1), (0, 2), (1, 2)):
        Ls = L.copy()
        Ls[:, [i, k]] = Ls[:, [k, i]]
        if (_rms(Ls - Lk) <= limit_m).all():
            return result("screws_swapped", f"{head}: likely cause: screws {i + 1} and "
                          f"{k + 1} swapped (theta{i + 1}_rad and theta{k + 1}_rad exchanged: "
                          "with them swapped back every screw agrees within the limit)")
    # 3) a screw counted from the other end: L' = L0 - L
    fixed = L.copy()
    which = []
    for i in range(3):
        if _rms(L[:, i] - Lk[:, i]) <= limit_m:
            continue
        L0 = float(np.median(L[:, i] + Lk[:, i]))
        if _rms(L0 - L[:, i] - Lk[:, i]) <= limit_m:
            fixed[:, i] = L0 - L[:, i]
            which.append((i, L0))
    if which and (_rms(fixed - Lk) <= limit_m).all():
        return result("screw_reversed", f"{head}: likely cause: " + ", ".join(
            f"screw {i + 1} counted the other way (reversed sign: theta{i + 1}_rad = "
            f"{L0 / c:.4g} rad - theta, i.e. from {L0:.4g} m down)" for i, L0 in which)
            + "; theta must be zero with the slider at the screw base and grow as it rises")
    return result("unexplained", f"{head}; no single cause (an offset, two screws swapped, a "
                  "reversed screw) explains it: check the encoder scaling, the screw order "
                  "and the AHRS columns")
