"""Where the viewer looks from: the display transform that puts the scene's centre at the
viewer's origin (meshcat's orbit camera always looks there) and turns depth-camera scans
upright, the camera placement, the grid and the axes."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from worldmodel.model import WorldModel
from worldmodel.scan import Scan

if TYPE_CHECKING:
    import meshcat


def display_transform(scan: Scan | None, model: WorldModel | None = None) -> np.ndarray:
    """(4, 4) rotation turning the model frame so that "up" is the viewer's +z.

    An organized scan whose sensor sits at the origin holds points in the sensor's optical
    frame (the convention of organized clouds from depth cameras: x right, y down,
    z forward; the viewpoint's rotation is not trusted for this, PCL's own sample files
    carry a 180-degree one). Up is then the normal of the model's largest plane (the
    table or floor) where one lies within 60 degrees of the camera's -y, else -y; the
    sensor looks along +x. Any other scan is taken to be in a z-up world frame and shown
    as it is.

    Examples
    --------
    >>> cam = Scan(np.array([[0, 1.0, 2], [1, 1, 2], [0, 1, 3], [1, 1, 3]]), grid_shape=(2, 2))
    >>> display_transform(cam)[:3, :3] @ [0, -1, 0]   # the camera's up is the viewer's +z
    array([0., 0., 1.])
    >>> display_transform(None).tolist() == np.eye(4).tolist()
    True
    """
    t = np.eye(4)
    if scan is None or not scan.is_organized or np.any(scan.sensor_origin != 0):
        return t
    up = np.array([0.0, -1, 0])
    planes = [p for p in (model.primitives if model is not None else []) if p.type == "plane"]
    if planes:
        n = np.asarray(max(planes, key=lambda p: p.inliers).normal, float)
        n = n if n @ up >= 0 else -n
        if n @ up >= 0.5:
            up = n
    forward = np.array([0.0, 0, 1]) - up[2] * up
    if np.linalg.norm(forward) < 1e-6:  # looking straight down: keep the image's up
        forward = np.array([0.0, -1, 0]) - up[1] * up
    forward /= np.linalg.norm(forward)
    t[:3, :3] = np.vstack([forward, np.cross(up, forward), up])
    return t


def _camera_commands(vis: meshcat.Visualizer, bounds: np.ndarray, toward: np.ndarray | None) -> None:
    """Aim meshcat's orbit camera at the viewer origin (where the scene's centre has been
    put) from the direction of ``toward`` (the sensor, when it lies outside the scene) or
    a default side, far enough to hold ``bounds`` (viewer frame); put the grid under it."""
    # meshcat's orbit controls always look at the viewer origin (three.js lookAt works in
    # world coordinates), so the scene is moved there rather than the camera target.
    radius = max(float(np.linalg.norm(bounds[1] - bounds[0])) / 2, 1e-3)
    direction = np.array([1.0, -1.2, 0.9])
    if toward is not None and np.linalg.norm(toward) > radius * 0.5:
        # From the sensor, raised a little so the scene is seen from above.
        direction = np.asarray(toward, float) / np.linalg.norm(toward) + np.array([0, 0, 0.35])
    direction = direction / np.linalg.norm(direction)
    # meshcat's camera fov is 75 degrees (vertical); keep the bounding sphere in view.
    dist = radius / math.tan(math.radians(75 / 2)) * 1.1
    offset = direction * dist
    # The camera lives in meshcat's y-up "rotated" frame: world (x, y, z) = local (x, -z, y).
    cam = vis["/Cameras/default/rotated/<object>"]
    cam.set_property("position", [float(offset[0]), float(offset[2]), float(-offset[1])])
    cam.set_property("far", float(max(100.0, 4 * (dist + radius))))
    cam.set_property("near", float(max(dist * 1e-3, 1e-4)))
    grid = np.eye(4)
    grid[2, 3] = bounds[0, 2]
    vis["/Grid"].set_transform(grid)


def _box_corners(box: np.ndarray) -> np.ndarray:
    return np.array([[box[i, 0], box[j, 1], box[k, 2]] for i in (0, 1) for j in (0, 1) for k in (0, 1)])


def frame_scene(vis: meshcat.Visualizer, bounds: np.ndarray, scan: Scan | None, model: WorldModel,
                sensor: np.ndarray | None) -> np.ndarray:
    """Place ``/worldmodel`` (its centre at the viewer origin, upright), the axes and the
    camera so that ``bounds`` is in view; return the display transform.

    Parameters
    ----------
    vis : meshcat.Visualizer
    bounds : (2, 3) float64, metres, model frame
        The box to frame.
    scan : Scan or None
        Decides "up" (:func:`display_transform`).
    model : WorldModel
    sensor : (3,) float64 or None, metres, model frame
        The camera looks from this side where it lies outside the scene.

    Returns
    -------
    (4, 4) float64
        The model frame in the viewer's frame.
    """
    display = display_transform(scan, model)
    corners = _box_corners(bounds) @ display[:3, :3].T
    display[:3, 3] = -0.5 * (corners.min(axis=0) + corners.max(axis=0))
    corners += display[:3, 3]
    view = np.array([corners.min(axis=0), corners.max(axis=0)])
    toward = None if sensor is None else display[:3, :3] @ sensor + display[:3, 3]
    vis["/worldmodel"].set_transform(display)
    # The axes mark the model frame's origin, wherever the display puts it, at a
    # size that suits the scene (meshcat's are 0.5 m long).
    radius = float(np.linalg.norm(view[1] - view[0])) / 2
    vis["/Axes"].set_transform(display @ np.diag([*[max(0.2 * radius, 1e-3) / 0.5] * 3, 1.0]))
    _camera_commands(vis, view, toward)
    return display
