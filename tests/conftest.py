"""Shared fixtures: the third-party assets in ../shared/assets, used in place."""

from __future__ import annotations

from pathlib import Path

import pytest

ASSETS = Path(__file__).resolve().parents[1].parent / "shared" / "assets"


@pytest.fixture(scope="session")
def assets() -> Path:
    """The shared asset folder; tests that need it skip only when it is absent."""
    if not ASSETS.is_dir():
        pytest.skip(f"{ASSETS} is absent: the real glTF/BVH assets live beside the repository in CI")
    return ASSETS


@pytest.fixture
def out_dir(tmp_path: Path) -> Path:
    """A folder for files a test writes (renders, screenshots) so they can be looked at."""
    d = tmp_path / "out"
    d.mkdir()
    return d
