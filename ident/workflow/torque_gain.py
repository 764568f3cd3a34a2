"""Relative calibration of the three torque measurements from the identification data.

Each measured torque carries its drive's gain error, tau_meas_i = (1 + g_i) tau_i + noise;
the shared parameters make the relative gains identifiable (the mean is fixed at 1).
:func:`estimate_torque_gains` fits them, :func:`apply_torque_gains` rescales the torques, and
:func:`add_calibration_uncertainty` adds the common calibration error to a fit's covariance
(``docs/identification.md``, "ident.workflow.torque_gain").
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ident.fit.data import IdentData
from ident.fit.identifiability import (
    DEFAULT_RANK_RTOL,
    DEFAULT_WEAK_RTOL,
    identifiability_from_r,
    screw_r_factors_chunked,
    stacked_r,
)
from ident.fit.linear import fit_ols, fit_wls
from ident.model.params import Params, default_params
from ident.model.regressor import (
    IdentSpec,
    coordinate_names,
    coordinate_scales,
    coordinate_units,
    default_spec,
    linear_coords,
    regressor_chunked,
)

__all__ = ["TorqueGains", "estimate_torque_gains", "apply_torque_gains",
           "calibration_direction", "calibration_directions", "add_calibration_uncertainty",
           "GAIN_SCALE"]

GAIN_SCALE = 0.01
"""[1] column scale of the delta coordinates (a per-cent calibration error)."""

_C = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, -1.0]])  # delta = C z: sum of deltas zero


class TorqueGains(NamedTuple):
    """Relative torque calibration (mean-preserving).

    Attributes:
        scale: (3,) [1] s_i: multiply measured torque i by it to make the three consistent
            (s_i = 1 / (1 + g_i) for a measurement gain error g_i); mean(scale) = 1.
        std: (3,) [1] standard deviation of each s_i (Gauss-Newton, like the fit's).
        cov: (3, 3) [1] covariance of s (rank 2: the mean is fixed).
        n_samples: samples used.
        rank: rank of the augmented regressor's base (the model's base rank + 2).
    """

    scale: np.ndarray
    std: np.ndarray
    cov: np.ndarray
    n_samples: int
    rank: int

    def to_json_dict(self) -> dict:
        """Plain-JSON form (for run configs and reports)."""
        return {"scale": self.scale.tolist(), "std": self.std.tolist(),
                "n_samples": int(self.n_samples),
                "convention": "tau_consistent_i = scale_i * tau_measured_i; mean(scale) = 1"}


def estimate_torque_gains(data: IdentData, spec: IdentSpec | None = None,
                          nominal: Params | None = None) -> TorqueGains:
    """Estimate the relative torque gains of ``data`` with the fitted structure ``spec``.

    Args:
        data: identification data (validated here).
        spec: the linear selection of the fit (default :func:`ident.model.regressor.default_spec`);
            nonlinear entries stay at their nominal values here.
        nominal: nominal parameters (default ``ident.default_params()``).

    Returns:
        :class:`TorqueGains`.

    Raises:
        ValueError: invalid data (named); the two gain columns are not identifiable from
            these data (for example a torque that is a fixed multiple of the model's columns
            on every screw), named in the message.
    """
    spec = default_spec() if spec is None else spec
    nominal = default_params() if nominal is None else nominal
    data = data.validate()
    q, qd, qdd, load, tau = (np.asarray(v, dtype=np.float64) for v in data)
    n = int(q.shape[0])
    p = spec.n_linear
    Y, tau0 = regressor_chunked(nominal, spec, q, qd, qdd, load)
    G = -tau[:, :, None] * _C[None, :, :]  # (N, 3, 2): d tau_i / d z
    Ya = np.concatenate([Y, G], axis=2)
    scales = np.concatenate([coordinate_scales(spec, nominal), [GAIN_SCALE, GAIN_SCALE]])
    names = tuple(coordinate_names(spec)) + ("torque_gain_z1", "torque_gain_z2")
    units = tuple(coordinate_units(spec)) + ("1", "1")
    Rs = screw_r_factors_chunked(Ya, tau - tau0, scales)
    theta_nom = np.concatenate([np.asarray(linear_coords(spec, nominal)), [0.0, 0.0]])
    rep = identifiability_from_r(stacked_r(Rs)[:p + 2, :p + 2], names, units, scales, 3 * n,
                                 DEFAULT_RANK_RTOL, DEFAULT_WEAK_RTOL, (), theta_nom)
    base = list(rep.base)
    if p not in base or p + 1 not in base:
        raise ValueError("torque gains: not identifiable from these data (the gain columns "
                         f"depend on the model's: dependent {list(rep.dependent_names)})")
    sc_b = scales[base]
    ols = fit_ols(Rs, n, base, sc_b)
    sol = fit_wls(Rs, n, base, sc_b, None, sigma=np.maximum(ols.sigma, 1e-300))
    k = [base.index(p), base.index(p + 1)]
    z = sol.beta[k]
    cz = sol.cov[np.ix_(k, k)]
    cov = _C @ cz @ _C.T
    scale = 1.0 + _C @ z
    if not (np.all(np.isfinite(scale)) and np.all(scale > 0)):
        raise ValueError(f"torque gains: estimate {scale.tolist()} is not finite and positive")
    return TorqueGains(scale=scale, std=np.sqrt(np.clip(np.diag(cov), 0, None)), cov=cov,
                       n_samples=n, rank=int(rep.rank))


def apply_torque_gains(data: IdentData, gains: TorqueGains) -> IdentData:
    """``data`` with tau_i replaced by scale_i tau_i (the other fields unchanged)."""
    return data._replace(tau=np.asarray(data.tau, dtype=np.float64) * gains.scale[None, :])


def calibration_directions(data: IdentData, spec: IdentSpec,
                           nominal: Params | None = None) -> tuple[tuple[str, ...], np.ndarray]:
    """(base parameter names, D (r, 3)): how a scale 1 + c_j of torque j moves the estimates.

    Column j is d(estimate)/dc_j = ``identify(tau with column j doubled) - identify(tau)``
    with ``"ls"`` (exact: the least-squares estimate is linear in the torque). A common scale
    of all three moves them along J = D.sum(axis=1). It depends only on the data and the
    spec, so one D serves every method fitted to the same data.
    """
    from ident.fit.driver import identify
    from ident.fit.solvers import LeastSquares

    nominal = default_params() if nominal is None else nominal
    tau = np.asarray(data.tau, dtype=np.float64)
    one = identify(data, LeastSquares(), spec=spec, nominal=nominal)
    cols = []
    for j in range(3):
        t2 = tau.copy()
        t2[:, j] *= 2.0
        cols.append(identify(data._replace(tau=t2), LeastSquares(), spec=spec,
                             nominal=nominal).theta
                    - one.theta)
    return one.names, np.stack(cols, axis=1)


def calibration_direction(data: IdentData, spec: IdentSpec,
                          nominal: Params | None = None) -> tuple[tuple[str, ...], np.ndarray]:
    """(base parameter names, J): how a common torque scale 1 + c moves the estimates,
    J = d(estimate)/dc, the sum of :func:`calibration_directions`' columns."""
    names, D = calibration_directions(data, spec, nominal)
    return names, D.sum(axis=1)


