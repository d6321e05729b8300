"""worldmodel: range scans to compact world models of fitted geometric primitives.

The public names of ``interfaces.md`` are importable from here; heavy parts load lazily
so ``import worldmodel`` stays light.

Owns scans, their preprocessing and segmentation, the fits, the primitives and the
``WorldModel``, convex hulls, exports and batch fits. It imports numpy, scipy, trimesh and
numba, never ``planning`` (the one exception: :mod:`worldmodel.cli` registers the planning
layer's sub-commands) and never ``fixtures`` outside the demo.
"""

from __future__ import annotations

from importlib import import_module
from typing import Any

from .errors import FitError, InputError, WorldModelError
from .model import WorldModel
from .primitives import Box, Cone, Convex, Cylinder, Ellipsoid, Plane, Primitive, Quadric, Sphere, Torus
from .scan import Scan

__version__ = "0.1.0"

_LAZY = {
    "load_scan": "worldmodel.io",
    "triangulate_scan": "worldmodel.mesh",
    "build_model": "worldmodel.build",
    "fit_plane": "worldmodel.fit",
    "fit_quadric": "worldmodel.fit",
    "fit_segment": "worldmodel.fit",
    "QuadricFit": "worldmodel.fit",
    "classify_quadric": "worldmodel.quadric",
    "convex_hull": "worldmodel.convex",
    "ConvexPolyhedron": "worldmodel.convex",
    "ConvexHierarchy": "worldmodel.convex",
    "export": "worldmodel.export",
}

__all__ = [
    "Box", "Cone", "Convex", "Cylinder", "Ellipsoid", "FitError", "InputError", "Plane",
    "Primitive", "Quadric", "Scan", "Sphere", "Torus", "WorldModel", "WorldModelError", *_LAZY,
]


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'worldmodel' has no attribute {name!r}")
