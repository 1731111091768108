"""Shared fixtures: the real KITTI development data (skipped when absent), slow-test flag."""
from __future__ import annotations

from pathlib import Path

import pytest

from hybrid_vo.io.paths import shared_data_dir

SHARED_DATA = shared_data_dir()


def pytest_addoption(parser):
    parser.addoption("--runslow", action="store_true", default=False, help="run slow tests")


def pytest_configure(config):
    # Tests run on the CPU in float32 with few threads: the machine has two cores and
    # pytest-xdist runs two workers.
    import torch

    torch.set_num_threads(1)


def pytest_collection_modifyitems(config, items):
    if config.getoption("--runslow"):
        return
    skip_slow = pytest.mark.skip(reason="slow test: run with --runslow")
    for item in items:
        if "slow" in item.keywords:
            item.add_marker(skip_slow)


@pytest.fixture(scope="session")
def kitti_root() -> Path:
    """Root of the real KITTI odometry clips (../shared/data/kitti)."""
    root = SHARED_DATA / "kitti"
    if not (root / "poses").is_dir():
        pytest.skip(f"real KITTI data not found at {root} (set HYBRID_VO_SHARED_DATA)")
    return root


@pytest.fixture(scope="session")
def kitti_raw_root() -> Path:
    """Root of the KITTI raw drive (../shared/data/kitti_raw)."""
    root = SHARED_DATA / "kitti_raw"
    if not root.is_dir():
        pytest.skip(f"KITTI raw data not found at {root} (set HYBRID_VO_SHARED_DATA)")
    return root
