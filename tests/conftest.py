"""Test configuration: float64 everywhere, a seeded key, warnings are errors (pyproject)."""

import os

import jax
import pytest

import ident  # before any test computes: hipsim's JAX settings (ident.core.runtime)

# the hipsim commands called in-process keep no compilation cache (tests are hermetic)
os.environ.setdefault("HIPSIM_COMPILE_CACHE", "off")


@pytest.fixture
def key():
    return jax.random.PRNGKey(0)


@pytest.fixture(scope="session")
def params():
    return ident.default_params()


@pytest.fixture(scope="session")
def iso():
    return ident.iso14242_walking()
