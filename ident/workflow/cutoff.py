"""Choosing the derivative cutoff by cross-validation on the measured torque.

The screw accelerations come from smoothing and differentiating quantised encoder angles
(:mod:`ident.workflow.signal`), and the smoothing cutoff trades two errors against each other:

- too low, and the estimate misses real motion: under closed-loop control the rig's motion
  is not only the 1 Hz gait; at every velocity reversal the friction torque flips and the
  position loop answers within milliseconds, so the acceleration has content far above the
  gait's harmonics. The fit then explains torque with accelerations that are too smooth and
  bends the inertias and the friction terms that change sign with them;
- too high, and quantisation noise, amplified by (2 pi f)^2, enters the regressor (an
  errors-in-variables error that also biases the inertias towards zero).

Which cutoff is best depends on the encoder, the controller and the motion, so
:func:`select_cutoff` measures it on the log itself: for each candidate cutoff it fits the
linear model (OLS) on one half of the cycles and predicts the measured torque of the other
half, and the other way round (two folds, alternate cycles, so both folds see the same
phases of the gait), and returns the cutoff with the smallest pooled prediction error. The
prediction error contains the torque noise (the same for every cutoff), the model's structure
error (the same), and what the derivative estimate gets wrong (the part that differs), so its
minimum is the cutoff whose derivatives explain the torque best on data the fit has not seen.

On the default 20-cycle log (17-bit encoders, 5 mN m torque noise; ``hipsim pipeline``) the
prediction RMS falls from 15-18 mN m at 20 Hz to 5.2 mN m at 150 Hz and rises again above
200 Hz; 20 Hz, the cutoff that is best for the smooth gait motion alone
(:data:`ident.workflow.signal.DEFAULT_CUTOFF_HZ`), is far too low for closed-loop data.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ident.core.chunks import map_chunks
from ident.fit.data import IdentData
from ident.fit.driver import identify
from ident.model.params import Params
from ident.model.regressor import IdentSpec, predict_torque_chunked
from ident.model.transmission import screw_state

__all__ = ["CUTOFF_CANDIDATES", "CutoffChoice", "select_cutoff", "screw_speed_min",
           "moving_mask"]

CUTOFF_CANDIDATES = (30.0, 50.0, 70.0, 100.0, 150.0, 200.0, 300.0)
"""[Hz] cutoffs tried by default (roughly geometric, 1.5x apart; at a 1 kHz log rate the
top one is 0.3 times the sampling rate)."""


class CutoffChoice(NamedTuple):
    """Outcome of :func:`select_cutoff`.

    Attributes:
        cutoff_hz: [Hz] the chosen cutoff (smallest ``cv_nrms``).
        candidates: (K,) [Hz] the cutoffs tried.
        cv_rms: (K, 3) [N m] cross-validated torque prediction RMS per screw.
        cv_nrms: (K,) [1] the same pooled over the screws, relative to the torque RMS.
        n_samples: (K,) samples scored per candidate (both folds).
        folds: how the samples were split, in words.
    """

    cutoff_hz: float
    candidates: np.ndarray
    cv_rms: np.ndarray
    cv_nrms: np.ndarray
    n_samples: np.ndarray
    folds: str

    def table(self) -> str:
        """Plain-text table of the candidates (the chosen one marked)."""
        lines = ["cutoff [Hz]  CV RMS screw 1, 2, 3 [mN m]   CV NRMS   samples"]
        for k, fc in enumerate(self.candidates):
            mark = "  <- chosen" if fc == self.cutoff_hz else ""
            rms = ", ".join(f"{1e3 * v:6.2f}" for v in self.cv_rms[k])
            lines.append(f"{fc:10g}   {rms}            {100 * self.cv_nrms[k]:6.3f} %"
                         f"  {int(self.n_samples[k]):7d}{mark}")
        return "\n".join(lines)

    def to_json_dict(self) -> dict:
        """Plain-JSON form (run configs)."""
        return {"cutoff_hz": float(self.cutoff_hz), "candidates_hz": self.candidates.tolist(),
                "cv_rms_Nm": self.cv_rms.tolist(), "cv_nrms": self.cv_nrms.tolist(),
                "n_samples": self.n_samples.tolist(), "folds": self.folds}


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


def select_cutoff(log, nominal: Params, candidates=CUTOFF_CANDIDATES, *,
                  method: str = "butter", spec: IdentSpec | None = None,
                  min_screw_speed: float = 0.0, fold_s: float | None = None,
                  reversal_guard: int = 0, progress=None) -> CutoffChoice:
    """The derivative cutoff with the smallest two-fold cross-validated torque error.

    Args:
        log: :class:`ident.logs.runlog.RunLog` (the fitting part of a run; held-out cycles kept out
            by the caller).
        nominal: nominal parameters (geometry for the kinematics; the fit's nominal).
        candidates: [Hz] cutoffs to try, each in (0, fs/2).
        method: ``"butter"`` or ``"kalman"`` (:func:`ident.workflow.signal.ident_data_from_log`).
        spec: fitted structure (default :func:`ident.model.regressor.default_spec`); its nonlinear
            entries, if any, stay at nominal (the scoring fit is OLS).
        min_screw_speed: [rad/s] score and fit only samples where every screw turns faster
            (as the identification will).
        reversal_guard: [samples] also leave out this many samples either side of a slower
            one (:func:`moving_mask`).
        fold_s: [s] length of the alternating fold blocks; default the profile period
            (alternate cycles), or 1 s for a non-periodic log.
        progress: optional callable, called with a label per candidate.

    Returns:
        :class:`CutoffChoice`.

    Raises:
        ValueError: no candidates, a candidate outside (0, fs/2), a log shorter than two
            fold blocks, or too few samples left in a fold (all named).
    """
    from ident.workflow.signal import ident_data_from_log

    cands = np.asarray(sorted(float(c) for c in candidates), dtype=np.float64)
    if cands.size == 0:
        raise ValueError("candidates: expected at least one cutoff [Hz]")
    fs = float(log.sample_rate)
    bad = [c for c in cands if not (0 < c < 0.5 * fs)]
    if bad:
        raise ValueError(f"candidates: {bad} Hz outside (0, fs/2 = {0.5 * fs:g} Hz)")
    if fold_s is None:
        fold_s = float(log.meta["profile"].get("period_s") or 1.0)
    t = np.asarray(log.t, dtype=np.float64)
    duration = log.n_samples / fs
    n_blocks = int(math.ceil(duration / fold_s - 1e-9))
    if n_blocks < 2:
        raise ValueError(f"log: {duration:.6g} s is not longer than one fold block of "
                         f"{fold_s:g} s; cross-validation needs at least two blocks")
    trim_s = 4.0 / cands.min()  # one trim for every candidate: the same samples are scored
    rms, nrms, counts = [], [], []
    for fc in cands:
        if progress is not None:
            progress(f"cutoff {fc:g} Hz")
        d = ident_data_from_log(log, nominal, method=method, cutoff_hz=fc, trim_s=trim_s)
        n0 = (log.n_samples - d.n_samples) // 2
        fold = (np.floor((t[n0:n0 + d.n_samples] - t[0]) / fold_s).astype(int)) % 2
        keep = moving_mask(nominal, d, min_screw_speed, reversal_guard)
        sse = np.zeros(3)
        ss_tau = 0.0
        m = 0
        for f in (0, 1):
            train, test = keep & (fold == f), keep & (fold != f)
            if train.sum() < 100 or test.sum() < 100:
                raise ValueError(f"cutoff {fc:g} Hz, fold {f}: {int(train.sum())} fitting and "
                                 f"{int(test.sum())} scoring samples; need at least 100 each "
                                 "(a longer log, or a lower min_screw_speed)")
            fit = identify(d.select(train), "ls", spec=spec, nominal=nominal)
            dt = d.select(test)
            r = np.asarray(dt.tau) - predict_torque_chunked(fit.params, dt.q, dt.qd, dt.qdd,
                                                            dt.load)
            sse += np.sum(r**2, axis=0)
            ss_tau += float(np.sum(np.asarray(dt.tau) ** 2))
            m += r.shape[0]
        rms.append(np.sqrt(sse / m))
        nrms.append(math.sqrt(float(sse.sum()) / ss_tau))
        counts.append(m)
    nrms_a = np.asarray(nrms)
    best = float(cands[int(np.argmin(nrms_a))])
    folds = (f"two folds of alternating {fold_s:g} s blocks ({n_blocks} blocks), OLS on one, "
             "torque predicted on the other")
    return CutoffChoice(cutoff_hz=best, candidates=cands, cv_rms=np.asarray(rms),
                        cv_nrms=nrms_a, n_samples=np.asarray(counts), folds=folds)
