"""Fitting: planes with extents, quadrics with classification and shape extraction,
orthogonal-distance refinement, robust estimation and model selection.

Public names: :func:`fit_plane`, :func:`fit_quadric` (-> :class:`QuadricFit`),
:func:`fit_segment`.
"""

from __future__ import annotations

from .plane import fit_plane
from .quadric_fit import QuadricFit, fit_quadric
from .select import SEGMENT_KINDS, fit_segment, fit_segment_with_inliers

__all__ = ["QuadricFit", "SEGMENT_KINDS", "fit_plane", "fit_quadric", "fit_segment", "fit_segment_with_inliers"]
