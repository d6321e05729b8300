"""Dask worker plugins of the batch commands (imported only when a cluster is used)."""

from __future__ import annotations

from typing import Any

from distributed import WorkerPlugin


class WarmUp(WorkerPlugin):
    """Import and run the code a worker will run once, when the worker starts.

    :func:`worldmodel.batch.warm_up` fits a tiny synthetic scan (readers, preprocessing,
    segmentation, the fitting core, the raw mesh) and, for benchmarks, loads the planning
    layer's compiled (numba, cached) kernels, so the first real task on each worker costs
    what every other one does.
    """

    name = "worldmodel-warm-up"

    def __init__(self, kind: str = "fit") -> None:
        self.kind = kind

    def setup(self, worker: Any) -> None:
        from .batch import warm_up

        warm_up(self.kind)
