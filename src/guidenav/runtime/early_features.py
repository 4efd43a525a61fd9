"""The pose stage's feature extraction, started on a worker thread as soon as a frame is ready.

A frame's local features depend on its image alone, and the coarse stage (the global
descriptor and the Bayes filter, about 1 ms a tick) does not need them. So the extraction
starts first, on one core, and the coarse stage runs on the other meanwhile: the tick is
shorter by the coarse stage's time and computes the same things. ONNX Runtime and torch
release the GIL inside the network, which is most of the extraction; its thread does not spin
(one intra-op thread, spinning off), so a busy second core only time-slices it.

One extraction runs at a time. One that the tick did not use (the coarse stage lost the place,
so the fine stage did not run) is waited for before the next starts, and an error it raised is
dropped: the sequential code would not have run it.
"""

from __future__ import annotations

from concurrent.futures import Future, ThreadPoolExecutor

import numpy as np

from guidenav.perception.features.base import FeatureExtractor, LocalFeatures


class EarlyFeatures:
    """``start(image)`` at the top of a tick; then ``take(image)`` its features, or ``drop()`` them."""

    def __init__(self, extractor: FeatureExtractor) -> None:
        self.extractor = extractor
        self._worker: ThreadPoolExecutor | None = None  # made on first use: no thread until then
        self._started: Future[LocalFeatures] | None = None
        self._unused: Future[LocalFeatures] | None = None

    def start(self, image: np.ndarray) -> None:
        self.drop()  # a start without take or drop: the last one goes unused
        self._settle_unused()
        if self._worker is None:
            self._worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="guidenav-features")
        # the extractor's method is looked up now, so a wrapper put on it (bench --parts) is the one run
        self._started = self._worker.submit(self.extractor.extract, image)

    def take(self, image: np.ndarray) -> LocalFeatures:
        """The started extraction's features once done (its error, if it raised one); with none
        started, ``image``'s features extracted here and now."""
        started, self._started = self._started, None
        if started is None:
            self._settle_unused()
            return self.extractor.extract(image)
        return started.result()

    def drop(self) -> None:
        """This tick does not need the started extraction; the next ``start`` waits for it."""
        if self._started is not None and not self._started.cancel():
            self._unused = self._started
        self._started = None

    def _settle_unused(self) -> None:
        if self._unused is not None:
            self._unused.exception()  # waits; an unused extraction's error is not this tick's
            self._unused = None
