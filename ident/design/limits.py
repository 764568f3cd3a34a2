"""The rig's limits for an identification run, as one documented, checked config.

:class:`RigLimits` holds every limit an excitation trajectory must respect (docs/excitation.md,
"Limits"). The defaults are the rig's values where the paper or the true rig give them (the
3.8 N m peak motor torque of ``ctrl.rig.true_rig.default_plant_config``, the 300-3000 N load
range of ISO 14242-1, the singularity margins of :mod:`ident.model.workspace`) and stated
assumptions elsewhere (the paper gives no slider stroke, speed or acceleration limit and no
gait-angle range of the machine; the values below contain the ISO walking cycle with margin
and follow from the 400 W servo's rated speed).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from ident.core.errors import HipsimInputError
from ident.model.workspace import DEFAULT_A_MARGIN, DEFAULT_B_MARGIN

__all__ = ["RigLimits", "LimitsError", "DesignInputError"]

_DEG = math.pi / 180.0


class LimitsError(HipsimInputError):
    """Limits that are malformed or that no trajectory can meet (the message says which)."""


class DesignInputError(HipsimInputError):
    """A design option out of range (period, harmonics, cycles, grid, starts)."""


@dataclass(frozen=True)
class RigLimits:
    """Limits of the rig for an excitation trajectory (SI; host floats, static).

    Attributes:
        fe_range, aa_range, ier_range: (lo, hi) [rad] allowed gait angles FE, AA, IER.
            Default FE -25..30 deg, AA -10..10 deg, IER -15..10 deg (ASSUMED: the machine's
            range is not published; it contains ISO 14242-1 walking, -18..25, -4..7,
            -10..2 deg, with 3-8 deg of margin).
        stroke: [m] allowed slider travel either side of its home position L(q = 0), on both
            platforms. Default 0.07 m (ASSUMED; ISO walking uses -58..+51 mm).
        slider_speed: [m/s] max |dL/dt| of every slider. Default 0.5 m/s = the 400 W servo's
            rated 3000 rpm (314 rad/s) on the 10 mm lead (ISO walking: 0.37 m/s).
        slider_accel: [m/s^2] max |d^2L/dt^2| of every slider. Default 10 m/s^2 (ASSUMED;
            ISO walking: 4.3 m/s^2).
        torque_peak: [N m] the motor's peak torque (3.8 N m, ``PlantConfig.torque_limit``).
        torque_fraction: [1] share of ``torque_peak`` the feedforward torque (inverse
            dynamics of the true rig, its friction included) may use; the rest is the
            collection PD's headroom for tracking errors. Default 0.8 (3.04 N m).
        a_margin: [1] min e_ji . e_i of every lever (J_a singularity margin), both
            platforms. Default :data:`ident.model.workspace.DEFAULT_A_MARGIN`.
        b_margin: [1] min |det J_b| / (e^2 l) (J_b singularity margin), both platforms.
            Default :data:`ident.model.workspace.DEFAULT_B_MARGIN`.
        radicand_margin: [m^2] min l^2 - d^2 of eq. 2 (distance from the workspace
            boundary). Default 1e-3 m^2.
        load_range: (lo, hi) [N] axial load of the hydraulic system: 300-3000 N (ISO 14242-1).
        load_rate: [N/s] max |dF/dt|. Default 8e4 N/s (ISO walking reaches 6.3e4 N/s).
        load_bandwidth_hz: [Hz] highest load harmonic the hydraulic loop follows: 1 / (2 pi
            0.015 s) = 10.6 Hz for the true rig's 15 ms lag, default 10 Hz.
        min_screw_speed: [rad/s] samples with a screw slower than this are left out of the
            fit (``PrepConfig.min_screw_speed``, 10 rad/s); the design counts information only
            where every screw is faster (a smooth gate of width ``gate_width``).
        gate_width: [rad/s] width of that smooth gate (logistic), default 1 rad/s.
        safety: [1] the optimiser enforces every limit tightened by this fraction of its
            size, so that the design stays feasible between the grid points. Default 0.03.
    """

    fe_range: tuple[float, float] = (-25 * _DEG, 30 * _DEG)
    aa_range: tuple[float, float] = (-10 * _DEG, 10 * _DEG)
    ier_range: tuple[float, float] = (-15 * _DEG, 10 * _DEG)
    stroke: float = 0.07
    slider_speed: float = 0.5
    slider_accel: float = 10.0
    torque_peak: float = 3.8
    torque_fraction: float = 0.8
    a_margin: float = DEFAULT_A_MARGIN
    b_margin: float = DEFAULT_B_MARGIN
    radicand_margin: float = 1e-3
    load_range: tuple[float, float] = (300.0, 3000.0)
    load_rate: float = 8e4
    load_bandwidth_hz: float = 10.0
    min_screw_speed: float = 10.0
    gate_width: float = 1.0
    safety: float = 0.03

    def __post_init__(self):
        for name in ("fe_range", "aa_range", "ier_range", "load_range"):
            v = getattr(self, name)
            try:
                lo, hi = (float(x) for x in v)
            except (TypeError, ValueError):
                raise LimitsError(f"RigLimits.{name}: expected a (lo, hi) pair of numbers, "
                                  f"got {v!r}") from None
            if not (math.isfinite(lo) and math.isfinite(hi)):
                raise LimitsError(f"RigLimits.{name}: expected finite bounds, got {v!r}")
            if not lo < hi:
                raise LimitsError(f"RigLimits.{name}: empty range ({lo:g}, {hi:g}); no "
                                  "trajectory can meet it (expected lo < hi)")
            object.__setattr__(self, name, (lo, hi))
        positive = ("stroke", "slider_speed", "slider_accel", "torque_peak", "load_rate",
                    "load_bandwidth_hz", "gate_width")
        for name in positive:
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not (
                    math.isfinite(v) and v > 0):
                raise LimitsError(f"RigLimits.{name}: expected a finite number > 0, got {v!r}")
            object.__setattr__(self, name, float(v))
        for name, lo, hi in (("torque_fraction", 0.0, 1.0), ("safety", 0.0, 0.5)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not (
                    math.isfinite(v) and lo < v <= hi if name == "torque_fraction"
                    else math.isfinite(v) and lo <= v < hi):
                raise LimitsError(f"RigLimits.{name}: expected a number in "
                                  f"{'(0, 1]' if name == 'torque_fraction' else '[0, 0.5)'}, "
                                  f"got {v!r}")
            object.__setattr__(self, name, float(v))
        for name in ("a_margin", "b_margin", "radicand_margin", "min_screw_speed"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not (
                    math.isfinite(v) and v >= 0):
                raise LimitsError(f"RigLimits.{name}: expected a finite number >= 0, got {v!r}")
            object.__setattr__(self, name, float(v))
        if self.a_margin >= 1:
            raise LimitsError(f"RigLimits.a_margin: {self.a_margin:g} >= 1 would need every "
                              "lever exactly vertical; no trajectory can meet it")
        if self.load_range[0] < 0:
            raise LimitsError(f"RigLimits.load_range: the hydraulic cylinder only pushes, got a "
                              f"lower bound of {self.load_range[0]:g} N")

    @property
    def angle_ranges(self) -> np.ndarray:
        """(3, 2) [rad] (lo, hi) of FE, AA, IER."""
        return np.array([self.fe_range, self.aa_range, self.ier_range], dtype=np.float64)

    @property
    def torque_limit(self) -> float:
        """[N m] the feedforward torque bound, ``torque_fraction * torque_peak``."""
        return self.torque_fraction * self.torque_peak

    def replace(self, **changes) -> RigLimits:
        """A copy with some limits changed (checked again)."""
        unknown = sorted(set(changes) - {f.name for f in dataclasses.fields(self)})
        if unknown:
            raise LimitsError(f"RigLimits: unknown field(s) {unknown}")
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        """Plain JSON (SI; ranges as 2-lists)."""
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            out[f.name] = list(v) if isinstance(v, tuple) else v
        return out

    @classmethod
    def from_dict(cls, d) -> RigLimits:
        """The inverse of :meth:`to_dict` (unknown keys are an error)."""
        if not isinstance(d, dict):
            raise LimitsError(f"RigLimits.from_dict: expected a dict, got {type(d).__name__}")
        unknown = sorted(set(d) - {f.name for f in dataclasses.fields(cls)})
        if unknown:
            raise LimitsError(f"RigLimits.from_dict: unknown key(s) {unknown}")
        return cls(**{k: tuple(v) if isinstance(v, list) else v for k, v in d.items()})
