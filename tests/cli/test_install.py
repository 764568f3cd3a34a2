"""Packaging: the shipped data is found and declared as package data (no pip install here)."""

import fnmatch
import tomllib
from pathlib import Path

import pytest

from ident.model.data import dataset_dir, dataset_path

ROOT = Path(__file__).resolve().parents[2]


def test_shipped_data_is_found():
    p = dataset_path("iso14242_walking.csv")
    assert p.is_file()
    assert p.read_text().splitlines()[0] == "phase,fe_deg,aa_deg,ier_deg,load_n"
    assert dataset_path("iso14242_walking_leeds_swing70N.csv").is_file()
    with pytest.raises(FileNotFoundError, match="iso14242_walking.csv"):  # lists what is there
        dataset_path("no_such_file.csv")


def test_package_data_lists_the_csv_files():
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())
    setup = cfg["tool"]["setuptools"]
    assert "hipsim_datasets" in setup["packages"]
    assert setup["package-dir"]["hipsim_datasets"] == "datasets"
    globs = setup["package-data"]["hipsim_datasets"]
    data = ROOT / "datasets"
    files = [p.relative_to(data).as_posix() for p in data.rglob("*") if p.is_file()]
    csvs = [f for f in files if f.endswith(".csv")]
    assert csvs, "no CSV in datasets/"
    assert dataset_dir().resolve() == data.resolve()
    missing = [f for f in files if not any(fnmatch.fnmatch(f, g) for g in globs)
               and not f.startswith("__pycache__")]
    assert not missing, f"files in datasets/ not covered by package-data {globs}: {missing}"


def test_every_package_is_declared():
    """A package missing from ``[tool.setuptools] packages`` works in the editable install and
    is absent from a wheel; list every folder with an ``__init__.py``."""
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())
    declared = set(cfg["tool"]["setuptools"]["packages"]) - {"hipsim_datasets"}
    found = {".".join(p.parent.relative_to(ROOT).parts)
             for top in ("ident", "ctrl", "experiments")
             for p in (ROOT / top).rglob("__init__.py")}
    assert found == declared, f"undeclared: {sorted(found - declared)}, "\
                              f"declared but absent: {sorted(declared - found)}"
