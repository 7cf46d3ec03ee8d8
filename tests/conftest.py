"""Shared fixtures: the real third-party data in ../shared/data/real (skipped when absent)."""

from __future__ import annotations

from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
REAL_DATA = REPO.parent / "shared" / "data" / "real"


def real_path(*parts: str) -> Path:
    """Path under ../shared/data/real; skips the calling test with a reason when it is absent."""
    p = REAL_DATA.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"real data not available: {p} (a user's clone has no ../shared/data/real)")
    return p


@pytest.fixture
def real_data() -> Path:
    return real_path()
