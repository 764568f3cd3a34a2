"""The inputs of identification: gait motion, load and measured motor torque, sample-aligned.

``IdentData`` is what the signal processing (``ident.workflow.signal.ident_data_from_log``)
produces and what the estimators consume. Every field holds the same samples in the same
order; the samples need not be uniformly spaced after ``concatenate`` (several runs) or
``subsample``, and the estimators must not assume they are.

Fields (SI, float64, numpy or jax arrays):

===========  =======  ==========  ===============================================================
field        shape    unit        meaning
===========  =======  ==========  ===============================================================
``q``        (N, 3)   rad         gait angles (FE, AA, IER), the project's convention
``qd``       (N, 3)   rad/s       gait angle rates dq/dt
``qdd``      (N, 3)   rad/s^2     gait angle accelerations d^2q/dt^2
``load``     (N,)     N           axial hip load F_e (eq. 16), the same on both hip joints
``tau``      (N, 3)   N m         measured motor torque per screw, physical sign (eq. 13)
===========  =======  ==========  ===============================================================
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

__all__ = ["IdentData"]

_SHAPES = {"q": 3, "qd": 3, "qdd": 3, "load": None, "tau": 3}


class IdentData(NamedTuple):
    """Sample-aligned identification data (see the module docstring for the field table).

    Attributes:
        q: (N, 3) [rad] gait angles (FE, AA, IER).
        qd: (N, 3) [rad/s] gait angle rates.
        qdd: (N, 3) [rad/s^2] gait angle accelerations.
        load: (N,) [N] axial hip load.
        tau: (N, 3) [N m] measured motor torques, physical sign.
    """

    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    load: np.ndarray
    tau: np.ndarray

    @property
    def n_samples(self) -> int:
        """Number of samples N."""
        return int(np.shape(self.q)[0])

    def validate(self) -> IdentData:
        """Check shapes, dtypes and finiteness; return ``self`` so calls can be chained.

        Returns:
            ``self``, unchanged.

        Raises:
            ValueError: naming the field (and, for non-finite values, the first bad sample and
                column) when a field is not a real array of the expected shape, when the
                fields disagree on N, when N is 0, or when a value is NaN or infinite.
        """
        n = None
        for name, k in _SHAPES.items():
            arr = np.asarray(getattr(self, name))
            want = "(N,)" if k is None else f"(N, {k})"
            if not np.issubdtype(arr.dtype, np.floating) and not np.issubdtype(
                arr.dtype, np.integer
            ):
                raise ValueError(f"IdentData.{name}: expected a real array, got dtype {arr.dtype}")
            ok_shape = arr.ndim == 1 if k is None else (arr.ndim == 2 and arr.shape[1] == k)
            if not ok_shape:
                raise ValueError(f"IdentData.{name}: expected shape {want}, got {arr.shape}")
            if n is None:
                n = arr.shape[0]
            elif arr.shape[0] != n:
                raise ValueError(
                    f"IdentData.{name}: has {arr.shape[0]} samples but IdentData.q has {n}; "
                    "all fields must be sample-aligned"
                )
            bad = ~np.isfinite(arr)
            if bad.any():
                idx = np.argwhere(bad)[0]
                where = f"sample {idx[0]}" + ("" if k is None else f", column {idx[1]}")
                raise ValueError(
                    f"IdentData.{name}: non-finite value {float(arr[tuple(idx)])!r} at {where} "
                    f"({int(bad.sum())} non-finite values in total)"
                )
        if n == 0:
            raise ValueError("IdentData: no samples (N = 0)")
        return self

    @staticmethod
    def concatenate(parts: Sequence[IdentData]) -> IdentData:
        """Join several data sets (for example several runs) sample-wise.

        Args:
            parts: non-empty sequence of ``IdentData``; each is validated first.

        Returns:
            ``IdentData`` with N = sum of the parts' N, fields as float64 numpy arrays.

        Raises:
            ValueError: if ``parts`` is empty, or (naming the part) if a part is invalid.
        """
        parts = list(parts)
        if not parts:
            raise ValueError("IdentData.concatenate: got an empty list")
        for i, part in enumerate(parts):
            if not isinstance(part, IdentData):
                raise ValueError(f"IdentData.concatenate: part {i} is {type(part).__name__}")
            try:
                part.validate()
            except ValueError as err:
                raise ValueError(f"IdentData.concatenate: part {i}: {err}") from None
        return IdentData(
            *(
                np.concatenate([np.asarray(getattr(p, f), dtype=np.float64) for p in parts])
                for f in IdentData._fields
            )
        )

    def subsample(self, step: int, offset: int = 0) -> IdentData:
        """Keep every ``step``-th sample from ``offset`` on (no anti-alias filter).

        Args:
            step: positive integer stride.
            offset: first kept sample, 0 <= offset < step.

        Returns:
            ``IdentData`` with samples offset, offset + step, ...

        Raises:
            ValueError: if ``step`` < 1 or ``offset`` is outside [0, step).
        """
        if int(step) != step or step < 1:
            raise ValueError(f"IdentData.subsample: step must be a positive integer, got {step!r}")
        if int(offset) != offset or not 0 <= offset < step:
            raise ValueError(f"IdentData.subsample: offset must be in [0, {step}), got {offset!r}")
        sl = slice(int(offset), None, int(step))
        return IdentData(*(getattr(self, f)[sl] for f in IdentData._fields))

    def slice(self, start: int, stop: int) -> IdentData:
        """Samples ``start:stop`` (Python slice semantics) of every field."""
        return IdentData(*(getattr(self, f)[start:stop] for f in IdentData._fields))

    def select(self, mask) -> IdentData:
        """The samples where the boolean (N,) ``mask`` is true, as NumPy arrays."""
        mask = np.asarray(mask)
        if mask.dtype != bool or mask.shape != (self.n_samples,):
            raise ValueError(f"IdentData.select: expected a boolean mask of shape "
                             f"({self.n_samples},), got {mask.dtype} {mask.shape}")
        return IdentData(*(np.asarray(getattr(self, f))[mask] for f in IdentData._fields))
