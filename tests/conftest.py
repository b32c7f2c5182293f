"""Shared test fixtures: repository paths and the real data beside the project."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def shared_data_root() -> Path:
    """The real datasets: $DESCLOC_DATA_ROOT, or ../shared/data beside the repository."""
    env = os.environ.get("DESCLOC_DATA_ROOT")
    return Path(env) if env else (REPO.parent / "shared" / "data")


@pytest.fixture(scope="session")
def repo() -> Path:
    return REPO


@pytest.fixture(scope="session")
def data_root() -> Path:
    root = shared_data_root()
    if not root.is_dir():
        pytest.skip(f"real data not found at {root}: the real datasets live in ../shared/data")
    return root
