"""Automatic segmentation as a package of stages, in the order a scan goes through them:
:mod:`~worldmodel.segment.topology` (neighbourhoods), :mod:`~worldmodel.segment.regions`
(region growing), :mod:`~worldmodel.segment.candidates` (minimal-sample shapes),
:mod:`~worldmodel.segment.detection` (Efficient RANSAC per region),
:mod:`~worldmodel.segment.merges`, :mod:`~worldmodel.segment.assignment` and
:mod:`~worldmodel.segment.pipeline` (:func:`segment_scan` with its :class:`SegmentParams`,
and :func:`detected_primitive`). It owns labelling the points of a scan with primitive
surfaces; its maths (residuals, least squares, algebraic quadrics) comes from
:mod:`worldmodel.fit`, its normals, noise and neighbourhoods from
:mod:`worldmodel.preprocess`. It may import ``worldmodel.fit``, ``preprocess``, ``scan``,
``primitives``, ``progress``, ``errors`` and, as its last stage, ``elbows`` (which uses only
its result types); it never imports ``planning``, ``fixtures`` or a command module.
"""

from __future__ import annotations

from .candidates import KINDS
from .pipeline import (
           DetectedShape,
           Segmentation,
           SegmentParams,
           detected_primitive,
           segment_scan,
)
from .regions import region_grow

__all__ = ["KINDS", "DetectedShape", "SegmentParams", "Segmentation", "detected_primitive", "region_grow",
           "segment_scan"]
