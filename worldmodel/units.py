"""Length units of scan files: ``--units m|cm|mm|auto``.

Scan files carry no unit. Everything inside worldmodel is in metres (thresholds come from
the scan's own spacing and noise, but a robot, a margin or a planning clearance is given in
metres), so a file in millimetres must be converted when it is read. ``auto`` (the
default) takes the file as metres and only *warns* when the point spacing and the extent
say it is not; it never rescales silently. The model is always written in metres.
"""

from __future__ import annotations

import os
import sys

import numpy as np

from .errors import InputError
from .scan import Scan

__all__ = ["UNITS", "UNIT_CHOICES", "unit_scale", "suspected_units", "scan_in_metres", "load_scan_in_metres"]

#: Metres per file unit.
UNITS = {"m": 1.0, "cm": 0.01, "mm": 0.001}
#: The values of ``--units``.
UNIT_CHOICES = ("auto", "m", "cm", "mm")

# What a range scan in metres looks like: neighbouring points at most this far apart ...
_MAX_SPACING_M = 0.05
# ... when the scene is this large or larger (a sparse scan of a large scene is fine).
_LARGE_EXTENT_M = 50.0
# A scene converted from another unit must then be of a plausible size and density.
_PLAUSIBLE_EXTENT_M = (0.05, 200.0)
_PLAUSIBLE_SPACING_M = (1e-5, 0.05)


def unit_scale(units: str) -> float:
    """Metres per unit of ``units`` (``'m'``, ``'cm'`` or ``'mm'``).

    Examples
    --------
    >>> unit_scale("mm")
    0.001
    """
    try:
        return UNITS[units]
    except KeyError:
        raise InputError(f"unknown units {units!r} (known: {', '.join(UNIT_CHOICES)})") from None


def suspected_units(spacing: float, extent: float) -> tuple[str, ...]:
    """The units a file may be in when metres are implausible (empty when they are not).

    A scan is taken as not in metres when its median point spacing exceeds 5 cm *and*
    its extent exceeds 50 m (depth cameras and laser scanners put neighbouring points
    millimetres to centimetres apart; only a sparse scan of a large scene has both).
    Millimetres, then centimetres, are returned where they turn both into a plausible
    scene (extent 5 cm to 200 m, spacing 10 um to 5 cm). Both often fit (a 30 cm object
    in mm reads as a 3 m room in cm), so this is a suggestion; millimetres, the common
    unit of CAD and structured-light scanners, come first.

    Parameters
    ----------
    spacing : float, file units: median nearest-neighbour distance
    extent : float, file units: robust diagonal of the scan

    Returns
    -------
    tuple of ``'mm'`` and / or ``'cm'``; empty when metres are plausible

    Examples
    --------
    >>> suspected_units(1.9, 1500.0)   # a Kinect table scene in millimetres
    ('mm', 'cm')
    >>> suspected_units(40.0, 60000.0)  # a 60 m laser scan in millimetres
    ('mm',)
    >>> suspected_units(0.0019, 1.5)   # the Kinect table scene in metres
    ()
    """
    if not (spacing > _MAX_SPACING_M and extent > _LARGE_EXTENT_M):
        return ()
    return tuple(name for name in ("mm", "cm")
                 if _PLAUSIBLE_EXTENT_M[0] <= extent * UNITS[name] <= _PLAUSIBLE_EXTENT_M[1]
                 and _PLAUSIBLE_SPACING_M[0] <= spacing * UNITS[name] <= _PLAUSIBLE_SPACING_M[1])


def scan_in_metres(scan: Scan, units: str) -> Scan:
    """The scan with its coordinates (and the viewpoint's position) converted to metres.

    Parameters
    ----------
    scan : Scan, coordinates in ``units``
    units : ``'m'``, ``'cm'`` or ``'mm'``

    Returns
    -------
    Scan
        The same scan for ``'m'``; otherwise a copy with ``points`` and the viewpoint
        translation scaled (normals, colours and other attributes unchanged).

    Examples
    --------
    >>> import numpy as np
    >>> s = scan_in_metres(Scan(points=np.array([[1000.0, 0, 0]])), "mm")
    >>> s.points.tolist()
    [[1.0, 0.0, 0.0]]
    """
    f = unit_scale(units)
    if f == 1.0:
        return scan
    vp = np.array(scan.viewpoint, dtype=np.float64)
    vp[:3] *= f
    return Scan(points=scan.points * f, source_index=scan.source_index, input_points=scan.input_points,
                grid_shape=scan.grid_shape, grid_index=scan.grid_index, attributes=scan.attributes,
                viewpoint=vp, faces=scan.faces, path=scan.path)


def units_warning(scan: Scan) -> str | None:
    """The warning ``--units auto`` prints for a scan that does not look like metres."""
    from .preprocess import point_spacing, scan_extent

    if len(scan) < 10:
        return None
    extent = scan_extent(scan.points)
    if not extent > _LARGE_EXTENT_M:  # cheap test first: the spacing needs a k-d tree of the scan
        return None
    spacing = point_spacing(scan.points, sample=5000)
    if not spacing > _MAX_SPACING_M:
        return None
    guess = suspected_units(spacing, extent) or ("mm",)
    hint = " or ".join(f"--units {g}" for g in guess)
    return (f"points {spacing:.3g} apart over {extent:.4g} across are implausible in metres; "
            f"pass {hint} if that is the file's unit (--units m takes it as metres and silences "
            "this); the model is written in metres")


def load_scan_in_metres(path: str | os.PathLike, units: str = "auto", command: str = "worldmodel") -> Scan:
    """Read a scan (:func:`worldmodel.io.load_scan`) and bring it to metres.

    With ``units='auto'`` the file is taken as metres and one line on stderr warns when
    its spacing and extent say otherwise (:func:`suspected_units`); it is never rescaled
    silently.

    Parameters
    ----------
    path : str or os.PathLike
    units : ``'auto'``, ``'m'``, ``'cm'`` or ``'mm'``
    command : str
        Names the command in the warning line.

    Returns
    -------
    Scan, metres
    """
    from .io import load_scan

    if units not in UNIT_CHOICES:
        raise InputError(f"unknown units {units!r} (known: {', '.join(UNIT_CHOICES)})", path)
    scan = load_scan(path)
    if units == "auto":
        message = units_warning(scan)
        if message:
            print(f"{command}: warning: {path}: {message}", file=sys.stderr)
        return scan
    return scan_in_metres(scan, units)
