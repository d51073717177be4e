"""Shared fixtures. Real-data tests use ../shared/data: in CI (CI=true) it must be there,
so a missing folder fails the run instead of skipping it; elsewhere those tests skip."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"


def _shared(sub: str) -> Path:
    path = SHARED_DATA / sub
    if not path.exists():
        if os.environ.get("CI"):
            pytest.fail(f"CI must provide the real data at {path}")
        pytest.skip(f"real data not present at {path} (only CI and developers have ../shared)")
    return path


@pytest.fixture(scope="session")
def magpie_dir() -> Path:
    """../shared/data/magpie: the paper's five-IMU drives and Kalibr calibration."""
    return _shared("magpie")


@pytest.fixture(scope="session")
def euroc_dir() -> Path:
    """../shared/data/euroc_v101_micro: EuRoC V1_01 excerpt (ASL layout)."""
    return _shared("euroc_v101_micro")


@pytest.fixture(scope="session")
def hallway_20s():
    """The 20 s rendered hallway (seed 0: 2 s still, 2 s accelerating, then cruising) and its
    five-IMU virtual source, built once for the acceptance tests that start VIO on it."""
    import warnings

    from vimu.datasets.synth.sequence import SynthConfig, synthesize
    from vimu.vio.imu_source import VirtualImu

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the virtual IMU's unobservable-axis notice
        syn = synthesize(SynthConfig(preset="hallway", duration_s=20.0, seed=0))
        source = VirtualImu.from_sequence(
            syn.sequence, ["imu1", "imu2", "imu3", "imu4", "imu5"], "calibration"
        )
    return syn, source
