"""Acceptance on the rendered synthetic hallway: 60 s, >= 40 m, five MEMS IMUs, 20 Hz camera.

One run (the virtual IMU) keeps the suite fast; it is also the clean run of the vision-health
checks. The side-by-side over seeds, the blackout and the timing are in bench/vio.py.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from vimu.datasets.synth.sequence import SynthConfig, synthesize
from vimu.eval.metrics import evaluate
from vimu.eval.trajectory import to_evo
from vimu.fusion.array import UnobservableWarning
from vimu.vio.config import resolve
from vimu.vio.health import VisionHealthWarning
from vimu.vio.imu_source import VirtualImu
from vimu.vio.pipeline import run_vio

pytestmark = pytest.mark.acceptance


def test_virtual_imu_vio_within_half_a_percent_of_the_path():
    seq = synthesize(SynthConfig(preset="hallway", duration_s=60.0, seed=3, camera_rate_hz=20.0)).sequence
    # `vimu run`'s defaults, as a user gets them.
    config = resolve({"dataset": {"path": "synthetic"}, "imu_source": {"virtual": ["imu1", "imu2"]}})
    with pytest.warns(UnobservableWarning, match="angular acceleration about axis"):  # a flat array
        source = VirtualImu.from_sequence(seq, ["imu1", "imu2", "imu3", "imu4", "imu5"], "calibration")
    with warnings.catch_warnings():
        warnings.simplefilter("error", VisionHealthWarning)  # a clean run: no vision-health warning
        result = run_vio(seq, source, progress=False, **config.vio_kwargs())
    gt, est = to_evo(seq.ground_truth), to_evo(result.trajectory)
    m = evaluate(gt, est, label="virtual", alignment="se3").metrics
    assert m.gt_path_length_m >= 40.0
    assert m.n_matched == len(result.trajectory) > 150
    assert m.ate_rmse_pct_of_path <= 0.5, m.ape_trans_m
    assert result.stats["smoother_resets"] == 0
    assert result.stats["zero_velocity_keyframes"] >= 1  # the still start (1 s of it initializes)
    # Vision health of a clean run (the blacked-out one is in test_vio_health.py).
    v = result.vision
    assert v.status == "vio" and v.smoother_resets == 0 and v.reinitializations == 0
    assert v.visual_fraction >= 0.85 and v.imu_only_fraction <= 0.1 and v.landmarks_median >= 30


def test_moving_start_is_detected_from_the_images():
    """Cruising at constant speed the IMU is as quiet as at rest; the window's images are not."""
    seq = synthesize(SynthConfig(preset="hallway", duration_s=14.0, seed=1)).sequence
    with pytest.warns(UnobservableWarning, match="angular acceleration about axis"):  # a flat array
        source = VirtualImu.from_sequence(seq, ["imu1", "imu2", "imu3"], "calibration")
    # pytest.warns re-emits the warnings it did not match: the vision-health one lands here.
    with warnings.catch_warnings(record=True) as rest:
        warnings.simplefilter("always")
        with pytest.warns(UserWarning, match="moves during initialization"):
            result = run_vio(seq, source, start_s=6.0, duration_s=3.0, progress=False)
    health_warned = any(issubclass(w.category, VisionHealthWarning) for w in rest)
    assert health_warned == (result.vision.status != "vio")  # warned exactly when not VIO throughout
    assert not result.init["stationary"] and result.init["window_image_flow_px"] > 10.0
    assert result.init["method"] == "visual-inertial"  # the alignment, not the loose fallback
    assert np.linalg.norm(result.init["gyro_bias"]) > 0.01  # estimated while moving (true |b| ≈ 0.023 rad/s)
    assert len(result.trajectory) > 5
    # Keyframes a frame apart on a quiet virtual IMU: Cholesky once declared the first window
    # indeterminate and, before QR took over after a reset, every window after it (46 resets
    # and 46 re-initializations counted for the same failures in 3 s).
    assert result.vision.smoother_resets <= 1
    assert result.vision.reinitializations == 0
    assert result.vision.visual_fraction >= 0.9