def add_calibration_uncertainty(fit, data: IdentData, rel_std: float,
                                nominal: Params | None = None, directions=None,
                                gains: TorqueGains | None = None):
    """``fit`` with the torque-calibration uncertainty added to its covariance.

    Two parts, both linear in the torque scales (D = :func:`calibration_directions`, column j
    the move of the estimates per relative scale of torque j):

    - the common torque constant (the mean of the three after :func:`estimate_torque_gains`)
      is not identifiable from torque data; an error c of relative std ``rel_std`` moves every
      estimate along J = D.sum(axis=1): cov + rel_std^2 J J^T;
    - with ``gains``, the relative scales s were themselves estimated from these data, with
      covariance cov_s; the fit treats them as known, so their error is added too:
      cov + (D / s) cov_s (D / s)^T. For the joint least squares in (theta, s) this is exact:
      the theta block of its inverse information is the conditional covariance plus this
      term (partitioned inverse), and the conditional estimate at s-hat is the joint one.

    Args:
        fit: :class:`ident.fit.driver.FitResult` of ``data`` (linear spec: nonlinear
            entries, which no torque scale moves, are refused).
        data: the fitted data (after :func:`apply_torque_gains`).
        rel_std: [1] std of the common calibration error (for three independent per-motor
            errors of std e whose relative spread was removed: e / sqrt(3)).
        nominal: the fit's nominal parameters (default ``ident.default_params()``).
        directions: :func:`calibration_directions` of ``data`` and the fit's spec, when
            already computed (several methods on the same data); computed here otherwise.
        gains: the :class:`TorqueGains` applied to ``data``, or None (scales taken as exact).

    Returns:
        A new FitResult; ``message`` says what was added.

    Raises:
        ValueError: a negative or non-finite ``rel_std``, or a spec with nonlinear entries.
    """
    import dataclasses

    from ident.fit.result import Z95

    if not (np.isfinite(rel_std) and rel_std >= 0):
        raise ValueError(f"rel_std: expected a finite value >= 0, got {rel_std!r}")
    if fit.spec.nonlinear:
        raise ValueError("add_calibration_uncertainty: the spec has nonlinear entries "
                         f"{[f for f, _ in fit.spec.nonlinear]}; only linear fits are supported")
    names, D = (calibration_directions(data, fit.spec, nominal) if directions is None
                else directions)
    if names != fit.names:
        raise ValueError("add_calibration_uncertainty: the data's base parameters "
                         f"{names} differ from the fit's {fit.names}")
    J = D.sum(axis=1)
    cov = fit.cov + rel_std**2 * np.outer(J, J)
    what = []
    if rel_std > 0:
        what.append(f"a common torque-calibration uncertainty of {100 * rel_std:.3g} %")
    if gains is not None:
        Ds = D / np.asarray(gains.scale)[None, :]
        add = Ds @ np.asarray(gains.cov) @ Ds.T
        cov = cov + 0.5 * (add + add.T)  # symmetric to the last bit (exports check it)
        what.append("the estimated relative torque gains' uncertainty")
    what = " and ".join(what) or "nothing"
    std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    with np.errstate(divide="ignore"):
        rel = std / np.abs(fit.theta)
    return dataclasses.replace(
        fit, cov=cov, std=std, ci95=np.stack([fit.theta - Z95 * std, fit.theta + Z95 * std],
                                             axis=1),
        rel_std=rel, message=fit.message + f"; covariance includes {what} (ident.torque_gain)")
