"""Result types of identification: prior, residual statistics, FitResult.

Kept apart from the driver (:mod:`ident.fit.driver`) so that readers of exported fits and the
CLI can use them without the solvers.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from ident.fit.codes import IdentCode
from ident.fit.data import IdentData
from ident.fit.identifiability import IdentifiabilityReport
from ident.fit.solvers import Solver
from ident.model.params import Params
from ident.model.regressor import IdentSpec, predict_torque

__all__ = [
    "IdentCode",
    "Z95",
    "Prior",
    "ResidualStats",
    "FitResult",
    "residual_stats",
    "stats_of_residuals",
    "validated_arrays",
    "content_hash",
]

Z95 = 1.959963984540054  # two-sided 95 % normal quantile (dof = 3N - r is in the thousands)


@dataclass(frozen=True)
class Prior:
    """Gaussian prior on the base parameters, centred on nominal (CAD) values.

    Attributes:
        rel_std: prior std relative to max(|nominal base value|, column scale), e.g. 0.5 =
            50 % (the column scale stands in for friction terms whose nominal value is 0).
        mean: parameters whose base values are the prior mean (default: the nominal ones).
    """

    rel_std: float = 0.5
    mean: Params | None = None

    def __post_init__(self):
        if not (np.isfinite(self.rel_std) and self.rel_std > 0):
            raise ValueError(f"Prior.rel_std: expected > 0, got {self.rel_std}")


class ResidualStats(NamedTuple):
    """Torque residual statistics, residual = measured - predicted.

    Attributes:
        rms: (3,) [N m] RMS residual per screw.
        nrms: (3,) [1] rms / RMS(measured torque) per screw.
        nrms_total: [1] sqrt(sum r^2 / sum tau^2) over all screws.
        max_abs: (3,) [N m] largest |residual| per screw.
        sigma: (3,) [N m] noise std per screw, dof-corrected (sqrt(RSS_i / (N - r/3))).
    """

    rms: np.ndarray
    nrms: np.ndarray
    nrms_total: float
    max_abs: np.ndarray
    sigma: np.ndarray


def stats_of_residuals(res, tau, n_params: float) -> ResidualStats:
    """Residual statistics from residuals and measured torques.

    Args:
        res: (N, 3) [N m] residuals, measured - predicted.
        tau: (N, 3) [N m] measured torques.
        n_params: number of fitted quantities (the dof correction of ``sigma``).

    Returns:
        :class:`ResidualStats`.
    """
    res, tau = np.asarray(res), np.asarray(tau)
    n = res.shape[0]
    rms = np.sqrt(np.mean(res**2, axis=0))
    ref = np.sqrt(np.mean(tau**2, axis=0))
    return ResidualStats(
        rms=rms, nrms=rms / np.where(ref > 0, ref, np.nan),
        nrms_total=float(np.sqrt(np.sum(res**2) / np.sum(tau**2))),
        max_abs=np.max(np.abs(res), axis=0),
        sigma=np.sqrt(np.sum(res**2, axis=0) / max(n - n_params / 3.0, 1.0)))


def validated_arrays(data: IdentData):
    """Validated float64 jax arrays (q, qd, qdd, load, tau) of ``data``.

    Raises:
        ValueError: ``data`` is not an IdentData, or invalid (naming the field and sample).
    """
    if not isinstance(data, IdentData):
        raise ValueError(f"data: expected an IdentData, got {type(data).__name__}")
    data.validate()
    return tuple(jnp.asarray(getattr(data, f), dtype=jnp.float64) for f in IdentData._fields)


def residual_stats(params: Params, data: IdentData) -> ResidualStats:
    """Residual statistics of ``params`` on (for example held-out) ``data``."""
    d = validated_arrays(data)
    pred = predict_torque(params, *d[:4])
    return stats_of_residuals(np.asarray(d[4] - pred), d[4], 0)


def content_hash(data: IdentData) -> str:
    """SHA-256 of the float64 bytes of q, qd, qdd, load, tau (``"sha256:<hex>"``)."""
    h = hashlib.sha256()
    for f in IdentData._fields:
        a = np.ascontiguousarray(np.asarray(getattr(data, f), dtype=np.float64))
        h.update(f.encode())
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return "sha256:" + h.hexdigest()


@dataclass(frozen=True)
class FitResult:
    """Outcome of :func:`identify`.

    Attributes:
        method: "ls", "wls", "lm" or "adam" (the solver's ``method``).
        params: full :class:`Params` with the fitted values substituted (dependent coordinates
            at their nominal values), directly usable by the controller.
        names, units, descriptions: (K,) fitted quantities: the r base parameters (their
            combinations in words) then the Q nonlinear entries.
        theta: (K,) estimates [SI]; nominal: (K,) the same quantities at the nominal params.
        cov: (K, K) covariance; std: (K,); ci95: (K, 2) 95 % intervals; rel_std: (K,)
            std / |theta|.
        residuals: :class:`ResidualStats` on the fitted data.
        iterations: iterations (0 for closed form; 1 re-weighting counts as 1 for wls).
        code, message: :class:`IdentCode` and what happened.
        report: :class:`~ident.fit.identifiability.IdentifiabilityReport`.
        spec, solver, prior: the inputs (``solver``: :mod:`ident.fit.solvers`).
        n_samples: N; dataset_hash: content hash (or the string given to identify).
        elapsed_s: wall time of :func:`identify` [s].
        loss_history: Adam: mean-square weighted residual at every ceil(max_steps/1024)-th
            step (at most 1024 values); otherwise None.
    """

    method: str
    params: Params
    names: tuple[str, ...]
    units: tuple[str, ...]
    descriptions: tuple[str, ...]
    theta: np.ndarray
    nominal: np.ndarray
    cov: np.ndarray
    std: np.ndarray
    ci95: np.ndarray
    rel_std: np.ndarray
    residuals: ResidualStats
    iterations: int
    code: IdentCode
    message: str
    report: IdentifiabilityReport
    spec: IdentSpec
    solver: Solver
    prior: Prior | None
    n_samples: int
    dataset_hash: str
    elapsed_s: float
    loss_history: np.ndarray | None = None

    @property
    def condition_number(self) -> float:
        return self.report.condition_number

    @property
    def ok(self) -> bool:
        return self.code == IdentCode.SUCCESS

    def summary_table(self) -> str:
        """Human-readable table of the fit (SI units; torques also in N mm)."""
        rs = self.residuals
        head = [
            f"method {self.method}: {self.code.name} - {self.message}",
            f"N = {self.n_samples} samples, {len(self.names)} fitted quantities, rank "
            f"{self.report.rank} of {len(self.report.names)} linear coordinates, condition "
            f"number {self.condition_number:.3g}, iterations {self.iterations}",
            "residual RMS per screw [N mm]: " + ", ".join(f"{1e3 * x:.3f}" for x in rs.rms)
            + f"; NRMS {', '.join(f'{100 * x:.2f} %' for x in rs.nrms)}"
            f" (total {100 * rs.nrms_total:.2f} %)",
        ]
        w = max(len(n) for n in self.names)
        cols = f"{'quantity':<{w}}  {'unit':<11} {'estimate':>13} {'std':>10} {'rel std':>8}"
        cols += f" {'95 % interval':>29} {'nominal':>12}"
        rows = [cols, "-" * len(cols)]
        for k, n in enumerate(self.names):
            lo, hi = self.ci95[k]
            rows.append(
                f"{n:<{w}}  {self.units[k]:<11} {self.theta[k]:>13.6g} {self.std[k]:>10.3g}"
                f" {100 * self.rel_std[k]:>7.2f}% [{lo:>13.6g}, {hi:>13.6g}]"
                f" {self.nominal[k]:>12.6g}")
        return "\n".join(head + [""] + rows + ["", self.report.text()])
