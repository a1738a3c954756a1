"""Shared test fixtures: the repository root, the reference data directory, a quiet Warp."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
import warp as wp

REPO = Path(__file__).resolve().parent.parent

wp.config.quiet = True


@pytest.fixture(scope="session")
def repo_root() -> Path:
    return REPO


@pytest.fixture(scope="session")
def shared_dir() -> Path:
    """Reference data (only the URDF comparison reads it): $CSD_TEST_SHARED, default <repo>/../shared."""
    return Path(os.environ.get("CSD_TEST_SHARED", REPO.parent / "shared"))
