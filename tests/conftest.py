"""Shared fixtures: the SimpleFlight vehicle, the released policy bundle, paths to reference data."""

from pathlib import Path

import pytest
import torch

from sfdeploy.paths import DEFAULT_POLICY, DEFAULT_VEHICLE, REPO_ROOT, SIMPLEFLIGHT_CHECKPOINT

REFERENCE = REPO_ROOT.parent / "shared" / "reference"

torch.set_num_threads(1)


@pytest.fixture(scope="session")
def vehicle():
    from sfdeploy.vehicle import load_vehicle

    return load_vehicle(DEFAULT_VEHICLE)


@pytest.fixture(scope="session")
def released_policy():
    from sfdeploy.policy import load_policy

    return load_policy(DEFAULT_POLICY)


@pytest.fixture(scope="session")
def simpleflight_checkpoint() -> Path:
    if not SIMPLEFLIGHT_CHECKPOINT.is_file():
        pytest.skip("reference SimpleFlight checkpoint not present")
    return SIMPLEFLIGHT_CHECKPOINT


@pytest.fixture(scope="session")
def reference_dir() -> Path:
    return REFERENCE
