"""Exports load in the real tools and hold the same solids as our FCL scene.

For each format, the bundled corner and mug models (built once for the module) and a
synthetic model with every primitive type are exported, loaded by the tool the format is
for (PyBullet and yourdfpy for URDF, MuJoCo for MJCF, trimesh and the Khronos validator for
glTF, usd-core for USD; our strict reader for MoveIt's .scene and ElementTree for SDF), and
asked, for 3,000 probe points near the surfaces and in free space, whether each point is
inside a solid. The truth is our FCL scene (planning.collision.model_scene) of the same model
with the same margin, probed with a sphere of radius 1e-5 m.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import trimesh

import fixtures
from fixtures.kinds import every_kind
from planning.collision import model_scene
from planning.robots import make_robot
from worldmodel.cli import main
from worldmodel.errors import InputError
from worldmodel.export import export
from worldmodel.export.moveit import parse_scene, read_scene
from worldmodel.export.solids import export_solids
from worldmodel.model import WorldModel
from worldmodel.primitives import (
    Plane,
    Quadric,
    Sphere,
)

PROBE_RADIUS = 1e-5
NEAR, FREE = 2000, 1000
# The issue's bar: inside-or-not agrees with FCL on >= 99.9 % of the probes (3 of 3,000 may
# differ). Worst seen over probe seeds 0-4, the three models and margins 0 and 5 x rms: MJCF,
# SDF and USD 100 %; .scene 99.97 % (its ellipsoid is a circumscribed polytope); GLB and URDF
# 99.93 % (2 of 3,000: GLB's smooth shapes are circumscribed polytopes; PyBullet answers
# within ~1e-5 m of a surface as its GJK does). Every disagreement lies within 1e-4 m of a
# surface, or inside the polytopes' documented excess.
AGREEMENT = 0.999
# The bare model (no inflation) is compared with FCL's bare scene; margins are tested
# explicitly, so the comparisons hold whatever default margin the collision checks adopt.
BARE = 0.0

# yourdfpy 0.0.60 calls a trimesh API that trimesh 4 deprecates; not ours to fix
pytestmark = pytest.mark.filterwarnings("ignore:.*Scene.dump:DeprecationWarning")


# ---- models ------------------------------------------------------------------------------

def kinds_model() -> WorldModel:
    """Every primitive type but the general quadric (tested on its own), and a residual obstacle."""
    prims = every_kind(convex_source="residual")
    for p in prims:
        object.__setattr__(p, "rms", 0.002)  # the margin tests inflate by k x rms
    return WorldModel(prims)


@pytest.fixture(scope="module")
def models():
    from fixtures.scenes import load_scene
    from worldmodel.build import build_model
    from worldmodel.io import load_scan

    corner = build_model(load_scene("corner", seed=0).scan, seed=0)
    mug = build_model(load_scan(fixtures.MUG_SCAN), seed=0)
    return {"corner": corner, "mug": mug, "kinds": kinds_model()}


def _display_mesh(prim) -> trimesh.Trimesh | None:
    if isinstance(prim, Plane) and len(prim.polygon) < 3:
        return None
    m = prim.to_mesh()
    return trimesh.Trimesh(np.asarray(m.vertices), np.asarray(m.faces), process=False)


def probe_points(model: WorldModel, seed: int = 0) -> np.ndarray:
    """NEAR points within 2 cm of the primitives' display surfaces (their own meshes, not
    the exporters'), FREE points uniform in the model's box grown by 10 %."""
    rng = np.random.default_rng(seed)
    meshes = [m for m in (_display_mesh(p) for p in model.primitives) if m is not None and len(m.faces)]
    area = np.array([m.area for m in meshes])
    # every primitive gets probes, big ones more
    counts = np.maximum(40, (NEAR * area / area.sum()).astype(int))
    pts = []
    for m, n in zip(meshes, counts):
        p, fi = trimesh.sample.sample_surface(m, int(n), seed=int(rng.integers(2**31)))
        pts.append(p + m.face_normals[fi] * rng.uniform(-0.02, 0.02, (len(p), 1)))
    near = np.vstack(pts)
    near = near[rng.permutation(len(near))[:NEAR]]
    allv = np.vstack([m.vertices for m in meshes])
    lo, hi = allv.min(axis=0), allv.max(axis=0)
    pad = 0.1 * (hi - lo) + 0.01
    return np.vstack([near, rng.uniform(lo - pad, hi + pad, (FREE, 3))])


_FCL_CACHE: dict = {}


def fcl_inside(name: str, model: WorldModel, pts: np.ndarray, margin: float = 0.0) -> np.ndarray:
    key = (name, margin, pts.shape, float(pts.sum()))
    if key not in _FCL_CACHE:
        scene = model_scene(model, margin=margin)
        _FCL_CACHE[key] = scene.collide_batch(make_robot(f"sphere:{PROBE_RADIUS}"), pts)
    return _FCL_CACHE[key]


@pytest.fixture(scope="module")
def probes(models):
    out = {}
    for name, model in models.items():
        pts = probe_points(model)
        out[name] = (pts, fcl_inside(name, model, pts, margin=BARE))
    return out


def _agreement(inside: np.ndarray, ref: np.ndarray) -> float:
    assert ref.any() and (~ref).any()  # the probes see both sides
    return float(np.mean(inside == ref))


MODELS = ["corner", "mug", "kinds"]


# ---- point-in-shape helpers for the parsed formats ------------------------------------------

def _inside_local(kind: str, local: np.ndarray, dims: dict) -> np.ndarray:
    if kind == "box":
        return np.all(np.abs(local) <= np.asarray(dims["half"]) + PROBE_RADIUS, axis=1)
    if kind == "sphere":
        return np.linalg.norm(local, axis=1) <= dims["radius"] + PROBE_RADIUS
    if kind == "cylinder":
        return ((np.linalg.norm(local[:, :2], axis=1) <= dims["radius"] + PROBE_RADIUS)
                & (np.abs(local[:, 2]) <= dims["half_height"] + PROBE_RADIUS))
    if kind == "ellipsoid":
        return np.sum((local / (np.asarray(dims["radii"]) + PROBE_RADIUS)) ** 2, axis=1) <= 1.0
    if kind == "mesh":
        return mesh_inside(dims["mesh"], local)
    raise AssertionError(kind)


def mesh_inside(mesh: trimesh.Trimesh, pts: np.ndarray) -> np.ndarray:
    """Points within PROBE_RADIUS of a closed mesh's solid (FCL's probe test).

    A convex mesh (every exported piece but a quadric patch's slab) by its face planes, the
    others by trimesh's ray test (which misses points within float noise of thin slabs)."""
    if mesh.is_convex:
        from scipy.spatial import ConvexHull

        eq = ConvexHull(np.asarray(mesh.vertices)).equations
        return np.max(pts @ eq[:, :3].T + eq[:, 3], axis=1) <= PROBE_RADIUS
    return mesh.contains(pts)


def _to_local(pts: np.ndarray, world_from_local: np.ndarray) -> np.ndarray:
    inv = np.linalg.inv(world_from_local)
    return pts @ inv[:3, :3].T + inv[:3, 3]


def _pose_rpy(text: str) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    v = [float(x) for x in text.split()]
    t = np.eye(4)
    t[:3, :3] = Rotation.from_euler("xyz", v[3:6]).as_matrix()
    t[:3, 3] = v[:3]
    return t


# ---- URDF: PyBullet and yourdfpy -----------------------------------------------------------

# PyBullet gives every convex mesh it builds from a URDF a 1 mm collision margin (its
# gUrdfDefaultCollisionMargin): the reported distance is that much short for mesh links.
BULLET_MESH_MARGIN = 0.001


def pybullet_inside(urdf: Path, pts: np.ndarray) -> tuple[np.ndarray, int]:
    import pybullet as pb

    cid = pb.connect(pb.DIRECT)
    try:
        body = pb.loadURDF(str(urdf), useFixedBase=True, flags=pb.URDF_USE_IMPLICIT_CYLINDER, physicsClientId=cid)
        joints = pb.getNumJoints(body, physicsClientId=cid)
        names = [pb.getJointInfo(body, j, physicsClientId=cid)[12].decode() for j in range(joints)]
        kinds = {}
        for link in ET.parse(urdf).getroot().iter("link"):
            col = link.find("collision")
            if col is not None:
                kinds[link.get("name")] = col.find("geometry")[0].tag
        margin = np.array([BULLET_MESH_MARGIN if kinds.get(n) == "mesh" else 0.0 for n in names])
        shape = pb.createCollisionShape(pb.GEOM_SPHERE, radius=PROBE_RADIUS, physicsClientId=cid)
        probe = pb.createMultiBody(baseMass=0, baseCollisionShapeIndex=shape, physicsClientId=cid)
        inside = np.zeros(len(pts), dtype=bool)
        for i, q in enumerate(pts):
            pb.resetBasePositionAndOrientation(probe, q.tolist(), [0, 0, 0, 1], physicsClientId=cid)
            contacts = pb.getClosestPoints(body, probe, distance=0.0, physicsClientId=cid)
            inside[i] = any(c[8] + margin[c[3]] < 0 for c in contacts if c[3] >= 0)
        return inside, sum(1 for n in names if n in kinds)
    finally:
        pb.disconnect(cid)


@pytest.mark.parametrize("name", MODELS)
def test_urdf_loads_in_pybullet_and_yourdfpy_with_the_same_solids(models, probes, name, tmp_path):
    pytest.importorskip("pybullet")
    yourdfpy = pytest.importorskip("yourdfpy")
    model = models[name]
    r = export(model, tmp_path / "world.urdf", margin=BARE)
    pts, ref = probes[name]
    inside, collision_links = pybullet_inside(r.path, pts)
    solids = len(export_solids(model, margin=BARE))
    assert collision_links == solids == r.solids
    assert _agreement(inside, ref) >= AGREEMENT
    u = yourdfpy.URDF.load(str(r.path), build_collision_scene_graph=True, load_collision_meshes=True)
    links = {link.name: link for link in u.robot.links}
    assert len(links) == 1 + len(model.primitives) + solids  # world, one per primitive, one per solid
    assert sum(len(link.collisions) for link in u.robot.links) == solids
    assert len(u.collision_scene.geometry) == solids  # every mesh file found and read
    # the files' native shapes are the model's own
    for s in export_solids(model, margin=BARE):
        g = links[s.name].collisions[0].geometry
        if s.kind == "cylinder":
            assert g.cylinder.radius == pytest.approx(s.params["radius"], abs=1e-12)
            assert g.cylinder.length == pytest.approx(2 * s.params["half_height"], abs=1e-12)
        elif s.kind == "sphere":
            assert g.sphere.radius == pytest.approx(s.params["radius"], abs=1e-12)


def test_urdf_with_margin_matches_fcl_with_margin(models, probes, tmp_path):
    pytest.importorskip("pybullet")
    model = models["kinds"]
    pts, _ = probes["kinds"]
    ref = fcl_inside("kinds", model, pts, margin=5.0)  # 5 x 2 mm rms = 1 cm everywhere
    assert ref.mean() > probes["kinds"][1].mean() + 0.05  # the margin matters here
    r = export(model, tmp_path / "world.urdf", margin=5.0)
    inside, _ = pybullet_inside(r.path, pts)
    assert _agreement(inside, ref) >= AGREEMENT


# ---- MJCF: MuJoCo ----------------------------------------------------------------------------

def mujoco_inside(path: Path, pts: np.ndarray) -> np.ndarray:
    """A free probe body added to the loaded model, one collision pass per point."""
    import mujoco

    spec = mujoco.MjSpec.from_string(Path(path).read_text())
    body = spec.worldbody.add_body(name="__probe")
    body.add_freejoint()
    body.add_geom(name="__probe", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[PROBE_RADIUS, 0, 0], density=1e12)
    model = spec.compile()
    data = mujoco.MjData(model)
    inside = np.zeros(len(pts), dtype=bool)
    for i, q in enumerate(pts):
        data.qpos[:3] = q
        data.qpos[3:7] = (1, 0, 0, 0)
        mujoco.mj_kinematics(model, data)
        mujoco.mj_collision(model, data)
        inside[i] = any(data.contact[j].dist < 0 for j in range(data.ncon))
    return inside


@pytest.mark.parametrize("name", MODELS)
def test_mjcf_loads_in_mujoco_with_the_same_solids(models, probes, name, tmp_path):
    mujoco = pytest.importorskip("mujoco")
    model = models[name]
    r = export(model, tmp_path / "world.xml", margin=BARE)
    m = mujoco.MjModel.from_xml_path(str(r.path))
    assert m.ngeom == r.solids == len(export_solids(model, margin=BARE))
    assert m.nbody == 1 + len(model.primitives)
    assert m.nq == 0  # static: nothing moves
    pts, ref = probes[name]
    assert _agreement(mujoco_inside(r.path, pts), ref) >= AGREEMENT


def test_mjcf_with_margin_matches_fcl_with_margin(models, probes, tmp_path):
    mujoco = pytest.importorskip("mujoco")
    model = models["kinds"]
    pts, _ = probes["kinds"]
    ref = fcl_inside("kinds", model, pts, margin=5.0)
    r = export(model, tmp_path / "world.mjcf", margin=5.0)
    assert mujoco.MjModel.from_xml_path(str(r.path)).ngeom == r.solids
    assert _agreement(mujoco_inside(r.path, pts), ref) >= AGREEMENT


def test_mjcf_conventions(models, tmp_path):
    r = export(models["kinds"], tmp_path / "w.xml")
    root = ET.parse(r.path).getroot()
    assert root.find("compiler").get("angle") == "radian"
    geoms = {g.get("name"): g for g in root.iter("geom")}
    box = next(s for s in export_solids(models["kinds"]) if s.kind == "box")
    g = geoms[box.name]
    assert [float(x) for x in g.get("size").split()] == pytest.approx(box.params["half"], abs=1e-15)  # half sizes
    w, x, y, z = (float(v) for v in g.get("quat").split())
    from scipy.spatial.transform import Rotation

    assert Rotation.from_quat([x, y, z, w]).as_matrix() == pytest.approx(box.rotation, abs=1e-12)  # w first


# ---- half-spaces (planes without extent) ---------------------------------------------------------

def test_halfspace_is_a_plane_in_mujoco_and_a_large_box_elsewhere(models, tmp_path):
    """Checked against the half-space itself: FCL's broad phase cannot hold an unbounded
    half-space beside other objects (python-fcl crashes), so there is no FCL truth here."""
    mujoco = pytest.importorskip("mujoco")
    pytest.importorskip("pybullet")
    wall = Plane(id=8, normal=[0, 0.6, 0.8], offset=-0.5, polygon=np.zeros((0, 3)), rms=0.002)
    ball = Sphere(id=1, center=[0, 0, 1], radius=0.2, rms=0.002)
    model = WorldModel([ball, wall])
    rng = np.random.default_rng(5)
    pts = rng.uniform(-2, 2, (2000, 3))
    for margin in (0.0, 5.0):
        m = margin * 0.002
        truth = (pts @ wall.normal <= wall.offset + m) | (np.linalg.norm(pts - ball.center, axis=1) <= 0.2 + m)
        xml = export(model, tmp_path / "h.xml", margin=margin).path
        assert mujoco.MjModel.from_xml_path(str(xml)).geom_type.tolist().count(mujoco.mjtGeom.mjGEOM_PLANE) == 1
        assert np.mean(mujoco_inside(xml, pts) == truth) >= AGREEMENT
        urdf = export(model, tmp_path / "h.urdf", margin=margin).path
        assert np.mean(pybullet_inside(urdf, pts)[0] == truth) >= AGREEMENT
        g, _ = glb_inside(export(model, tmp_path / "h.glb", margin=margin).path, pts)
        assert np.mean(g == truth) >= AGREEMENT


# ---- glTF / GLB: trimesh and the Khronos validator ----------------------------------------------

def glb_inside(path: Path, pts: np.ndarray) -> tuple[np.ndarray, trimesh.Scene]:
    scene = trimesh.load(str(path), process=False)
    # the node transforms from the file include the root's turn of the scan frame to glTF's
    # Y-up frame: probe points (scan frame) are turned the same way first
    to_gltf = scene.graph["scan_frame"][0]
    g = trimesh.transform_points(pts, to_gltf)
    inside = np.zeros(len(pts), dtype=bool)
    for node in scene.graph.nodes_geometry:
        transform, geom = scene.graph[node]
        mesh = scene.geometry[geom]
        assert mesh.is_watertight, node
        inside |= mesh_inside(mesh, trimesh.transform_points(g, np.linalg.inv(transform)))
    return inside, scene


@pytest.mark.parametrize("name", MODELS)
def test_glb_loads_in_trimesh_with_the_same_solids(models, probes, name, tmp_path):
    model = models[name]
    r = export(model, tmp_path / "world.glb", margin=BARE)
    pts, ref = probes[name]
    inside, scene = glb_inside(r.path, pts)
    assert len(scene.graph.nodes_geometry) == r.solids == len(export_solids(model, margin=BARE))
    assert _agreement(inside, ref) >= AGREEMENT
    # one node per primitive named by type and id, the solids under it
    names = set(scene.graph.nodes)
    for p in model.primitives:
        assert f"{p.type}_{p.id}" in names


def test_glb_up_direction_becomes_gltf_y(models, probes, tmp_path, capsys):
    """--up names the scan frame's up (a camera's -Y, say); the root turns it onto +Y."""
    model_path = tmp_path / "m.json"
    models["kinds"].save(model_path)
    out = tmp_path / "w.glb"
    assert main(["export", str(model_path), "-o", str(out), "--up=0,-1,0"]) == 0
    pts, ref = probes["kinds"]
    inside, scene = glb_inside(out, pts)
    turn = scene.graph["scan_frame"][0]
    assert turn[:3, :3] @ [0, -1, 0] == pytest.approx([0, 1, 0], abs=1e-12)
    assert _agreement(inside, ref) >= AGREEMENT
    _assert_bad(capsys, ["export", str(model_path), "-o", str(tmp_path / "x.glb"), "--up=0,0,0"], tmp_path, "up")


def test_gltf_json_structure_units_and_colours(models, tmp_path):
    model = models["kinds"]
    r = export(model, tmp_path / "world.gltf")
    doc = json.loads(r.path.read_text())
    nodes = doc["nodes"]
    by_name = {n.get("name"): n for n in nodes}
    root = doc["scenes"][doc.get("scene", 0)]["nodes"]
    assert len(root) == 1
    top = nodes[root[0]]
    frame = nodes[top["children"][0]] if "matrix" not in top else top
    m = np.array(frame["matrix"]).reshape(4, 4).T  # glTF matrices are column-major
    assert m[:3, :3] @ np.array([0, 0, 1.0]) == pytest.approx([0, 1, 0])  # scan +Z -> glTF +Y
    assert {f"{p.type}_{p.id}" for p in model.primitives} <= set(by_name)
    colours = {tuple(np.round(mat["pbrMetallicRoughness"]["baseColorFactor"], 2)) for mat in doc["materials"]}
    assert len(colours) >= 5  # by primitive type, residual grey
    assert doc["buffers"][0]["uri"].startswith("data:")  # a single self-contained file


@pytest.fixture(scope="session")
def gltf_validator(request, tmp_path_factory):
    """The Khronos glTF validator (npm ``gltf-validator``), installed once into pytest's cache
    (a temporary folder when the cache is off)."""
    node, npm = shutil.which("node"), shutil.which("npm")
    if not node or not npm:
        pytest.skip("node/npm are not installed: the Khronos glTF validator (npm gltf-validator) cannot run")
    cache = getattr(request.config, "cache", None)
    d = Path(cache.mkdir("gltf-validator")) if cache is not None else tmp_path_factory.mktemp("gltf-validator")
    if not (d / "node_modules" / "gltf-validator" / "package.json").exists():
        subprocess.run([npm, "install", "--no-audit", "--no-fund", "--silent", "--prefix", str(d),
                        "gltf-validator@2.0.0-dev.3.10"], check=True, capture_output=True, timeout=300)
    script = d / "validate.js"
    script.write_text(
        "const v = require('gltf-validator'); const fs = require('fs');\n"
        "const path = process.argv[2];\n"
        "v.validateBytes(new Uint8Array(fs.readFileSync(path)), {uri: path})\n"
        "  .then(r => console.log(JSON.stringify(r))).catch(e => { console.error(e); process.exit(1); });\n")
    return node, script, d


@pytest.mark.parametrize("suffix", [".glb", ".gltf"])
def test_khronos_validator_finds_no_errors(models, gltf_validator, suffix, tmp_path):
    node, script, d = gltf_validator
    r = export(models["kinds"], tmp_path / f"world{suffix}")
    out = subprocess.run([node, str(script), str(r.path)], check=True, capture_output=True, text=True, timeout=120,
                         env={"NODE_PATH": str(d / "node_modules"), "PATH": str(Path(node).parent)})
    report = json.loads(out.stdout)
    issues = report["issues"]
    assert issues["numErrors"] == 0, [m for m in issues["messages"] if m["severity"] == 0]
    assert report["info"]["totalVertexCount"] > 0
    assert issues["numWarnings"] == 0, [m for m in issues["messages"] if m["severity"] == 1]


# ---- SDF: parsed geometry ------------------------------------------------------------------------

def sdf_inside(path: Path, pts: np.ndarray) -> tuple[np.ndarray, int, ET.Element]:
    root = ET.parse(path).getroot()
    inside = np.zeros(len(pts), dtype=bool)
    n = 0
    for col in root.iter("collision"):
        n += 1
        pose = _pose_rpy(col.find("pose").text)
        geom = col.find("geometry")[0]
        local = _to_local(pts, pose)
        if geom.tag == "box":
            dims = {"half": np.array([float(x) for x in geom.find("size").text.split()]) / 2}
        elif geom.tag == "sphere":
            dims = {"radius": float(geom.find("radius").text)}
        elif geom.tag == "cylinder":
            dims = {"radius": float(geom.find("radius").text), "half_height": float(geom.find("length").text) / 2}
        elif geom.tag == "ellipsoid":
            dims = {"radii": [float(x) for x in geom.find("radii").text.split()]}
        else:
            assert geom.tag == "mesh"
            mesh = trimesh.load(str(path.parent / geom.find("uri").text))  # STL: a triangle soup, merged
            assert mesh.is_watertight
            dims = {"mesh": mesh}
        inside |= _inside_local(geom.tag, local, dims)
    return inside, n, root


@pytest.mark.parametrize("name", MODELS)
def test_sdf_geometry_is_the_same_solids(models, probes, name, tmp_path):
    model = models[name]
    r = export(model, tmp_path / "world.sdf", margin=BARE)
    pts, ref = probes[name]
    inside, n, root = sdf_inside(r.path, pts)
    assert root.tag == "sdf" and float(root.get("version")) >= 1.9
    world = root.find("world")
    sdf_model = world.find("model")
    assert sdf_model.find("static").text == "true"
    assert len(sdf_model.findall("link")) == len(model.primitives)
    assert n == r.solids == len(export_solids(model, margin=BARE))
    assert len(list(root.iter("visual"))) == n
    assert _agreement(inside, ref) >= AGREEMENT
    _check_sdf_nesting(root)


# The elements the exporter uses and where SDFormat 1.9's specification allows them
# (sdformat.org/spec?ver=1.9: world.sdf, model.sdf, link.sdf, collision.sdf, visual.sdf,
# geometry.sdf, box/sphere/cylinder/ellipsoid/mesh_shape.sdf, material.sdf).
SDF_CHILDREN = {
    "sdf": {"world"}, "world": {"model"}, "model": {"static", "link"},
    "link": {"collision", "visual"}, "collision": {"pose", "geometry"}, "visual": {"pose", "geometry", "material"},
    "geometry": {"box", "sphere", "cylinder", "ellipsoid", "mesh"}, "box": {"size"}, "sphere": {"radius"},
    "cylinder": {"radius", "length"}, "ellipsoid": {"radii"}, "mesh": {"uri"}, "material": {"ambient", "diffuse"},
}
SDF_NUMBERS = {"size": 3, "radius": 1, "length": 1, "radii": 3, "pose": 6, "ambient": 4, "diffuse": 4}


def _check_sdf_nesting(e: ET.Element) -> None:
    allowed = SDF_CHILDREN.get(e.tag, set())
    for c in e:
        assert c.tag in allowed, f"<{c.tag}> inside <{e.tag}>"
        if c.tag in SDF_NUMBERS:
            values = [float(x) for x in c.text.split()]
            assert len(values) == SDF_NUMBERS[c.tag] and all(map(math.isfinite, values)), c.tag
        _check_sdf_nesting(c)
    if e.tag in ("collision", "visual", "link", "model", "world"):
        assert e.get("name"), e.tag


# ---- MoveIt .scene: strict reader, round trip, parsed geometry ----------------------------------

def scene_inside(scene, pts: np.ndarray) -> np.ndarray:
    inside = np.zeros(len(pts), dtype=bool)
    for obj in scene.objects:
        for sh in obj.shapes:
            local = _to_local(pts, sh.world)
            if sh.type == "box":
                dims = {"half": sh.dims / 2}
            elif sh.type == "sphere":
                dims = {"radius": sh.dims[0]}
            elif sh.type == "cylinder":
                dims = {"radius": sh.dims[0], "half_height": sh.dims[1] / 2}
            else:
                assert sh.type == "mesh"
                mesh = trimesh.Trimesh(sh.vertices, sh.triangles, process=False)
                if not mesh.is_watertight:
                    continue  # a surface (a quadric patch): MoveIt and our FCL scene collide its triangles
                dims = {"mesh": mesh}
            inside |= _inside_local(sh.type if sh.type != "mesh" else "mesh", local, dims)
    return inside


@pytest.mark.parametrize("name", MODELS)
def test_scene_round_trips_and_holds_the_same_solids(models, probes, name, tmp_path):
    model = models[name]
    r = export(model, tmp_path / "world.scene", margin=BARE)
    scene = read_scene(r.path)
    solids = export_solids(model, margin=BARE)
    assert scene.new_format and scene.name == "worldmodel"
    assert [o.id for o in scene.objects] == list(dict.fromkeys(s.primitive_name for s in solids))
    assert scene.shape_count == r.solids == len(solids)
    shapes = [sh for o in scene.objects for sh in o.shapes]
    for s, sh in zip(solids, shapes):  # numbers round-trip exactly (repr)
        assert sh.color == pytest.approx(s.color, abs=0)
        if s.kind in ("box", "sphere", "cylinder"):
            assert sh.type == s.kind
            assert sh.world[:3, 3] == pytest.approx(s.translation, abs=0)
            assert sh.world[:3, :3] == pytest.approx(s.rotation, abs=1e-12)
            want = {"box": 2 * np.asarray(s.params.get("half", 0)), "sphere": [s.params.get("radius")],
                    "cylinder": [s.params.get("radius"), 2 * s.params.get("half_height", 0)]}[s.kind]
            assert sh.dims == pytest.approx(want, abs=0)
    pts, ref = probes[name]
    assert _agreement(scene_inside(scene, pts), ref) >= AGREEMENT
    # the writer's output is a fixed point of read -> write
    text = r.path.read_text()
    assert parse_scene(text).objects[0].shapes[0].dims == pytest.approx(scene.objects[0].shapes[0].dims, abs=0)


GOOD = "demo\n* box1\n0 0 0\n0 0 0 1\n1\nbox\n1 2 3\n0 0 0.5\n0 0 0 1\n0.5 0.5 0.5 1\n0\n.\n"
MALFORMED = {
    "empty": "",
    "no end marker": GOOD[:-2],
    "unknown shape": GOOD.replace("box\n1 2 3", "torus\n1 2 3"),
    "short box": GOOD.replace("1 2 3", "1 2"),
    "not a number": GOOD.replace("1 2 3", "1 two 3"),
    "non-finite": GOOD.replace("1 2 3", "1 nan 3"),
    "negative size": GOOD.replace("1 2 3", "1 -2 3"),
    "not a unit quaternion": GOOD.replace("0 0 0.5\n0 0 0 1", "0 0 0.5\n0 0 0 2"),
    "bad shape count": GOOD.replace("\n1\nbox", "\nx\nbox"),
    "too few shapes": GOOD.replace("\n1\nbox", "\n2\nbox"),
    "bad colour": GOOD.replace("0.5 0.5 0.5 1", "0.5 0.5 1"),
    "bad marker": GOOD.replace("* box1", "# box1"),
    "text after end": GOOD + "* more\n",
    "duplicate id": GOOD.replace("0\n.\n", "0\n* box1\n0 0 0\n0 0 0 1\n0\n0\n.\n"),
    "mesh index out of range": "s\n* m\n0 0 0\n0 0 0 1\n1\nmesh\n3 1\n0 0 0\n1 0 0\n0 1 0\n0 1 3\n"
                               "0 0 0\n0 0 0 1\n0 0 0 0\n0\n.\n",
    "mesh missing vertex": "s\n* m\n0 0 0\n0 0 0 1\n1\nmesh\n3 1\n0 0 0\n1 0 0\n0 1 2\n0 0 0\n0 0 0 1\n0 0 0 0\n0\n.\n",
}


def test_reader_accepts_the_grammar_and_the_old_format():
    s = parse_scene(GOOD)
    sh = s.objects[0].shapes[0]
    assert (s.name, s.objects[0].id, sh.type) == ("demo", "box1", "box")
    assert sh.world[:3, 3] == pytest.approx([0, 0, 0.5]) and list(sh.color) == [0.5, 0.5, 0.5, 1]
    # the old format: no object pose, no subframe count (MoveIt tells them apart the same way)
    old = parse_scene("old\n* cyl\n1\ncylinder\n0.1 0.5\n1 2 3\n0 0 0.7071067811865476 0.7071067811865476\n0 0 0 0\n.\n")
    assert not old.new_format
    c = old.objects[0].shapes[0]
    assert list(c.dims) == [0.1, 0.5] and c.world[:3, :3] @ [1, 0, 0] == pytest.approx([0, 1, 0])
    # an object pose offsets its shapes; subframes are read
    posed = parse_scene(GOOD.replace("* box1\n0 0 0", "* box1\n1 0 0").replace("0\n.\n", "1\ntip\n0 0 1\n0 0 0 1\n.\n"))
    assert posed.objects[0].shapes[0].world[:3, 3] == pytest.approx([1, 0, 0.5])
    assert posed.objects[0].subframes["tip"][:3, 3] == pytest.approx([0, 0, 1])


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_reader_rejects_malformed_files(case, tmp_path, capsys):
    path = tmp_path / "bad.scene"
    path.write_text(MALFORMED[case])
    with pytest.raises(InputError, match=r"bad\.scene: line \d+: "):
        read_scene(path)
    assert main(["export", "--check", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "bad.scene" in err[0]


def test_check_summarises_a_good_scene(models, tmp_path, capsys):
    r = export(models["kinds"], tmp_path / "w.scene")
    assert main(["export", "--check", str(r.path)]) == 0
    out = capsys.readouterr().out
    assert f"{len(models['kinds'].primitives)} objects, {r.solids} shapes" in out


# ---- USD: usd-core -------------------------------------------------------------------------------

def usd_inside(path: Path, pts: np.ndarray):
    from pxr import Usd, UsdGeom, UsdPhysics

    stage = Usd.Stage.Open(str(path))
    assert stage is not None
    inside = np.zeros(len(pts), dtype=bool)
    gprims = [p for p in stage.Traverse() if p.IsA(UsdGeom.Gprim)]
    cache = UsdGeom.XformCache()
    for prim in gprims:
        assert prim.HasAPI(UsdPhysics.CollisionAPI), prim.GetPath()
        world = np.array(cache.GetLocalToWorldTransform(prim)).T  # USD: row vectors
        local = _to_local(pts, world)
        if prim.IsA(UsdGeom.Cube):
            dims = {"half": np.full(3, UsdGeom.Cube(prim).GetSizeAttr().Get() / 2)}
            kind = "box"
        elif prim.IsA(UsdGeom.Sphere):
            dims = {"radii": np.full(3, UsdGeom.Sphere(prim).GetRadiusAttr().Get())}
            kind = "ellipsoid"  # a sphere under a scale op
        elif prim.IsA(UsdGeom.Cylinder):
            c = UsdGeom.Cylinder(prim)
            assert c.GetAxisAttr().Get() == "Z"
            dims = {"radius": c.GetRadiusAttr().Get(), "half_height": c.GetHeightAttr().Get() / 2}
            kind = "cylinder"
        else:
            m = UsdGeom.Mesh(prim)
            v = np.array(m.GetPointsAttr().Get(), dtype=np.float64)
            f = np.array(m.GetFaceVertexIndicesAttr().Get()).reshape(-1, 3)
            assert set(m.GetFaceVertexCountsAttr().Get()) == {3}
            assert prim.HasAPI(UsdPhysics.MeshCollisionAPI)
            dims = {"mesh": trimesh.Trimesh(v, f, process=False)}
            kind = "mesh"
        inside |= _inside_local(kind, local, dims)
    return inside, stage, gprims


@pytest.mark.parametrize("name", MODELS)
def test_usd_opens_with_the_same_solids(models, probes, name, tmp_path):
    pytest.importorskip("pxr")
    from pxr import UsdGeom

    model = models[name]
    r = export(model, tmp_path / ("world.usda" if name != "mug" else "world.usd"), margin=BARE)
    pts, ref = probes[name]
    inside, stage, gprims = usd_inside(r.path, pts)
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.z
    assert stage.GetDefaultPrim().GetPath() == "/World"
    assert len(gprims) == r.solids == len(export_solids(model, margin=BARE))
    assert len(stage.GetDefaultPrim().GetChildren()) == len(model.primitives)
    assert _agreement(inside, ref) >= AGREEMENT


def test_usd_without_usd_core_names_the_extra(models, tmp_path, monkeypatch, capsys):
    import builtins

    real_import = builtins.__import__

    def no_pxr(name, *args, **kwargs):
        if name == "pxr" or name.startswith("pxr."):
            raise ImportError("No module named 'pxr'")
        return real_import(name, *args, **kwargs)

    model_path = tmp_path / "m.json"
    models["kinds"].save(model_path)
    monkeypatch.setattr(builtins, "__import__", no_pxr)
    assert main(["export", str(model_path), "-o", str(tmp_path / "w.usda")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "worldmodel[export]" in err[0]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.json"]


# ---- quadric patches -----------------------------------------------------------------------------

def _patch_model() -> WorldModel:
    # a saddle patch z = 0.5 + (x^2 - y^2) / 2 over |x|, |y| <= 0.3
    q = Quadric(id=0, coefficients=[0.5, -0.5, 0, 0, 0, 0, 0, 0, -0.5, 0.5], bounds=[[-0.3, -0.3, 0.3], [0.3, 0.3, 0.7]])
    object.__setattr__(q, "rms", 0.002)
    return WorldModel([q])


def test_quadric_patch_becomes_a_slab_in_every_format(tmp_path):
    """FCL collides a patch as its surface (two sheets +-margin). Exports make it the slab
    between the sheets (plane_thickness / 2 without margin): on the surface is inside,
    further than the half thickness is outside."""
    mujoco = pytest.importorskip("mujoco")
    model = _patch_model()
    (solid,) = export_solids(model, margin=BARE)
    assert solid.kind == "patch"
    h = solid.params["half_thickness"]
    world = solid.params["vertices"] + solid.translation
    inner = np.max(np.abs(world[:, :2]), axis=1) < 0.28  # away from the rim (the slab's side walls)
    normals = trimesh.Trimesh(solid.params["vertices"], solid.params["faces"], process=False).vertex_normals
    surface, normals = world[inner][::5], normals[inner][::5]
    ref = fcl_inside("patch", model, surface, margin=BARE)
    assert ref.all()  # the patch's own vertices touch FCL's surface
    away = surface + 3 * h * normals
    r = export(model, tmp_path / "p.xml", margin=BARE)
    m = mujoco.MjModel.from_xml_path(str(r.path))
    assert len(solid.params["faces"]) * 0.8 < m.ngeom <= len(solid.params["faces"])  # a prism per triangle, no slivers
    assert mujoco_inside(r.path, surface).mean() > 0.99
    assert not mujoco_inside(r.path, away).any()
    g, _ = glb_inside(export(model, tmp_path / "p.glb", margin=BARE).path, np.vstack([surface, away]))
    assert g[:len(surface)].mean() > 0.99 and not g[len(surface):].any()
    scene = read_scene(export(model, tmp_path / "p.scene", margin=BARE).path)
    sh = scene.objects[0].shapes[0]
    assert sh.type == "mesh" and len(sh.triangles) == len(solid.params["faces"])  # the surface, as FCL has it
    for suffix in (".urdf", ".sdf", ".usda"):
        assert export(model, tmp_path / f"p{suffix}").solids == 1


# ---- command line, Python API, bad input ---------------------------------------------------------

def test_python_api_is_callable_after_submodule_imports(models, tmp_path):
    import sys

    import worldmodel.export.urdf  # binds the package to the name worldmodel.export

    r = worldmodel.export(models["kinds"], tmp_path / "w.urdf")
    assert r.format == "urdf" and r.path.exists()
    assert all(f.exists() for f in r.files) and len(r.files) > 1
    # a fresh process: the lazy attribute, before any submodule is imported
    code = ("import worldmodel, sys; from worldmodel.primitives import Sphere; "
            "r = worldmodel.export([Sphere(id=0, center=[0, 0, 0], radius=1)], sys.argv[1]); print(r.format, r.solids)")
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path / "s.glb")], capture_output=True, text=True,
                         check=True, timeout=120)
    assert out.stdout.split() == ["glb", "1"]


@pytest.mark.parametrize("suffix, fmt", [(".urdf", "urdf"), (".sdf", "sdf"), (".xml", "mjcf"), (".mjcf", "mjcf"),
                                         (".scene", "scene"), (".glb", "glb"), (".gltf", "glb"), (".usda", "usd"),
                                         (".usd", "usd")])
def test_cli_format_from_suffix(models, tmp_path, suffix, fmt, capsys):
    model_path = tmp_path / "m.json"
    models["kinds"].save(model_path)
    out = tmp_path / f"world{suffix}"
    assert main(["--quiet", "export", str(model_path), "-o", str(out)]) == 0
    assert f"{out}: {fmt}," in capsys.readouterr().out
    assert out.exists()
    leftovers = [p.name for p in tmp_path.iterdir() if p.name.startswith(".")]
    assert leftovers == []


def test_cli_format_option_overrides_the_suffix(models, tmp_path):
    import mujoco

    model_path = tmp_path / "m.json"
    models["kinds"].save(model_path)
    out = tmp_path / "world.txt"
    assert main(["export", str(model_path), "-o", str(out), "--format", "mjcf"]) == 0
    assert mujoco.MjModel.from_xml_string(out.read_text()).ngeom == len(export_solids(models["kinds"]))


def test_cli_margin_options_pass_through(models, tmp_path):
    model_path = tmp_path / "m.json"
    models["kinds"].save(model_path)
    sizes = {}
    for flag in (["--no-margin"], ["--margin", "5"]):
        out = tmp_path / f"w{len(flag)}.xml"
        assert main(["export", str(model_path), "-o", str(out), *flag]) == 0
        g = {e.get("name"): e for e in ET.parse(out).getroot().iter("geom")}
        sizes[len(flag)] = float(g["sphere_3_0"].get("size"))
    assert sizes[1] == pytest.approx(0.2, abs=1e-12)
    assert sizes[2] == pytest.approx(0.2 + 5 * 0.002, abs=1e-12)  # radius + 5 x rms, as FCL
    with pytest.raises(SystemExit) as e:
        main(["export", str(model_path), "-o", str(tmp_path / "x.xml"), "--margin", "1", "--no-margin"])
    assert e.value.code == 2


def _snapshot(directory: Path) -> dict:
    return {p.relative_to(directory): (p.read_bytes() if p.is_file() else None) for p in directory.rglob("*")}


def _assert_bad(capsys, argv, directory, needle):
    before = _snapshot(directory)
    capsys.readouterr()
    try:
        code = main(argv)
    except SystemExit as e:  # argparse usage errors
        code = e.code
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2
    assert len(err) == 1 and needle in err[0], err
    assert "Traceback" not in err[0]
    assert _snapshot(directory) == before


def test_bad_input_exit_2_one_line_nothing_written(models, tmp_path, capsys):
    model_path = tmp_path / "m.json"
    models["kinds"].save(model_path)
    m = str(model_path)
    _assert_bad(capsys, ["export", m, "-o", str(tmp_path / "world.obj")], tmp_path, "world.obj")
    _assert_bad(capsys, ["export", m, "-o", str(tmp_path / "world")], tmp_path, "suffix")
    _assert_bad(capsys, ["export", m, "-o", str(tmp_path / "w.urdf"), "--format", "dae"], tmp_path, "--format")
    (tmp_path / "file").write_text("x")
    _assert_bad(capsys, ["export", m, "-o", str(tmp_path / "file" / "w.urdf")], tmp_path, "w.urdf")
    (tmp_path / "adir.urdf").mkdir()
    _assert_bad(capsys, ["export", m, "-o", str(tmp_path / "adir.urdf")], tmp_path, "adir.urdf")
    empty = tmp_path / "empty.json"
    WorldModel([]).save(empty)
    _assert_bad(capsys, ["export", str(empty), "-o", str(tmp_path / "e.urdf")], tmp_path, "empty.json: the model has no")
    _assert_bad(capsys, ["export", str(tmp_path / "missing.json"), "-o", str(tmp_path / "x.urdf")], tmp_path,
                "missing.json")
    _assert_bad(capsys, ["export", m, "-o", str(tmp_path / "x.xml"), "--plane-thickness", "0"], tmp_path,
                "plane_thickness")
    _assert_bad(capsys, ["export", m], tmp_path, "--output")
    _assert_bad(capsys, ["export", m, "-o", m, "--format", "urdf"], tmp_path, "overwrite the input")
    with pytest.raises(InputError, match="no primitives"):
        export([], tmp_path / "x.glb")


def test_multi_file_export_is_atomic(models, tmp_path, monkeypatch):
    """A failure while writing mesh files leaves nothing; a re-export replaces the old meshes whole."""
    from worldmodel.export import urdf

    model = models["kinds"]
    r = export(model, tmp_path / "w.urdf")
    stale = tmp_path / "w_meshes" / "stale.stl"
    stale.write_bytes(b"old")
    before = _snapshot(tmp_path)
    calls = []
    real = urdf.write_stl

    def failing(path, v, f):
        calls.append(path)
        if len(calls) == 3:
            raise OSError(28, "No space left on device")
        real(path, v, f)

    monkeypatch.setattr(urdf, "write_stl", failing)
    with pytest.raises(OSError):
        export(model, tmp_path / "w.urdf", margin=5.0)
    assert _snapshot(tmp_path) == before  # old export untouched, no temporary folder left
    monkeypatch.setattr(urdf, "write_stl", real)
    r2 = export(model, tmp_path / "w.urdf", margin=5.0)
    assert not stale.exists() and r2.path.read_text() != before[Path("w.urdf")].decode()
    names = {p.name for p in (tmp_path / "w_meshes").iterdir()}
    assert names == {f.name for f in r2.files[1:]}
    assert {p.name for p in tmp_path.iterdir()} == {"w.urdf", "w_meshes"}
    assert r.files[0] == r2.files[0]


def test_demo_writes_the_three_worlds(monkeypatch, tmp_path):
    """The demo's export stage writes world.urdf, world.xml and world.glb beside model.json."""
    import worldmodel.demo as demo

    model = kinds_model()
    st = demo._Stages()
    monkeypatch.setattr("worldmodel.build.build_model", lambda scan, seed=0, raw_triangles=None: model)
    monkeypatch.setattr("worldmodel.mesh.triangulate_scan",
                        lambda scan: (np.zeros((3, 3)), np.array([[0, 1, 2]])))
    monkeypatch.setattr("worldmodel.mesh.save_mesh", lambda path, v, f: Path(path).write_bytes(b""))
    # the planning layer's stages answer without planning: this test is about the export stage
    hooks = SimpleNamespace(plan=lambda *a: "not planned here", preview=lambda *a, **k: "<html></html>")
    demo._scene_pipeline(st, tmp_path, "kinds", None, None, hooks)
    d = tmp_path / "kinds"
    for name in ("world.urdf", "world.xml", "world.glb"):
        assert (d / name).stat().st_size > 0
    assert ("kinds: export", "ok") == st.rows[2][:2]
    # glTF up is the biggest plane's normal (the floor), on the sensor's side
    turn = trimesh.load(str(d / "world.glb")).graph["scan_frame"][0]
    assert turn[:3, :3] @ [0, 0, 1] == pytest.approx([0, 1, 0], abs=1e-12)
