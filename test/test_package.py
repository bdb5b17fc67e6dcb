"""The ament_python layout: colcon builds it, the ament index finds it, `ros2 run` would start it.

`ros2 run light3dpose node` looks up the package prefix in the ament index and runs
`<prefix>/lib/light3dpose/node`; this test checks exactly that on a colcon install.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tarfile
from pathlib import Path

import pytest
from conftest import REPO

pytestmark = [pytest.mark.integration, pytest.mark.slow]

VENV_BIN = Path(sys.executable).parent


def _copy_tracked_sources(dst: Path) -> None:
    files = subprocess.run(
        ["git", "ls-files", "-co", "--exclude-standard"], cwd=REPO, check=True, capture_output=True, text=True
    ).stdout.split()
    dst.mkdir(parents=True)
    tar = dst.parent / "src.tar"
    with tarfile.open(tar, "w") as tf:
        for f in files:
            if (REPO / f).is_file():
                tf.add(REPO / f, arcname=f)
    with tarfile.open(tar) as tf:
        tf.extractall(dst)


@pytest.fixture(scope="module")
def colcon_install(tmp_path_factory) -> Path:
    ws = tmp_path_factory.mktemp("ws")
    _copy_tracked_sources(ws / "src" / "light3dpose")
    colcon = VENV_BIN / "colcon"
    if not colcon.exists():
        pytest.fail(f"colcon not installed in the venv ({colcon}); run `make setup`")
    proc = subprocess.run(
        [
            str(colcon),
            "--log-base",
            "log",
            "build",
            "--base-paths",
            "src",
            "--build-base",
            "build",
            "--install-base",
            "install",
        ],
        cwd=ws,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return ws / "install"


def test_colcon_install_is_indexed_and_node_answers_help(colcon_install):
    prefix = colcon_install / "light3dpose"
    env = dict(os.environ, AMENT_PREFIX_PATH=str(prefix))
    site = next((prefix / "lib").glob("python3*/site-packages"))
    env["PYTHONPATH"] = os.pathsep.join([str(site), env.get("PYTHONPATH", "")])
    code = (
        "from ament_index_python.packages import get_package_prefix, "
        "get_package_share_directory\n"
        "print(get_package_prefix('light3dpose'))\n"
        "print(get_package_share_directory('light3dpose'))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True
    ).stdout.split()
    assert Path(out[0]) == prefix
    share = Path(out[1])
    assert (share / "package.xml").is_file() and (share / "config" / "default.yaml").is_file()
    node = Path(out[0]) / "lib" / "light3dpose" / "node"
    assert node.is_file() and os.access(node, os.X_OK)
    # run it from outside the source tree so the installed copy is what answers
    proc = subprocess.run(
        [str(node), "--help"], env=env, cwd=colcon_install, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "usage" in proc.stdout.lower() and "node" in proc.stdout
    mod = subprocess.run(
        [sys.executable, "-c", "import light3dpose_ros; print(light3dpose_ros.__file__)"],
        env=env,
        cwd=colcon_install,
        capture_output=True,
        text=True,
        check=True,
    )
    assert str(site) in mod.stdout
    # the trained checkpoint is package data: the install ships it beside the code
    assert (site / "light3dpose_ros" / "shipped" / "volumetric_cpu32.pt").is_file()


def test_cli_help_lists_subcommands():
    proc = subprocess.run(
        [str(VENV_BIN / "light3dpose"), "--help"], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 0
    for name in (
        "node",
        "replay",
        "lift",
        "train",
        "eval",
        "bench",
        "detect2d",
        "make-bag",
        "play",
        "view_node",
        "fusion_node",
    ):
        assert f"    {name}" in proc.stdout
    bad = subprocess.run(
        [str(VENV_BIN / "light3dpose"), "frobnicate"], capture_output=True, text=True, timeout=60
    )
    assert bad.returncode == 2 and "unknown command 'frobnicate'" in bad.stderr


def test_package_xml_declares_ament_python_and_depends():
    import xml.etree.ElementTree as ET

    root = ET.parse(REPO / "package.xml").getroot()
    assert root.get("format") == "3" and root.findtext("name") == "light3dpose"
    assert root.findtext("export/build_type") == "ament_python"
    deps = {e.text for e in root.findall("exec_depend")}
    assert {"rclpy", "sensor_msgs", "geometry_msgs", "visualization_msgs", "std_msgs"} <= deps
    assert (REPO / "resource" / "light3dpose").is_file()
    assert "install_scripts=$base/lib/light3dpose" in (REPO / "setup.cfg").read_text()
