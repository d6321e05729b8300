"""What a preview is made of, read and checked: the world model, the scan, the path (format
"worldmodel-path" v1) and the robot it moves, from objects or files."""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from worldmodel.errors import InputError
from worldmodel.model import WorldModel
from worldmodel.scan import Scan

if TYPE_CHECKING:
    from planning.robots import Robot

#: A world model or its MODEL.json.
ModelLike = WorldModel | str | os.PathLike
#: A scan or its file.
ScanLike = Scan | str | os.PathLike
#: A path dict or its PATH.json.
PathLike = dict[str, Any] | str | os.PathLike


@dataclass(frozen=True)
class PreviewInputs:
    """The loaded inputs of one preview.

    Attributes
    ----------
    model : WorldModel
    scan : Scan or None
    path : dict or None
        A validated path (:func:`load_path`: ``states`` an (M, D) float64 array).
    robot : planning.robots.Robot or None
        The robot of the path (None without a path unless one was given).
    path_where : str or None
        The path's file, for messages.
    """

    model: WorldModel
    scan: Scan | None = None
    path: dict[str, Any] | None = None
    robot: Robot | None = None
    path_where: str | None = None

    @property
    def title(self) -> str:
        """The default page title: the model's file name."""
        src = self.model.source.get("path") if isinstance(self.model.source, dict) else ""
        return f"worldmodel preview: {os.path.basename(src) if src else 'model'}"


def load_model(model: ModelLike) -> WorldModel:
    """A :class:`WorldModel`, or one read from MODEL.json."""
    if isinstance(model, WorldModel):
        return model
    return WorldModel.load(model)


def load_scan_input(scan: ScanLike | None) -> Scan | None:
    """A :class:`Scan` (or None), or one read from a scan file (metres)."""
    if scan is None or isinstance(scan, Scan):
        return scan
    from worldmodel.io import load_scan

    return load_scan(scan)


def load_path(path: PathLike) -> dict[str, Any]:
    """Read and validate a path JSON (format "worldmodel-path", version 1).

    Returns
    -------
    dict
        The JSON with ``states`` as an (M, D) float64 array, M >= 1.
    """
    from planning.pathio import read_path, validate_path_dict

    where = None if isinstance(path, dict) else os.fspath(path)
    d = validate_path_dict(path) if where is None else read_path(where)
    if not d["states"]:
        raise InputError("the path has no states to show", where)
    out = dict(d)
    out["states"] = np.array(d["states"], dtype=np.float64)
    return out


def make_preview_robot(robot: Robot | str | None, base: Sequence[float] | None = None) -> Robot | None:
    """``robot`` itself, or the robot of a ``planning.robots.make_robot`` spec placed at
    ``base`` (``x,y,z[,roll,pitch,yaw]``, metres and radians)."""
    if robot is None or not isinstance(robot, str):
        return robot
    from planning.robots import make_robot

    return make_robot(robot, base=base)


def prepare(model: ModelLike, scan: ScanLike | None = None, path: PathLike | None = None,
            robot: Robot | str | None = None) -> PreviewInputs:
    """Load and check the inputs of a preview.

    The robot defaults to the path's ``robot`` field, placed at the path's ``base`` (the
    pose a planner recorded with the path).
    """
    model_ = load_model(model)
    scan_ = load_scan_input(scan)
    where = None
    base = None
    path_d = None
    if path is not None:
        if not isinstance(path, dict):
            where = os.fspath(path)
        path_d = load_path(path)
        base = path_d.get("base")
        if robot is None:
            robot = path_d.get("robot")
            if not isinstance(robot, str) or not robot:
                raise InputError("the path names no robot; give one (--robot)", where)
    return PreviewInputs(model_, scan_, path_d, make_preview_robot(robot, base), where)
