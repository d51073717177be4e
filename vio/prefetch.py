"""Decode camera frames on a background thread, a few ahead of the front end.

Decoding a 1280×720 JPEG costs about as much as tracking it at reduced width; OpenCV's
``imread`` releases the GIL, so a second thread decodes frame i + 1 while the main thread tracks
frame i. The queue is bounded (``depth`` frames), so memory stays flat however far the decoder
could run ahead, and frames come out in the order asked for.

The thread can only pay on a core nobody else uses. Where every core already runs a process of
its own (a sweep with a worker per core, the test suite's workers), the two threads contend:
two VIO runs side by side on 2 cores took 1.22–1.25× as long with the thread as without
(``bench/decode_ahead.py``, docs/vio.md "Decoding ahead"). ``depth`` 0 decodes on the calling
thread; ``VIMU_DECODE_AHEAD`` (frames, ``0``: no thread) sets the default, and `vimu sweep`
sets it to 0 for its runs.

A loader that fails stops the stream: its ``VimuError`` (e.g. the ASL reader's "cannot decode
image", naming the file) is raised in the consumer unchanged; any other exception becomes a
``VimuError`` naming the frame index and the source. A loader that raises :class:`SkipFrame`
drops that frame and the stream goes on (``vimu run --skip-bad-frames``; the loader counts).
"""

from __future__ import annotations

import os
import queue
import threading
import time
from collections.abc import Callable, Iterable, Iterator

import numpy as np

from vimu.core.errors import VimuError

#: The environment variable that sets the default look-ahead (frames; 0: no decoding thread).
DECODE_AHEAD_ENV = "VIMU_DECODE_AHEAD"
DEFAULT_DEPTH = 4

_DONE = object()


class SkipFrame(Exception):
    """Raised by a loader to drop one frame (it has recorded why) instead of stopping the stream."""


class _Failure:
    def __init__(self, error: BaseException):
        self.error = error


def default_depth() -> int:
    """Frames to decode ahead: ``VIMU_DECODE_AHEAD`` when set (an integer ≥ 0), else 4."""
    text = os.environ.get(DECODE_AHEAD_ENV, "").strip()
    if not text:
        return DEFAULT_DEPTH
    try:
        depth = int(text)
    except ValueError:
        depth = -1
    if depth < 0:
        raise VimuError(
            f"must be a whole number of frames >= 0 (0: decode on the main thread), got {text!r}",
            source="environment",
            field=DECODE_AHEAD_ENV,
        )
    return depth


def _load(load: Callable[[int], np.ndarray], i: int, source: str) -> np.ndarray:
    """``load(i)``, with an error other than ``VimuError``/``SkipFrame`` naming the frame."""
    try:
        return load(i)
    except (VimuError, SkipFrame):
        raise
    except Exception as err:  # a decoder's own error: name the frame
        raise VimuError(f"cannot load frame {i}: {err}", source=source, field="image") from err


def prefetch(
    load: Callable[[int], np.ndarray],
    indices: Iterable[int],
    *,
    depth: int | None = None,
    source: str = "camera",
) -> Iterator[tuple[int, np.ndarray, float]]:
    """Yield ``(index, load(index), decode seconds)`` for ``indices`` in order, loading ahead.

    depth: frames decoded ahead at most on a second thread; 0 loads each frame on the calling
    thread when it is asked for; None: ``default_depth()``. source: named in errors from a
    loader that raises something other than ``VimuError``. Closing the iterator early
    (``break``, an exception in the consumer) stops the thread.
    """
    depth = default_depth() if depth is None else depth
    if depth < 0:
        raise VimuError(f"must be >= 0, got {depth}", source="prefetch", field="depth")
    return _ahead(load, indices, depth, source) if depth else _inline(load, indices, source)


def _inline(load, indices, source: str) -> Iterator[tuple[int, np.ndarray, float]]:
    """The frames loaded one by one as they are asked for, on the caller's thread."""
    for i in indices:
        i = int(i)
        tic = time.perf_counter()
        try:
            image = _load(load, i, source)
        except SkipFrame:
            continue
        yield i, image, time.perf_counter() - tic


def _ahead(load, indices, depth: int, source: str) -> Iterator[tuple[int, np.ndarray, float]]:
    out: queue.Queue = queue.Queue(maxsize=depth)
    stop = threading.Event()

    def put(item) -> bool:
        while not stop.is_set():
            try:
                out.put(item, timeout=0.1)
                return True
            except queue.Full:
                continue
        return False

    def work() -> None:
        # The same loading as on the calling thread, its items and its failure queued instead.
        try:
            for item in _inline(load, indices, source):
                if not put(item):
                    return
        except VimuError as err:
            put(_Failure(err))
            return
        put(_DONE)

    thread = threading.Thread(target=work, name="vimu-prefetch", daemon=True)
    thread.start()
    try:
        while True:
            item = out.get()
            if item is _DONE:
                return
            if isinstance(item, _Failure):
                raise item.error
            yield item
    finally:
        stop.set()
        thread.join()
