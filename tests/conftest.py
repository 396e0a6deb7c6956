"""Shared test fixtures."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

#: Real public captures, outside the repository (never copied into it): ../shared/data.
SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


@pytest.fixture
def shared_data() -> Path:
    """Path of the shared real-capture folder; skip (or fail with MAAIP_REQUIRE_SHARED=1) when absent."""
    if not SHARED_DATA.is_dir():
        message = f"shared data folder {SHARED_DATA} is absent"
        if os.environ.get("MAAIP_REQUIRE_SHARED") == "1":
            pytest.fail(message)
        pytest.skip(message)
    return SHARED_DATA
