"""Solver objects for :func:`ident.fit.driver.identify`: each holds its own settings.

``identify(data, LevenbergMarquardt(rtol=1e-10))`` instead of a method name plus a settings
bag; :data:`SOLVERS` maps the CLI's method names onto default instances.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import ClassVar

__all__ = [
    "Solver",
    "LeastSquares",
    "WeightedLeastSquares",
    "LevenbergMarquardt",
    "IterativeSolver",
    "Adam",
    "SOLVERS",
    "METHODS",
    "solver_from_name",
    "check_solver",
]

_WEIGHTS = ("per_screw", "none")
_INITS = ("nominal", "linear")
_PATHS = ("auto", "regressor", "direct")


def _positive(obj, name: str, integer: bool = False, allow_zero: bool = False) -> None:
    v = getattr(obj, name)
    kind = "an integer" if integer else "a finite number"
    ok = (isinstance(v, int) if integer else isinstance(v, (int, float)))
    ok = ok and not isinstance(v, bool) and math.isfinite(v) and (v >= 0 if allow_zero
                                                                   else v > 0)
    if not ok:
        raise ValueError(f"{type(obj).__name__}.{name}: expected {kind} "
                         f"{'>= 0' if allow_zero else '> 0'}, got {v!r}")


def _choice(obj, name: str, allowed: tuple[str, ...]) -> None:
    if getattr(obj, name) not in allowed:
        raise ValueError(f"{type(obj).__name__}.{name}: expected one of {allowed}, got "
                         f"{getattr(obj, name)!r}")


@dataclass(frozen=True, kw_only=True)
class Solver:
    """Settings every method shares (the identifiability analysis).

    Attributes:
        rank_rtol: [1] rank tolerance relative to s_max (:mod:`ident.fit.identifiability`).
        weak_rtol: [1] threshold below which a direction is reported as weakly excited.
    """

    method: ClassVar[str] = ""
    rank_rtol: float = 1e-8
    weak_rtol: float = 1e-3

    def __post_init__(self):
        if type(self) is Solver:
            raise TypeError("Solver is the base class; use LeastSquares, WeightedLeastSquares, "
                            "LevenbergMarquardt or Adam")
        _positive(self, "rank_rtol")
        _positive(self, "weak_rtol")

    def to_dict(self) -> dict:
        """Plain-JSON settings (written to exports as ``method.settings``)."""
        return dataclasses.asdict(self)


@dataclass(frozen=True, kw_only=True)
class LeastSquares(Solver):
    """Ordinary least squares on the base parameters, closed form (method ``"ls"``)."""

    method: ClassVar[str] = "ls"


@dataclass(frozen=True, kw_only=True)
class WeightedLeastSquares(Solver):
    """Least squares weighted by the per-screw noise std of an OLS fit (method ``"wls"``)."""

    method: ClassVar[str] = "wls"


@dataclass(frozen=True, kw_only=True)
class IterativeSolver(Solver):
    """Settings shared by the iterative methods.

    Attributes:
        weights: "per_screw" (1/sigma_i from the OLS residuals) or "none".
        init: start point: "nominal" or "linear" (the OLS solution, clipped > 0).
        path: model evaluation (:mod:`ident.fit.nonlinear`): "auto" ("compressed" when the
            spec has no nonlinear entries, else "direct"), "regressor" or "direct".
        compress: with path "auto" and no nonlinear entries, iterate on the QR-compressed
            rows (same objective and minimiser, cost independent of N); False keeps the (3N,)
            rows of the "regressor" path.
    """

    weights: str = "per_screw"
    init: str = "nominal"
    path: str = "auto"
    compress: bool = True

    def __post_init__(self):
        super().__post_init__()
        _choice(self, "weights", _WEIGHTS)
        _choice(self, "init", _INITS)
        _choice(self, "path", _PATHS)
        if not isinstance(self.compress, bool):
            raise ValueError(f"{type(self).__name__}.compress: expected a bool, got "
                             f"{self.compress!r}")


@dataclass(frozen=True, kw_only=True)
class LevenbergMarquardt(IterativeSolver):
    """Levenberg-Marquardt (optimistix) on the full model (method ``"lm"``).

    Attributes:
        rtol, atol: [1] Cauchy termination (:func:`ident.fit.nonlinear.fit_lm`).
        max_steps: iteration limit.
    """

    method: ClassVar[str] = "lm"
    rtol: float = 1e-8
    atol: float = 1e-6
    max_steps: int = 100

    def __post_init__(self):
        super().__post_init__()
        _positive(self, "rtol")
        _positive(self, "atol")
        _positive(self, "max_steps", integer=True)


@dataclass(frozen=True, kw_only=True)
class Adam(IterativeSolver):
    """Adam (optax) on the mean square of the weighted residuals (method ``"adam"``).

    Attributes (:func:`ident.fit.nonlinear.fit_adam`):
        learning_rate: [1] initial step in log units; half_life: [steps] of its decay.
        max_steps: iteration limit; tol: [1] relative improvement that counts as progress;
        window: [steps] without progress that count as converged; gtol: gradient-norm stop;
        divergence_factor: [1] loss above this times the initial loss counts as diverged.
    """

    method: ClassVar[str] = "adam"
    learning_rate: float = 0.02
    half_life: int = 2000
    max_steps: int = 30000
    tol: float = 1e-12
    window: int = 100
    gtol: float = 0.0
    divergence_factor: float = 1e6

    def __post_init__(self):
        super().__post_init__()
        _positive(self, "learning_rate")
        _positive(self, "half_life", integer=True)
        _positive(self, "max_steps", integer=True)
        _positive(self, "tol", allow_zero=True)
        _positive(self, "window", integer=True)
        _positive(self, "gtol", allow_zero=True)
        _positive(self, "divergence_factor")


SOLVERS = {"ls": LeastSquares(), "wls": WeightedLeastSquares(), "lm": LevenbergMarquardt(),
           "adam": Adam()}
"""Method name (``hipsim identify --method``) -> solver with default settings."""

METHODS = tuple(SOLVERS)


def solver_from_name(name: str) -> Solver:
    """The default solver of a method name from :data:`METHODS`.

    Raises:
        ValueError: unknown name (the message lists the known ones).
    """
    try:
        return SOLVERS[name]
    except (KeyError, TypeError):
        raise ValueError(f"method: expected one of {METHODS}, got {name!r}") from None


def check_solver(solver) -> Solver:
    """``solver`` itself if it is a solver object.

    Raises:
        TypeError: anything else, e.g. a method name (naming :func:`solver_from_name`).
    """
    if isinstance(solver, Solver) and type(solver) is not Solver:
        return solver
    hint = (f"; for a method name use solver_from_name({solver!r})"
            if isinstance(solver, str) else "")
    raise TypeError(f"solver: expected one of LeastSquares, WeightedLeastSquares, "
                    f"LevenbergMarquardt, Adam (ident.fit.solvers), got "
                    f"{type(solver).__name__} {solver!r}{hint}")
