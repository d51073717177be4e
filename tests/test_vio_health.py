"""Vision health: a run says how much of it the camera supported, and never passes IMU-only
output off as VIO (status, warning, run.json's `vision` block, `vimu run --strict`). The clean
run's health is asserted on the 60 s hallway run (test_vio_hallway.py)."""

from __future__ import annotations

import numpy as np
import pytest

from vimu.datasets.synth.sequence import SynthConfig, synthesize
from vimu.fusion.array import UnobservableWarning
from vimu.vio.config import resolve
from vimu.vio.health import VisionHealth, VisionHealthWarning
from vimu.vio.imu_source import VirtualImu
from vimu.vio.pipeline import run_vio


def _health(factors, still=None, dt_s=0.25, **kw) -> VisionHealth:
    n = len(factors)
    t = (np.arange(n) * dt_s * 1e9).astype(np.int64)
    still = np.zeros(n, bool) if still is None else np.asarray(still)
    return VisionHealth.from_keyframes(t, np.asarray(factors), still, np.full(n, 50), 0, 0, **kw)


def test_status_from_keyframe_records():
    assert _health([30] * 100).status == "vio"
    # 2 s with no factors among 25 s: 8% IMU-only, but one stretch longer than 2 s.
    gap = _health([30] * 40 + [0] * 9 + [30] * 51)
    assert gap.status == "degraded" and gap.longest_imu_only_s == pytest.approx(2.5)
    assert gap.imu_only_fraction == pytest.approx(0.09)
    assert _health([30] * 70 + [0] * 30).status == "degraded"  # 30 % IMU-only
    assert _health([30] * 40 + [5] * 60).status == "imu_only"  # few factors count as none
    # A still start has no parallax and no landmarks; its zero-velocity keyframes are supported.
    still = _health([0] * 10 + [30] * 90, still=[True] * 10 + [False] * 90)
    assert still.status == "vio" and still.visual_fraction == pytest.approx(0.9)
    resets = VisionHealth.from_keyframes(
        np.arange(4) * 10**8, np.full(4, 30), np.zeros(4, bool), np.ones(4), 0, 1
    )
    assert resets.status == "degraded"
    assert VisionHealth.from_dict(gap.to_dict()) == gap


@pytest.fixture(scope="module")
def hallway():
    seq = synthesize(SynthConfig(preset="hallway", duration_s=24.0, seed=0)).sequence
    with pytest.warns(UnobservableWarning):  # a flat array
        source = VirtualImu.from_sequence(seq, ["imu1", "imu2", "imu3", "imu4", "imu5"], "calibration")
    return seq, source, resolve({"dataset": {"path": "-"}, "imu_source": {"virtual": ["imu1", "imu2"]}})


@pytest.mark.slow
def test_camera_blacked_out_for_10_s_is_degraded_and_warns(hallway):
    seq, source, config = hallway
    t = seq.cameras["cam0"].t_ns
    dark = (t >= t[0] + 8 * 10**9) & (t < t[0] + 18 * 10**9)

    def black(i, image):
        return np.zeros_like(image) if dark[i] else image

    with pytest.warns(VisionHealthWarning, match="degraded"):
        result = run_vio(seq, source, progress=False, image_filter=black, **config.vio_kwargs())
    v = result.vision
    assert v.status == "degraded" and 9.5 <= v.longest_imu_only_s <= 12.0
    assert 0.2 < v.imu_only_fraction < 0.5
    assert v.landmarks_min == 0  # the window emptied in the dark
    assert v.reinitializations >= 1 and v.smoother_resets == 0
    # The camera came back: the keyframes 2 s after the blackout have visual factors again.
    kf = result.keyframes
    after = kf["t_ns"] >= t[0] + 20 * 10**9
    assert after.sum() >= 5 and np.mean(kf["factors"][after] >= 10) >= 0.8
