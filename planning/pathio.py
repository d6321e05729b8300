"""Path JSON (format "worldmodel-path", version 1, see interfaces.md): write atomically, read
with validation."""

from __future__ import annotations

import json
import math
import os
from typing import TYPE_CHECKING, Any

from worldmodel.atomic import write_text
from worldmodel.errors import InputError
from worldmodel.jsonfile import read_json

if TYPE_CHECKING:
    from .planner import PlanResult

FORMAT = "worldmodel-path"
VERSION = 1
REQUIRED = ("solved", "exact", "robot", "planner", "seconds", "validity_checks", "states")


def path_dict(result: PlanResult, robot: str, **extra: Any) -> dict[str, Any]:
    """The JSON dict of a :class:`~planning.planner.PlanResult` for robot spec ``robot``;
    ``extra`` adds optional fields (``margin``, ``valid_against_raw``, ...)."""
    d: dict[str, Any] = {
        "format": FORMAT, "version": VERSION,
        "solved": bool(result.solved), "exact": bool(result.exact),
        "robot": str(robot), "planner": str(result.planner),
        "seconds": float(result.seconds), "validity_checks": int(result.validity_checks),
        "states": [[float(v) for v in s] for s in result.states],
        "path_length": float(result.path_length), "status": str(result.status),
        "resolution": float(result.resolution),
    }
    for k, v in extra.items():
        if k in d:
            raise ValueError(f"field {k!r} is already set")
        d[k] = v
    return d


def write_path(path: str | os.PathLike, data: dict[str, Any]) -> None:
    """Write a path dict (from :func:`path_dict`) as JSON, atomically."""
    validate_path_dict(data)
    write_text(path, json.dumps(data, indent=1, allow_nan=False) + "\n")


def validate_path_dict(d: Any, path: str | os.PathLike | None = None) -> dict[str, Any]:
    """Check a path dict against the schema; raise InputError naming the problem."""
    if not isinstance(d, dict):
        raise InputError("not a path file: the top level must be a JSON object", path)
    if d.get("format") != FORMAT:
        raise InputError(f"not a path file: format is {d.get('format')!r}, expected {FORMAT!r}", path)
    if d.get("version") != VERSION:
        raise InputError(f"unsupported path version {d.get('version')!r} (this tool reads {VERSION})", path)
    for key in REQUIRED:
        if key not in d:
            raise InputError(f"missing field {key!r}", path)
    for key in ("solved", "exact"):
        if not isinstance(d[key], bool):
            raise InputError(f"field {key!r} must be true or false", path)
    states = d["states"]
    if not isinstance(states, list):
        raise InputError("field 'states' must be a list of configurations", path)
    width = None
    for i, s in enumerate(states):
        if not isinstance(s, list) or not s or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                                       and math.isfinite(v) for v in s):
            raise InputError(f"state {i} must be a non-empty list of finite numbers", path)
        if width is None:
            width = len(s)
        elif len(s) != width:
            raise InputError(f"state {i} has {len(s)} values, state 0 has {width}", path)
    return d


def read_path(path: str | os.PathLike) -> dict[str, Any]:
    """Read and validate a path JSON file."""
    return validate_path_dict(read_json(path), path)
