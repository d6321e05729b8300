"""Fitting: planes with extents, quadrics with classification and shape extraction,
orthogonal-distance refinement, robust estimation and model selection.

Public names: :func:`fit_plane`, :func:`fit_quadric` (-> :class:`QuadricFit`),
:func:`fit_segment`.

Owns every fit of primitives to points (also margins, support trimming, box assembly and
regularisation); imports numpy, scipy, :mod:`worldmodel.primitives`,
:mod:`worldmodel.quadric`, :mod:`worldmodel.pieces`, :mod:`worldmodel.tolerances` and the
errors, never segmentation, the model builder, ``planning`` or ``fixtures``.
"""

from __future__ import annotations

from .plane import fit_plane
from .quadric_fit import QuadricFit, fit_quadric
from .select import SEGMENT_KINDS, fit_segment, fit_segment_with_inliers

__all__ = ["QuadricFit", "SEGMENT_KINDS", "fit_plane", "fit_quadric", "fit_segment", "fit_segment_with_inliers"]
