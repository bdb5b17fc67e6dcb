"""The launch file and the rviz2 config: installed by colcon, valid, consistent with the node."""

from __future__ import annotations

import ast
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from conftest import copy_package

pytestmark = [pytest.mark.integration, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[1]
LAUNCH = REPO / "launch" / "light3dpose.launch.py"
RVIZ = REPO / "config" / "light3dpose.rviz"
NODE_YAML = REPO / "config" / "node.yaml"


def _node_name() -> str:
    """The node's name (msgs.names.NODE_NAME: ROS-free, so importing it loads no rclpy)."""
    from light3dpose_ros.msgs.names import NODE_NAME

    return NODE_NAME


def _displays() -> dict[str, dict]:
    cfg = yaml.safe_load(RVIZ.read_text())
    return {d["Class"].split("/")[-1]: d for d in cfg["Visualization Manager"]["Displays"]}


@pytest.fixture(scope="module")
def installed(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """`colcon build` of a copy of the package into a temp dir; returns its install prefix."""
    root = tmp_path_factory.mktemp("colcon")
    copy_package(root / "src" / "light3dpose")
    colcon = Path(sys.executable).with_name("colcon")
    exe = str(colcon) if colcon.exists() else shutil.which("colcon")
    assert exe, "colcon not found (it is in requirements.txt: colcon-core, colcon-ros)"
    proc = subprocess.run(
        [
            exe,
            "--log-base",
            str(root / "log"),
            "build",
            "--base-paths",
            str(root / "src"),
            "--build-base",
            str(root / "build"),
            "--install-base",
            str(root / "install"),
        ],
        cwd=root,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return root / "install" / "light3dpose"


def test_colcon_installs_launch_rviz_and_params(installed: Path):
    share = installed / "share" / "light3dpose"
    for rel in ("launch/light3dpose.launch.py", "config/light3dpose.rviz", "config/node.yaml"):
        assert (share / rel).is_file(), f"{rel} not installed under {share}"
        assert (share / rel).read_bytes() == (REPO / rel).read_bytes()
    assert (installed / "lib" / "light3dpose" / "node").is_file()  # what the launch file starts
    marker = installed / "share" / "ament_index" / "resource_index" / "packages" / "light3dpose"
    assert marker.is_file()


def test_ament_index_finds_the_share_dir_the_launch_file_uses(installed: Path):
    env = {**os.environ, "AMENT_PREFIX_PATH": str(installed)}
    code = "from ament_index_python.packages import get_package_share_directory as g; print(g('light3dpose'))"
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert Path(out.stdout.strip()) == installed / "share" / "light3dpose"


def test_launch_file_is_valid_python_with_generate_launch_description():
    tree = ast.parse(LAUNCH.read_text(), filename=str(LAUNCH))
    funcs = {n.name: n for n in tree.body if isinstance(n, ast.FunctionDef)}
    assert "generate_launch_description" in funcs
    assert not funcs["generate_launch_description"].args.args  # launch calls it with none
    compile(tree, str(LAUNCH), "exec")
    modules = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    modules |= {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    assert {"launch", "launch_ros.actions"} <= modules
    strings = {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)}
    # it starts our executable, under the node's own name, with the shipped files
    assert {"node", "node.yaml", "light3dpose.rviz", "rviz2"} <= strings
    assert _node_name() in strings
    overrides = next(
        ast.literal_eval(n.value)
        for n in tree.body
        if isinstance(n, ast.Assign) and any(getattr(t, "id", "") == "OVERRIDES" for t in n.targets)
    )
    params = yaml.safe_load(NODE_YAML.read_text())[_node_name()]["ros__parameters"]
    assert set(overrides) <= set(params), "launch overrides must be node parameters"


def test_rviz_config_shows_the_node_outputs_in_its_frame():
    cfg = yaml.safe_load(RVIZ.read_text())
    assert {"Panels", "Visualization Manager", "Window Geometry"} <= set(cfg)
    params = yaml.safe_load(NODE_YAML.read_text())[_node_name()]["ros__parameters"]
    assert cfg["Visualization Manager"]["Global Options"]["Fixed Frame"] == params["frame_id"]
    displays = _displays()
    assert {"Grid", "MarkerArray", "PoseArray", "TF"} <= set(displays)
    name = _node_name()
    assert displays["MarkerArray"]["Topic"]["Value"] == f"/{name}/markers"
    assert displays["PoseArray"]["Topic"]["Value"] == f"/{name}/poses"
    for kind in ("MarkerArray", "PoseArray"):  # the node publishes them reliable
        assert displays[kind]["Topic"]["Reliability Policy"] == "Reliable"
    assert all(d["Enabled"] for d in displays.values())
