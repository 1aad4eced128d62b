"""Shared fixtures: the real flight logs in ``<repo root>/../shared/data``.

The logs are not vendored (the Crazyflie data has no licence); tests that need
them skip with a reason when the folder is absent.
"""

from __future__ import annotations

from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
DATA_DIR = (REPO_ROOT / ".." / "shared" / "data").resolve()
CRAZYFLIE_DIR = DATA_DIR / "crazyflie" / "brushed"
PX4_DIR = DATA_DIR / "px4"


def _files(folder: Path, pattern: str) -> list[Path]:
    return sorted(folder.glob(pattern)) if folder.is_dir() else []


CRAZYFLIE_FILES = _files(CRAZYFLIE_DIR, "jana*")
ULOG_FILES = _files(PX4_DIR, "*.ulg")


@pytest.fixture(scope="session")
def data_dir() -> Path:
    """``<repo root>/../shared/data``; skips the test when it is absent."""
    if not DATA_DIR.is_dir():
        pytest.skip(f"real flight logs not found at {DATA_DIR}")
    return DATA_DIR


@pytest.fixture(scope="session")
def crazyflie_files() -> list[Path]:
    """The Crazyflie uSD-deck flights; skips when absent."""
    if not CRAZYFLIE_FILES:
        pytest.skip(f"Crazyflie logs not found in {CRAZYFLIE_DIR}")
    return CRAZYFLIE_FILES


@pytest.fixture(scope="session")
def crazyflie_small() -> Path:
    """The smallest Crazyflie flight (for corruption tests); skips when absent."""
    if not CRAZYFLIE_FILES:
        pytest.skip(f"Crazyflie logs not found in {CRAZYFLIE_DIR}")
    return min(CRAZYFLIE_FILES, key=lambda p: p.stat().st_size)


@pytest.fixture(scope="session")
def ulog_files() -> list[Path]:
    """The PX4 ULog files; skips when absent."""
    if not ULOG_FILES:
        pytest.skip(f"PX4 ULog files not found in {PX4_DIR}")
    return ULOG_FILES
