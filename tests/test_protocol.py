"""The written interfaces hold: the checkers offer every method of the Checker protocol
with its parameters, every robot type offers every member of RobotLike, the collision layer
imports no robot, benchmark, preview or command module, and nothing imports a private name
of planning.kernels."""

import ast
import inspect
from pathlib import Path

import pytest

from planning.collision import (
    BatchCollider,
    Checker,
    CollisionScene,
    FastChecker,
    LocalizingChecker,
    RawScanChecker,
    RobotLike,
)
from planning.robots import make_robot

ROOT = Path(__file__).resolve().parents[1]


def _members(protocol) -> dict[str, object]:
    """The members a protocol declares: its methods and its annotated attributes."""
    out = {name: value for name, value in vars(protocol).items()
           if inspect.isfunction(value) and not name.startswith("_")}
    out.update({name: None for name in getattr(protocol, "__annotations__", {})})
    return out


def _parameters(fn) -> list[str]:
    return list(inspect.signature(fn).parameters)


@pytest.mark.parametrize("cls", [CollisionScene, FastChecker])
def test_checkers_offer_the_checker_protocol(cls):
    for name, method in _members(Checker).items():
        if method is None:
            continue  # attributes: set per instance (``name``), checked below
        impl = getattr(cls, name, None)
        assert impl is not None, f"{cls.__name__} lacks {name}"
        assert _parameters(impl) == _parameters(method), (cls.__name__, name)
    for name, method in _members(BatchCollider).items():
        assert _parameters(getattr(cls, name)) == _parameters(method)


def test_checker_instances_have_a_name():
    from worldmodel.primitives import Sphere

    model = [Sphere(center=[0, 0, 0], radius=0.2)]
    from planning.collision import model_scene

    assert model_scene(model).name == "model" and FastChecker(model).name == "model-fast"


def test_the_raw_scan_checker_localizes():
    import numpy as np

    raw = RawScanChecker(np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]), np.array([[0, 1, 2]]))
    assert isinstance(raw, LocalizingChecker)
    assert not isinstance(FastChecker([]), LocalizingChecker)  # it has no localized()
    for name, method in _members(LocalizingChecker).items():
        assert _parameters(getattr(RawScanChecker, name)) == _parameters(method)


@pytest.mark.parametrize("spec", ["sphere:0.1", "box:0.3,0.2,0.1", "panda"])
def test_robots_offer_the_robot_protocol(spec):
    robot = make_robot(spec)
    for name, method in _members(RobotLike).items():
        assert hasattr(robot, name), f"{spec} lacks {name}"
        if method is not None:
            assert _parameters(getattr(type(robot), name)) == _parameters(method), (spec, name)
    # the types the fused kernels know build their program themselves
    assert robot.kernel_program() is not None


def _imports(path: Path) -> list[tuple[str, list[str]]]:
    """(module, imported names) of every import in a file, relative ones resolved."""
    tree = ast.parse(path.read_text())
    package = ".".join(path.relative_to(ROOT).with_suffix("").parts[:-1])
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(a.name, []) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                parts = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(parts + ([base] if base else []))
            out.append((base, [a.name for a in node.names]))
    return out


def test_the_collision_layer_imports_no_robots_bench_preview_or_commands():
    banned = ("planning.robots", "planning.bench", "planning.preview", "planning.cli", "planning.commands",
              "planning.demo", "planning.planner", "planning.validate", "worldmodel.cli", "fixtures")
    files = sorted((ROOT / "planning" / "collision").glob("*.py"))
    assert len(files) >= 8
    for path in files:
        for module, _ in _imports(path):
            assert not module.startswith(banned), f"{path.name} imports {module}"


def test_no_private_kernel_name_is_imported():
    files = [p for d in ("planning", "tests", "benchmarks", "worldmodel") for p in (ROOT / d).rglob("*.py")]
    for path in files:
        for module, names in _imports(path):
            if module == "planning.kernels":
                assert not [n for n in names if n.startswith("_")], f"{path} imports {names} from planning.kernels"
