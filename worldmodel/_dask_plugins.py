"""Dask worker plugins of the batch commands (imported only when a cluster is used)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from distributed import WorkerPlugin


class WarmUp(WorkerPlugin):
    """Import and run the code a worker will run once, when the worker starts.

    :func:`worldmodel.batch.warm_up` fits a tiny synthetic scan (readers, preprocessing,
    segmentation, the fitting core, the raw mesh) and then calls ``also`` (the benchmark
    passes the function that loads the planning layer's compiled kernels), so the first
    real task on each worker costs what every other one does.
    """

    name = "worldmodel-warm-up"

    def __init__(self, also: Callable[[], object] | None = None) -> None:
        self.also = also
        self.key = "fit" if also is None else f"{also.__module__}.{also.__qualname__}"

    def setup(self, worker: Any) -> None:
        from .batch import warm_up

        warm_up(self.also)
