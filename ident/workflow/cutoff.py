"""Choosing the derivative cutoff by cross-validation on the measured torque.

:func:`select_cutoff` fits the linear model (OLS) on alternate cycles and predicts the measured
torque of the others, for each candidate cutoff, and returns the one with the smallest pooled
prediction error (``docs/identification.md``, "ident.workflow.cutoff"). When the best
candidate is the lowest or the highest one, the optimum may lie outside the range: with
``widen=n`` the range is widened by a factor :data:`WIDEN_FACTOR` on that side (at most n
times, never to fs/2 or to a cutoff whose filter transient leaves too few samples), and a
choice that still sits on the edge says so (:attr:`CutoffChoice.edge`, :meth:`CutoffChoice.note`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from ident.fit.driver import identify
from ident.fit.solvers import LeastSquares
from ident.model.params import Params
from ident.model.regressor import IdentSpec, predict_torque_chunked
from ident.workflow.prepare import PrepConfig, prepare_data

__all__ = ["CutoffChoice", "select_cutoff", "WIDEN_FACTOR"]

WIDEN_FACTOR = 1.5
"""Each widening step adds a candidate this factor below the lowest (or above the highest)."""


class CutoffChoice(NamedTuple):
    """Outcome of :func:`select_cutoff`.

    Attributes:
        cutoff_hz: [Hz] the chosen cutoff (smallest ``cv_nrms``).
        candidates: (K,) [Hz] the cutoffs tried.
        cv_rms: (K, 3) [N m] cross-validated torque prediction RMS per screw.
        cv_nrms: (K,) [1] the same pooled over the screws, relative to the torque RMS.
        n_samples: (K,) samples scored per candidate (both folds).
        folds: how the samples were split, in words.
        widened: [Hz] the candidates added beyond the configured range because the best one
            was on its edge (empty when the optimum was inside).
        requested: [Hz] the configured candidates (before any widening).
    """

    cutoff_hz: float
    candidates: np.ndarray
    cv_rms: np.ndarray
    cv_nrms: np.ndarray
    n_samples: np.ndarray
    folds: str
    widened: tuple = ()
    requested: tuple = ()

    @property
    def edge(self) -> str | None:
        """"lowest" / "highest" when the choice is the end of the candidates tried, else None."""
        if len(self.candidates) < 2:
            return None
        if self.cutoff_hz == float(np.min(self.candidates)):
            return "lowest"
        if self.cutoff_hz == float(np.max(self.candidates)):
            return "highest"
        return None

    def note(self) -> str | None:
        """A sentence for the report when the range was widened or the choice is on its edge."""
        parts = []
        if self.widened:
            req = ", ".join(f"{c:g}" for c in self.requested)
            parts.append(f"the best of the configured cutoffs ({req} Hz) was on the edge of "
                         f"that range, so it was widened to "
                         f"{', '.join(f'{c:.4g}' for c in self.widened)} Hz")
        if self.edge is not None:
            parts.append(f"the chosen cutoff {self.cutoff_hz:.4g} Hz is the {self.edge} "
                         "candidate tried: the cross-validated optimum may lie beyond it "
                         "(give more candidates or --cutoff-hz)")
        elif self.widened:
            parts.append(f"the optimum {self.cutoff_hz:.4g} Hz is inside the widened range")
        return "; ".join(parts) if parts else None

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
                "n_samples": self.n_samples.tolist(), "folds": self.folds,
                "widened_hz": [float(c) for c in self.widened], "edge": self.edge}


def select_cutoff(log, nominal: Params, config: PrepConfig | None = None, *,
                  spec: IdentSpec | None = None, fold_s: float | None = None,
                  progress=None, widen: int = 0) -> CutoffChoice:
    """The derivative cutoff with the smallest two-fold cross-validated torque error.

    Args:
        log: :class:`ident.logs.runlog.RunLog` (the fitting part of a run; held-out cycles kept out
            by the caller).
        nominal: nominal parameters (geometry for the kinematics; the fit's nominal).
        config: :class:`~ident.workflow.prepare.PrepConfig` (default ``PrepConfig()``): the
            candidates (``cutoff_candidates``, each in (0, fs/2)), the derivative estimator
            and the sample selection (``min_screw_speed``, ``reversal_guard_s``) of the fit;
            the torques are scored as measured (no gains).
        spec: fitted structure (default :func:`ident.model.regressor.default_spec`); its nonlinear
            entries, if any, stay at nominal (the scoring fit is OLS).
        fold_s: [s] length of the alternating fold blocks; default the profile period
            (alternate cycles), or 1 s for a non-periodic log.
        progress: optional callable, called with a label per candidate.
        widen: at most this many candidates added beyond an edge on which the best one lies
            (default 0: never widen; the choice still reports :attr:`CutoffChoice.edge` and
            :meth:`CutoffChoice.note` says so).

    Returns:
        :class:`CutoffChoice`.

    Raises:
        ValueError: a candidate outside (0, fs/2), a log shorter than two fold blocks, or too
            few samples left in a fold (all named).
    """
    config = PrepConfig() if config is None else config
    requested = tuple(float(c) for c in sorted(config.cutoff_candidates))
    cands = np.asarray(requested, dtype=np.float64)
    fs = float(log.sample_rate)
    bad = [c for c in cands if not (0 < c < 0.5 * fs)]
    if bad:
        raise ValueError(f"candidates: {bad} Hz outside (0, fs/2 = {0.5 * fs:g} Hz)")
    if fold_s is None:
        fold_s = float(log.meta["profile"].get("period_s") or 1.0)
    duration = log.n_samples / fs
    n_blocks = int(math.ceil(duration / fold_s - 1e-9))
    if n_blocks < 2:
        raise ValueError(f"log: {duration:.6g} s is not longer than one fold block of "
                         f"{fold_s:g} s; cross-validation needs at least two blocks")
    folds = (f"two folds of alternating {fold_s:g} s blocks ({n_blocks} blocks), OLS on one, "
             "torque predicted on the other")
    scores = _score(log, nominal, config, spec, fold_s, cands, progress)
    widened: list[float] = []
    while len(widened) < widen and len(cands) > 1:
        k = int(np.argmin(scores[1]))
        if 0 < k < len(cands) - 1:
            break
        new = cands[0] / WIDEN_FACTOR if k == 0 else cands[-1] * WIDEN_FACTOR
        if not (new < 0.45 * fs and 4.0 / new < 0.25 * duration):
            break  # near Nyquist, or a filter transient eating a quarter of the log
        trial = np.sort(np.append(cands, new))
        try:
            scores = _score(log, nominal, config, spec, fold_s, trial, progress)
        except ValueError:
            break  # too few samples left with the longer trim: keep the range scored so far
        cands = trial
        widened.append(float(new))
    rms, nrms_a, counts = scores
    best = float(cands[int(np.argmin(nrms_a))])
    return CutoffChoice(cutoff_hz=best, candidates=cands, cv_rms=rms,
                        cv_nrms=nrms_a, n_samples=counts, folds=folds,
                        widened=tuple(widened), requested=requested)


def _score(log, nominal, config, spec, fold_s, cands, progress):
    """(cv_rms (K, 3), cv_nrms (K,), n_samples (K,)) of the candidates ``cands`` (K,) [Hz]."""
    t = np.asarray(log.t, dtype=np.float64)
    trim_s = 4.0 / cands.min()  # one trim for every candidate: the same samples are scored
    rms, nrms, counts = [], [], []
    for fc in cands:
        if progress is not None:
            progress(f"cutoff {fc:g} Hz")
        prep = prepare_data(log, nominal, fc, config, gains=None, trim_s=trim_s,
                            min_samples=0)
        d = prep.data
        fold = (np.floor((prep.t - t[0]) / fold_s).astype(int)) % 2
        sse = np.zeros(3)
        ss_tau = 0.0
        m = 0
        for f in (0, 1):
            train, test = fold == f, fold != f
            if train.sum() < 100 or test.sum() < 100:
                raise ValueError(f"cutoff {fc:g} Hz, fold {f}: {int(train.sum())} fitting and "
                                 f"{int(test.sum())} scoring samples; need at least 100 each "
                                 "(a longer log, or a lower min_screw_speed)")
            fit = identify(d.select(train), LeastSquares(), spec=spec, nominal=nominal)
            dt = d.select(test)
            r = np.asarray(dt.tau) - predict_torque_chunked(fit.params, dt.q, dt.qd, dt.qdd,
                                                            dt.load)
            sse += np.sum(r**2, axis=0)
            ss_tau += float(np.sum(np.asarray(dt.tau) ** 2))
            m += r.shape[0]
        rms.append(np.sqrt(sse / m))
        nrms.append(math.sqrt(float(sse.sum()) / ss_tau))
        counts.append(m)
    return np.asarray(rms), np.asarray(nrms), np.asarray(counts)
