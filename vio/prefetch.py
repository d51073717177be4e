"""Decode camera frames on a background thread, a few ahead of the front end.

Decoding a 1280×720 JPEG costs about as much as tracking it at reduced width; OpenCV's
``imread`` releases the GIL, so a second thread decodes frame i + 1 while the main thread tracks
frame i. The queue is bounded (``depth`` frames), so memory stays flat however far the decoder
could run ahead, and frames come out in the order asked for.

A loader that fails stops the stream: its ``VimuError`` (e.g. the ASL reader's "cannot decode
image", naming the file) is raised in the consumer unchanged; any other exception becomes a
``VimuError`` naming the frame index and the source. A loader that raises :class:`SkipFrame`
drops that frame and the stream goes on (``vimu run --skip-bad-frames``; the loader counts).
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable, Iterable, Iterator

import numpy as np

from vimu.core.errors import VimuError

_DONE = object()


class SkipFrame(Exception):
    """Raised by a loader to drop one frame (it has recorded why) instead of stopping the stream."""


class _Failure:
    def __init__(self, error: BaseException):
        self.error = error


def prefetch(
    load: Callable[[int], np.ndarray],
    indices: Iterable[int],
    *,
    depth: int = 4,
    source: str = "camera",
) -> Iterator[tuple[int, np.ndarray, float]]:
    """Yield ``(index, load(index), decode seconds)`` for ``indices`` in order, loading ahead.

    depth: frames decoded ahead at most (≥ 1). source: named in errors from a loader that
    raises something other than ``VimuError``. Closing the iterator early (``break``, an
    exception in the consumer) stops the thread.
    """
    if depth < 1:
        raise VimuError(f"must be >= 1, got {depth}", source="prefetch", field="depth")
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
        for i in indices:
            i = int(i)
            tic = time.perf_counter()
            try:
                image = load(i)
            except SkipFrame:
                continue
            except VimuError as err:
                put(_Failure(err))
                return
            except Exception as err:  # a decoder's own error: name the frame
                put(_Failure(VimuError(f"cannot load frame {i}: {err}", source=source, field="image")))
                return
            if not put((i, image, time.perf_counter() - tic)):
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
