"""Frames decoded ahead on a thread, or on the caller's (depth 0): order, bounded look-ahead,
errors, early stop, the environment's default."""

from __future__ import annotations

import threading
import time

import cv2
import numpy as np
import pytest

from vimu.core.errors import VimuError
from vimu.datasets.euroc import PngFolderLoader
from vimu.vio.prefetch import DECODE_AHEAD_ENV, DEFAULT_DEPTH, SkipFrame, default_depth, prefetch


def test_frames_come_in_the_order_asked_with_bounded_look_ahead():
    rng = np.random.default_rng(0)
    delays = rng.uniform(0, 0.004, 40)  # uneven decode times
    loaded: list[int] = []

    def load(i: int) -> np.ndarray:
        time.sleep(delays[i])
        loaded.append(i)
        return np.full((2, 2), i, np.uint8)

    order = [5, 3, 9, 0, *range(10, 40)]
    seen = []
    for i, image, seconds in prefetch(load, order, depth=3):
        # Decoded but not consumed: the frame in hand, the queue (depth), one waiting to enter.
        assert len(loaded) - len(seen) <= 1 + 3 + 1
        assert int(image[0, 0]) == i and seconds >= 0
        seen.append(i)
        time.sleep(0.002)
    assert seen == order and loaded == order


@pytest.mark.parametrize("depth", [0, 4])
def test_decode_error_names_the_file_after_the_frames_before_it(tmp_path, depth):
    paths = []
    for k in range(4):
        path = tmp_path / f"{k}.jpg"
        cv2.imwrite(str(path), np.full((48, 64), 40 * k, np.uint8))
        paths.append(path)
    paths[2].write_bytes(b"\xff\xd8 not a jpeg")
    got = []
    with pytest.raises(VimuError) as bad:
        for i, image, _ in prefetch(PngFolderLoader(paths), range(4), depth=depth):
            got.append((i, image.shape))
    assert got == [(0, (48, 64)), (1, (48, 64))]
    assert "2.jpg" in str(bad.value) and "cannot decode" in str(bad.value)


@pytest.mark.parametrize("depth", [0, 4])
def test_other_loader_errors_become_a_vimu_error_naming_the_frame(depth):
    def load(i: int) -> np.ndarray:
        if i == 1:
            raise OSError("disk gone")
        return np.zeros((2, 2), np.uint8)

    with pytest.raises(VimuError) as bad:
        list(prefetch(load, range(3), depth=depth, source="cam0"))
    assert "frame 1" in str(bad.value) and "disk gone" in str(bad.value) and "cam0" in str(bad.value)


def test_stopping_early_ends_the_thread():
    before = threading.active_count()
    stream = prefetch(lambda i: np.zeros((2, 2), np.uint8), range(10_000), depth=2)
    for i, _, _ in stream:
        if i == 3:
            break
    stream.close()
    assert threading.active_count() == before
    with pytest.raises(VimuError, match="must be >= 0"):
        list(prefetch(lambda i: None, range(2), depth=-1))


def test_depth_0_loads_on_the_calling_thread_only_when_asked():
    threads, loaded = [], []

    def load(i: int) -> np.ndarray:
        threads.append(threading.current_thread())
        loaded.append(i)
        if i == 2:
            raise SkipFrame
        return np.full((2, 2), i, np.uint8)

    stream = prefetch(load, range(6), depth=0)
    seen = []
    for i, image, _ in stream:
        assert loaded[-1] == i  # nothing loaded ahead of the frame in hand
        assert int(image[0, 0]) == i
        seen.append(i)
    assert seen == [0, 1, 3, 4, 5] and loaded == list(range(6))  # the skipped frame is dropped
    assert set(threads) == {threading.current_thread()}


@pytest.mark.parametrize(("value", "depth"), [("", DEFAULT_DEPTH), ("0", 0), (" 7 ", 7)])
def test_the_environment_sets_the_default_look_ahead(monkeypatch, value, depth):
    monkeypatch.setenv(DECODE_AHEAD_ENV, value)
    assert default_depth() == depth


@pytest.mark.parametrize("value", ["-1", "four", "2.5"])
def test_a_bad_look_ahead_in_the_environment_names_the_variable(monkeypatch, value):
    monkeypatch.setenv(DECODE_AHEAD_ENV, value)
    with pytest.raises(VimuError) as bad:
        default_depth()
    assert DECODE_AHEAD_ENV in str(bad.value) and repr(value) in str(bad.value)


# The clip starts moving, so the initialization warns; that is not what this test is about.
@pytest.mark.filterwarnings("ignore:.*moves during initialization:UserWarning")
@pytest.mark.slow
@pytest.mark.parametrize("ahead", ["0", "4"])
def test_a_vio_run_stops_at_a_frame_that_cannot_be_decoded(monkeypatch, ahead):
    # Through the pipeline: the loader's error reaches the caller of run_vio unchanged, from the
    # decoding thread or from the main thread.
    monkeypatch.setenv(DECODE_AHEAD_ENV, ahead)
    import dataclasses
    from pathlib import Path

    from vimu.core.sequence import CameraStream
    from vimu.datasets.synth.sequence import SynthConfig, synthesize
    from vimu.vio.imu_source import SingleImu
    from vimu.vio.pipeline import run_vio

    seq = synthesize(SynthConfig(duration_s=4.0, seed=0, camera_rate_hz=10.0)).sequence
    cam = seq.cameras["cam0"]
    rendered: list[int] = []

    def load(i: int) -> np.ndarray:
        if i == 25:
            raise VimuError("cannot decode image", source=Path("mav0/cam0/data/25.jpg"))
        rendered.append(i)
        return cam.images(i)

    broken = dataclasses.replace(seq, cameras={"cam0": CameraStream("cam0", cam.t_ns, load, cam.model)})
    with pytest.raises(VimuError) as bad:
        run_vio(broken, SingleImu.from_sequence(broken, "imu3", "calibration"), progress=False)
    assert "25.jpg" in str(bad.value)
    assert max(rendered) == 24  # the decoder stops at the bad frame
