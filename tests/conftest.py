"""Shared fixtures. Real-data tests read $GEOVO_DATA (default ../shared/data).

A missing data folder skips the test on a user's machine but fails it when
CI=true, so CI can never pass by skipping.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]


def data_root() -> Path:
    return Path(os.environ.get("GEOVO_DATA", REPO.parent / "shared" / "data")).resolve()


def require_data(*parts: str) -> Path:
    """Path to a real-data folder/file, or skip (fail under CI=true) when it is missing."""
    p = data_root().joinpath(*parts)
    if not p.exists():
        msg = f"real data missing: {p} (set GEOVO_DATA)"
        if os.environ.get("CI", "").lower() in ("1", "true", "yes"):
            pytest.fail(msg)
        pytest.skip(msg)
    return p


@pytest.fixture
def fer_bumble() -> Path:
    return require_data("fer-bumble")


@pytest.fixture
def kitti06() -> Path:
    return require_data("kitti-odometry", "06")


@pytest.fixture
def euroc_v101() -> Path:
    return require_data("euroc", "V1_01_easy_head")


@pytest.fixture
def calib_data() -> Path:
    return require_data("calibration")


@pytest.fixture
def kitti_raw() -> Path:
    """The KITTI raw date folder 2011_09_26 (drive 0001 sync, OXTS, three calibration files)."""
    return require_data("kitti-raw", "2011_09_26")
