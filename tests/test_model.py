"""WorldModel JSON v1: round trip, validation errors, atomic save, statistics."""

import json
import os

import pytest

from worldmodel import WorldModel
from worldmodel.errors import InputError
from worldmodel.primitives import Cylinder, Plane, Sphere


def _model() -> WorldModel:
    square = [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]
    return WorldModel(
        primitives=[
            Plane(id=0, normal=[0, 0, 1], offset=0.0, polygon=square, inliers=1000, rms=0.002),
            Cylinder(id=1, center=[0.5, 0.5, 0.5], axis=[0, 0, 1], radius=0.1, height=1.0, inliers=500, rms=0.003),
            Sphere(id=2, center=[2, 0, 0], radius=0.25, inliers=200, rms=0.001),
        ],
        source={"path": "scan.pcd", "points": 2000, "finite_points": 1900},
        unmodeled_points=200,
        raw_triangles=3600,
        seconds=0.5,
    )


def test_round_trip_and_schema(tmp_path):
    m = _model()
    path = tmp_path / "m.json"
    m.save(path)
    d = json.loads(path.read_text())
    assert d["format"] == "worldmodel" and d["version"] == 1 and d["units"] == "m"
    assert set(d["stats"]) >= {"input_points", "raw_triangles", "model_triangles", "parameters", "seconds"}
    assert [p["type"] for p in d["primitives"]] == ["plane", "cylinder", "sphere"]
    m2 = WorldModel.load(path)
    assert m2.to_dict() == m.to_dict()


def test_stats_count_parameters_and_triangles():
    m = _model()
    s = m.stats
    # plane: normal 3 + offset 1 + 4 polygon vertices x 3; cylinder 3+3+1+1; sphere 3+1
    assert s["parameters"] == (4 + 12) + 8 + 4
    # plane: 2 ear-clipped triangles; cylinder: trimesh's 32-section cylinder with caps (4 x 32)
    assert s["model_triangles"] == 2 + 4 * 32 + len(m.primitives[2].to_mesh().faces)
    assert s["triangle_reduction"] == pytest.approx(3600 / s["model_triangles"])
    # finite points only: the 100 non-finite ones carry no data
    assert s["point_to_parameter_reduction"] == pytest.approx(1900 * 3 / s["parameters"])


@pytest.mark.parametrize("mutate, match", [
    (lambda d: d.update(format="other"), "not a world model: format is 'other'"),
    (lambda d: d.update(version=2), "unsupported world model version 2"),
    (lambda d: d.pop("primitives"), "missing field 'primitives'"),
    (lambda d: d["primitives"][1].pop("radius"), "cylinder primitive 1: missing field 'radius'"),
    (lambda d: d["primitives"][0].update(type="blob"), "unknown primitive type 'blob'"),
    (lambda d: d["primitives"].append(dict(d["primitives"][2])), "ids must be unique"),
])
def test_loader_names_file_and_problem(tmp_path, mutate, match):
    d = _model().to_dict()
    mutate(d)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(d))
    with pytest.raises(InputError, match=match) as e:
        WorldModel.load(path)
    assert str(path) in str(e.value)


@pytest.mark.parametrize("text, match", [("", "not valid JSON"), ("{", "not valid JSON"), ("[1, 2]", "top level")])
def test_loader_rejects_garbage(tmp_path, text, match):
    path = tmp_path / "g.json"
    path.write_text(text)
    with pytest.raises(InputError, match=match):
        WorldModel.load(path)


def test_missing_file(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        WorldModel.load(tmp_path / "nope.json")


def test_save_is_atomic(tmp_path, monkeypatch):
    path = tmp_path / "m.json"
    path.write_text("previous")
    m = _model()

    def boom(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(json, "dumps", boom)
    with pytest.raises(RuntimeError):
        m.save(path)
    assert path.read_text() == "previous"
    assert os.listdir(tmp_path) == ["m.json"]
