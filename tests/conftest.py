"""Shared fixtures. Real-data tests use ../shared/data: in CI (CI=true) it must be there,
so a missing folder fails the run instead of skipping it; elsewhere those tests skip."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

# One thread per test process: the suite runs one process per core (`-n 2` on two cores), and
# OpenBLAS's and OpenCV's thread pools or the VIO's frame-decoding thread on top of that only
# contend (set before numpy or cv2 load; subprocesses inherit it). A value already in the
# environment wins.
for _var, _value in (
    ("OPENBLAS_NUM_THREADS", "1"),
    ("OMP_NUM_THREADS", "1"),
    ("OPENCV_FOR_THREADS_NUM", "1"),
    ("VIMU_DECODE_AHEAD", "0"),
):
    os.environ.setdefault(_var, _value)

SHARED_DATA = Path(__file__).resolve().parents[1].parent / "shared" / "data"

#: The files that take longest, longest first: those over 10 s in a `--durations=0` run of the
#: README's command (seconds summed per file, two workers). With `--dist loadfile
#: --no-loadscope-reorder` each worker takes the next file in collection order, so the long
#: files start first and the short ones fill in around them, instead of a long file starting
#: last and running alone. A file not listed keeps its place after these
#: (`tests/test_suite_order.py` checks that every name is a file).
LONGEST_FIRST = (
    "test_vio_hallway.py",  # 100 s
    "test_vio_vialign.py",  # 70 s
    "test_sweep.py",  # 36 s
    "test_eval.py",  # 29 s
    "test_vio_health.py",  # 29 s
    "test_allan_cli.py",  # 21 s
    "test_demo.py",  # 19 s
    "test_backend.py",  # 17 s
    "test_scaling.py",  # 16 s
    "test_noise_fit.py",  # 15 s
    "test_fdir.py",  # 14 s
    "test_synth.py",  # 14 s
    "test_synth_realsense.py",  # 12 s
    "test_eval_real.py",  # 12 s
    "test_chain.py",  # 12 s
    "test_simulate.py",  # 12 s
    "test_vio_run_cli.py",  # 11 s
)


@pytest.hookimpl(tryfirst=True)  # before `-m` deselects by marker
def pytest_collection_modifyitems(config, items) -> None:
    for item in items:
        if item.get_closest_marker("acceptance"):
            item.add_marker(pytest.mark.slow)  # `-m "not slow"` leaves the acceptance runs out too
    rank = {name: k for k, name in enumerate(LONGEST_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: order within a file kept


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


def render_frames_once(seq) -> None:
    """Keep every rendered frame of ``seq``'s cameras, for fixtures whose sequence several VIO
    runs read: a frame is a pure function of its index (the pixel noise is seeded per frame), so
    the later runs get the same pixels without rendering them again. Frames are read-only: a
    consumer that wrote into one would otherwise change the next run's input."""
    for cam in seq.cameras.values():
        render, frames = cam.images, {}

        def cached(i: int, render=render, frames=frames):
            image = frames.get(i)
            if image is None:
                image = render(i)
                image.flags.writeable = False
                frames[i] = image
            return image

        cam.images = cached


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
        render_frames_once(syn.sequence)
        source = VirtualImu.from_sequence(
            syn.sequence, ["imu1", "imu2", "imu3", "imu4", "imu5"], "calibration"
        )
    return syn, source


@pytest.fixture(scope="session")
def _browser_session():
    """One headless Debian chromium (chromium-driver, selenium) per test process; in CI (CI=true)
    the browser must be there, elsewhere the browser tests skip with the reason."""
    import shutil

    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver")
    if not (chromium and driver):
        reason = "chromium and chromium-driver are not installed (apt-get install chromium chromium-driver)"
        if os.environ.get("CI"):
            pytest.fail(f"in CI the browser test must run: {reason}")
        pytest.skip(reason)
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = chromium
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"):
        opts.add_argument(arg)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL", "performance": "ALL"})
    browser = webdriver.Chrome(service=Service(driver), options=opts)
    yield browser
    browser.quit()


@pytest.fixture
def browser(_browser_session):
    """The session's browser with its console and network logs emptied for this test."""
    _browser_session.get_log("browser")
    _browser_session.get_log("performance")
    return _browser_session


@pytest.fixture
def artifacts(request) -> Path:
    """A folder kept after the test for what people look at (screenshots): VIMU_TEST_ARTIFACTS, else
    test-artifacts/ in the checkout, one subfolder per test."""
    root = Path(os.environ.get("VIMU_TEST_ARTIFACTS", Path(__file__).resolve().parents[1] / "test-artifacts"))
    path = root / request.node.name.replace("/", "_")
    path.mkdir(parents=True, exist_ok=True)
    return path


def assert_page_self_contained(driver) -> None:
    """The page logged no console error, and every request it made stayed in the file
    (``file:``/``data:``); the performance log must have recorded requests at all."""
    errors = [e for e in driver.get_log("browser") if e["level"] == "SEVERE"]
    assert not errors, errors
    urls = []
    for entry in driver.get_log("performance"):
        msg = json.loads(entry["message"])["message"]
        if msg["method"] == "Network.requestWillBeSent":
            urls.append(msg["params"]["request"]["url"])
    assert urls, "no request recorded: the performance log is not working"
    leaving = [u for u in urls if not u.startswith(("file://", "data:"))]
    assert not leaving, leaving
