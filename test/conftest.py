"""Shared fixtures: the repo's parameter file, loaded and validated once."""

from __future__ import annotations

from pathlib import Path

import pytest

from hydro_bringup.setups import Setup, load_setup

REPO = Path(__file__).resolve().parents[1]
PARAMS = REPO / "config" / "rig.yaml"


@pytest.fixture(scope="session")
def setup() -> Setup:
    return load_setup(PARAMS)


@pytest.fixture(scope="session")
def nominal(setup: Setup):
    return setup.nominal


@pytest.fixture(scope="session")
def plant_params(setup: Setup):
    return setup.plant


@pytest.fixture(scope="session")
def chain(setup: Setup):
    return setup.chain
