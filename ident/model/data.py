"""Locating the shipped data in ``datasets/``, from a checkout or from an installed wheel.

In a checkout (or an editable install) the folder ``datasets/`` sits beside ``ident/``. A
regular install maps the same folder to the data-only package ``hipsim_datasets``.
"""

from __future__ import annotations

import importlib.resources
from pathlib import Path

__all__ = ["dataset_dir", "dataset_path"]


def dataset_dir() -> Path:
    """The folder that holds the shipped datasets."""
    here = Path(__file__).resolve().parents[2] / "datasets"
    if here.is_dir():
        return here
    try:
        return Path(str(importlib.resources.files("hipsim_datasets")))
    except ModuleNotFoundError:  # pragma: no cover - broken install
        raise FileNotFoundError(
            "hipsim's shipped datasets are missing: neither ./datasets beside the ident package "
            "nor the installed 'hipsim_datasets' package was found; reinstall hipsim"
        ) from None


def dataset_path(name: str) -> Path:
    """Path of a shipped dataset file; raises FileNotFoundError naming what is there."""
    p = dataset_dir() / name
    if not p.exists():
        have = sorted(x.name for x in dataset_dir().iterdir())
        raise FileNotFoundError(
            f"shipped dataset {name!r} not found in {dataset_dir()}; have {have}")
    return p
