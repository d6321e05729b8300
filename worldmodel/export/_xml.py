"""Small helpers shared by the XML exporters (URDF, SDF, MJCF)."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from .solids import Solid, fmt


def sub(parent: ET.Element, tag: str, text: str | None = None, **attrs: str) -> ET.Element:
    e = ET.SubElement(parent, tag, {k.rstrip("_"): v for k, v in attrs.items()})
    if text is not None:
        e.text = text
    return e


def write_xml(root: ET.Element, path: Path, comment: str | None = None) -> None:
    ET.indent(root, space="  ")
    body = ET.tostring(root, encoding="unicode")
    head = '<?xml version="1.0" encoding="utf-8"?>\n'
    if comment:
        head += f"<!-- {comment} -->\n"
    path.write_text(head + body + "\n", encoding="utf-8")


def write_stl(path: Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    """Binary STL of a triangle mesh (float32 coordinates, metres)."""
    import trimesh

    data = trimesh.Trimesh(np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64),
                           process=False).export(file_type="stl")
    path.write_bytes(data)


def rgba(solid: Solid) -> str:
    return fmt(solid.color)


def material_name(solid: Solid) -> str:
    return "residual" if solid.source == "residual" else solid.primitive_type
