"""The import direction of docs/architecture.md, checked over every module of the package.

Imports are read from the source (ast), relative ones resolved, so nothing is imported here.
"""
from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = "light3dpose_ros"
ROOT = Path(__file__).resolve().parents[1] / PKG

# Layers from the bottom up; a module imports only its own layer and the ones below.
LAYERS: dict[str, tuple[str, ...]] = {
    "base": ("types", "layout", "geometry", "calib", "textfiles", "letterbox", "config", "outfiles",
             "interrupts", "models"),
    "method": ("model", "decode", "synth", "split"),
    "inference": ("views2d", "runtime", "estimator", "sync", "tracker", "node_core", "media"),
    "tools": ("tools", "eval", "train", "mocap"),
    "shells": ("ros", "bags", "standalone", "calibrate", "cli"),
}
ORDER = list(LAYERS)
ROS_ROOTS = {"rclpy", "rosidl_runtime_py", "builtin_interfaces", "std_msgs", "sensor_msgs",
             "geometry_msgs", "visualization_msgs", "diagnostic_msgs", "tf2_msgs",
             "light3dpose_msgs"}
ROS_ALLOWED = ("ros.", "bags.play")     # module prefixes that may import ROS


def _modules() -> dict[str, Path]:
    out = {}
    for path in sorted(ROOT.rglob("*.py")):
        rel = path.relative_to(ROOT).with_suffix("")
        parts = list(rel.parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


def _imports(name: str, path: Path) -> set[str]:
    """Absolute module names imported by module `name` (package-relative for our own)."""
    is_pkg = path.name == "__init__.py"
    package = name.split(".") if is_pkg else name.split(".")[:-1]
    found: set[str] = set()
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        if isinstance(node, ast.Import):
            found |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - (node.level - 1)] if node.level > 1 else package
                mod = ".".join([PKG, *base, *([node.module] if node.module else [])])
                found |= {mod} if node.module else {f"{mod}.{a.name}".replace("..", ".")
                                                    for a in node.names}
            elif node.module:
                found.add(node.module)
    return found


def _layer(module: str) -> str:
    top = module.split(".")[0]
    for layer, names in LAYERS.items():
        if top in names:
            return layer
    raise AssertionError(f"{PKG}.{module} is in no layer of test_architecture.LAYERS: add it "
                         "(and to docs/architecture.md)")


MODULES = _modules()


@pytest.mark.parametrize("name", [m for m in MODULES if m])
def test_every_module_imports_down_and_ros_only_in_the_shell(name: str) -> None:
    layer = _layer(name)
    for imp in _imports(name, MODULES[name]):
        root = imp.split(".")[0]
        if root in ROS_ROOTS:
            assert (name + ".").startswith(ROS_ALLOWED) or name in ROS_ALLOWED, \
                f"{PKG}.{name} imports {imp}: ROS belongs under ros/ (or the bag player)"
        if root != PKG or imp == PKG:
            continue
        target = imp[len(PKG) + 1:]
        while target and target not in MODULES:       # `from .x import name` of a non-module
            target = target.rpartition(".")[0]
        assert target, f"{PKG}.{name} imports {imp}, which is not a module of the package"
        assert ORDER.index(_layer(target)) <= ORDER.index(layer), \
            f"{PKG}.{name} ({layer}) imports {PKG}.{target} ({_layer(target)}), a layer above"


def test_the_check_sees_relative_imports() -> None:
    """The resolver itself: estimator.py's relative imports come out as package modules."""
    imports = _imports("estimator", MODULES["estimator"])
    assert f"{PKG}.config" in imports and f"{PKG}.types" in imports
