"""The :class:`WorldModel` container: primitives, provenance and statistics, JSON v1."""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from typing import Any

from .atomic import write_text
from .errors import InputError
from .jsonfile import read_json
from .primitives import Primitive, from_dict

FORMAT = "worldmodel"
VERSION = 1


@dataclass
class WorldModel:
    """A world model: fitted primitives in the scan's frame.

    Attributes
    ----------
    primitives : list of Primitive
        Ids are unique; a point's label in ``--point-labels`` is its primitive's id.
    source : dict
        ``{"path": str, "points": int, "finite_points": int}``: where the model came from.
    unmodeled_points : int
        Finite points that belong to no primitive (clutter, outliers).
    raw_triangles : int
        Triangles of the raw triangulated scan of the same input (0 when unknown).
    seconds : float
        Wall time spent building the model.
    extra_stats : dict
        Further statistics a builder wants to record (kept in ``stats``).
    """

    primitives: list[Primitive] = field(default_factory=list)
    source: dict[str, Any] = field(default_factory=lambda: {"path": "", "points": 0, "finite_points": 0})
    unmodeled_points: int = 0
    raw_triangles: int = 0
    seconds: float = 0.0
    extra_stats: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        ids = [p.id for p in self.primitives]
        if len(set(ids)) != len(ids):
            raise InputError(f"primitive ids must be unique, got {ids}")

    # ---- statistics --------------------------------------------------------------------
    @property
    def model_triangles(self) -> int:
        """Triangles of the display meshes of all primitives."""
        return int(sum(p.display_triangles() for p in self.primitives))

    @property
    def parameters(self) -> int:
        return int(sum(p.parameters for p in self.primitives))

    @property
    def stats(self) -> dict[str, Any]:
        """The ``stats`` block of the JSON, with the seed paper's reduction ratios."""
        points = int(self.source.get("points", 0))
        # the seed paper's ratio counts the measured points: non-finite ones carry no data
        finite = int(self.source.get("finite_points", points) or 0)
        tris = self.model_triangles
        params = self.parameters
        s: dict[str, Any] = {
            "input_points": points,
            "raw_triangles": int(self.raw_triangles),
            "model_triangles": tris,
            "parameters": params,
            "seconds": float(self.seconds),
            "primitives": len(self.primitives),
            "triangle_reduction": (self.raw_triangles / tris) if tris else None,
            "point_to_parameter_reduction": (finite * 3 / params) if params else None,
        }
        s.update(self.extra_stats)
        return s

    def primitive(self, pid: int) -> Primitive:
        for p in self.primitives:
            if p.id == pid:
                return p
        raise KeyError(pid)

    # ---- JSON --------------------------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        return {
            "format": FORMAT,
            "version": VERSION,
            "units": "m",
            "source": dict(self.source),
            "primitives": [p.to_dict() for p in self.primitives],
            "unmodeled_points": int(self.unmodeled_points),
            "stats": self.stats,
        }

    def save(self, path: str | os.PathLike) -> None:
        """Write the model as JSON, atomically (temporary file + rename)."""
        write_text(path, json.dumps(self.to_dict(), indent=1) + "\n")

    @classmethod
    def from_dict(cls, d: Any, path: str | os.PathLike | None = None) -> WorldModel:
        """Validate and build a model from its JSON dict.

        Raises
        ------
        InputError
            Naming ``path`` and the problem: wrong format or version, a missing field,
            an unknown primitive type, a field of the wrong shape.
        """
        try:
            if not isinstance(d, dict):
                raise InputError("not a world model: the top level must be a JSON object")
            if d.get("format") != FORMAT:
                raise InputError(f"not a world model: format is {d.get('format')!r}, expected {FORMAT!r}")
            if d.get("version") != VERSION:
                raise InputError(f"unsupported world model version {d.get('version')!r} (this tool reads {VERSION})")
            for key in ("source", "primitives", "unmodeled_points", "stats"):
                if key not in d:
                    raise InputError(f"missing field {key!r}")
            if not isinstance(d["primitives"], list):
                raise InputError("field 'primitives' must be a list")
            stats = d["stats"] if isinstance(d["stats"], dict) else {}
            prims = [from_dict(p) for p in d["primitives"]]
            known = {"input_points", "raw_triangles", "model_triangles", "parameters", "seconds",
                     "primitives", "triangle_reduction", "point_to_parameter_reduction"}
            return cls(
                primitives=prims,
                source=dict(d["source"]),
                unmodeled_points=int(d["unmodeled_points"]),
                raw_triangles=int(stats.get("raw_triangles", 0)),
                seconds=float(stats.get("seconds", 0.0)),
                extra_stats={k: v for k, v in stats.items() if k not in known},
            )
        except InputError as e:
            if path is not None and e.path is None:
                raise InputError(e.reason, path) from None
            raise
        except (TypeError, ValueError) as e:
            raise InputError(f"malformed world model: {e}", path) from None

    @classmethod
    def load(cls, path: str | os.PathLike) -> WorldModel:
        """Read and validate a world-model JSON file."""
        return cls.from_dict(read_json(path), path)
