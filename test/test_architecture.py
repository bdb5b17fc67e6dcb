"""The import direction of docs/architecture.md and the absence of import cycles, checked over
every module of the package.

Imports are read from the source (ast), relative ones resolved, so nothing is imported here.
Imports inside functions count like top-level ones: a cycle hidden in a function is still two
modules that each need the other.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PKG = "light3dpose_ros"
ROOT = Path(__file__).resolve().parents[1] / PKG

# Layers from the bottom up; a module imports only its own layer and the ones below.
LAYERS: dict[str, tuple[str, ...]] = {
    "base": (
        "types",
        "layout",
        "geometry",
        "calib",
        "textfiles",
        "letterbox",
        "config",
        "outfiles",
        "interrupts",
        "shipped",
    ),
    "method": ("model", "decode", "synth", "mapcodec"),
    "inference": ("views2d", "runtime", "estimator", "sync", "tracker", "node_core", "media"),
    "tools": ("tools", "eval", "train", "mocap"),
    "messages": ("msgs",),
    "shells": ("ros", "bags", "standalone", "calibrate", "cli"),
}
ORDER = list(LAYERS)
ROS_ROOTS = {
    "rclpy",
    "rosidl_runtime_py",
    "builtin_interfaces",
    "std_msgs",
    "sensor_msgs",
    "geometry_msgs",
    "visualization_msgs",
    "diagnostic_msgs",
    "tf2_msgs",
    "light3dpose_msgs",
}
ROS_ALLOWED = ("ros.", "bags.play")  # module prefixes that may import ROS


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
                found |= {mod} if node.module else {f"{mod}.{a.name}".replace("..", ".") for a in node.names}
            elif node.module:
                found.add(node.module)
                if node.module.split(".")[0] == PKG:  # `from pkg import module` too
                    found |= {f"{node.module}.{a.name}" for a in node.names}
    return found


def _target(imp: str, modules: dict[str, Path] | None = None) -> str:
    """The package module an absolute import `imp` of ours names ("" where none does)."""
    modules = MODULES if modules is None else modules
    target = imp[len(PKG) + 1 :]
    while target and target not in modules:  # `from .x import name` of a non-module
        target = target.rpartition(".")[0]
    return target


def _layer(module: str) -> str:
    top = module.split(".")[0]
    for layer, names in LAYERS.items():
        if top in names:
            return layer
    raise AssertionError(
        f"{PKG}.{module} is in no layer of test_architecture.LAYERS: add it (and to docs/architecture.md)"
    )


MODULES = _modules()


@pytest.mark.parametrize("name", [m for m in MODULES if m])
def test_every_module_imports_down_and_ros_only_in_the_shell(name: str) -> None:
    layer = _layer(name)
    for imp in _imports(name, MODULES[name]):
        root = imp.split(".")[0]
        if root in ROS_ROOTS:
            assert (name + ".").startswith(ROS_ALLOWED) or name in ROS_ALLOWED, (
                f"{PKG}.{name} imports {imp}: ROS belongs under ros/ (or the bag player)"
            )
        if root != PKG or imp == PKG:
            continue
        target = _target(imp)
        assert target, f"{PKG}.{name} imports {imp}, which is not a module of the package"
        assert ORDER.index(_layer(target)) <= ORDER.index(layer), (
            f"{PKG}.{name} ({layer}) imports {PKG}.{target} ({_layer(target)}), a layer above"
        )


def test_the_check_sees_relative_imports() -> None:
    """The resolver itself: estimator.py's relative imports come out as package modules."""
    imports = _imports("estimator", MODULES["estimator"])
    assert f"{PKG}.config" in imports and f"{PKG}.types" in imports


def import_graph(modules: dict[str, Path]) -> dict[str, set[str]]:
    """Module -> the package modules it imports (at any depth of its code), itself left out."""
    graph: dict[str, set[str]] = {}
    for name, path in modules.items():
        targets = set()
        for imp in _imports(name, path):
            if imp.split(".")[0] == PKG and imp != PKG:
                target = _target(imp, modules)
                if target and target != name:
                    targets.add(target)
        graph[name] = targets
    return graph


def cycles(graph: dict[str, set[str]]) -> list[tuple[str, ...]]:
    """The strongly connected components of more than one module (Tarjan), each sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found: list[tuple[str, ...]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(tuple(sorted(component)))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(found)


def test_no_import_cycle_between_modules() -> None:
    found = cycles(import_graph(MODULES))
    assert not found, (
        "import cycles between modules of the package (imports inside functions "
        "count): " + "; ".join(map(" <-> ".join, found))
    )


def test_the_cycle_check_finds_a_cycle_through_a_function_body(tmp_path: Path) -> None:
    """Three modules a -> b -> c -> a (relative and absolute imports, the last one inside a
    function), plus one that only imports down: the cycle is found, the bystander is not in it."""
    src = {
        "a": "from . import b\n",
        "b": f"from {PKG} import c\n",
        "c": "def f():\n    from .a import x\n    return x\n",
        "d": "from . import a\n",
    }
    modules = {}
    for name, text in src.items():
        (tmp_path / f"{name}.py").write_text(text)
        modules[name] = tmp_path / f"{name}.py"
    assert cycles(import_graph(modules)) == [("a", "b", "c")]
    (tmp_path / "c.py").write_text("x = 1\n")
    assert cycles(import_graph(modules)) == []
