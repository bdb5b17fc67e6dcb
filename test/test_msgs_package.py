"""msg_defs/ is the ROS 2 interface package light3dpose_msgs: importable from the venv that
`make setup` built it into (no sourcing), and built by colcon beside light3dpose in a workspace."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from conftest import copy_package

pytestmark = [pytest.mark.integration, pytest.mark.slow]

REPO = Path(__file__).resolve().parents[1]
VENV_BIN = Path(sys.executable).parent
COMPILERS = all(shutil.which(t) for t in ("cmake", "cc", "c++"))
needs_compilers = pytest.mark.skipif(
    not COMPILERS, reason="no cmake / C / C++ compiler: light3dpose_msgs cannot be built here"
)
CHECK = (
    "from light3dpose_msgs.msg import Skeleton3D, Skeleton3DArray; "
    "m = Skeleton3DArray(num_cameras=2, skeletons=[Skeleton3D(id=4, joint_sources=[2])]); "
    "from rclpy.serialization import deserialize_message as d, serialize_message as s; "
    "b = d(s(m), Skeleton3DArray); print(b.skeletons[0].id, b.num_cameras, "
    "Skeleton3D.SOURCE_VOLUME); import light3dpose_msgs; print(light3dpose_msgs.__file__)"
)


def _clean_env() -> dict[str, str]:
    """The caller's environment without any ROS / library paths: nothing sourced."""
    drop = (
        "LD_LIBRARY_PATH",
        "AMENT_PREFIX_PATH",
        "CMAKE_PREFIX_PATH",
        "PYTHONPATH",
        "COLCON_PREFIX_PATH",
        "_ROS_WHEELS_BOOTSTRAP_COMPLETE",
    )
    return {k: v for k, v in os.environ.items() if k not in drop}


@needs_compilers
def test_importable_from_the_venv_without_sourcing(tmp_path: Path) -> None:
    out = subprocess.run(
        [sys.executable, "-c", CHECK],
        cwd=tmp_path,
        env=_clean_env(),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, (
        f"light3dpose_msgs is not importable from {sys.executable} (run `make msgs`): {out.stderr[-2000:]}"
    )
    assert out.stdout.split()[:3] == ["4", "2", "2"]
    assert out.stdout.split()[3].startswith(str(VENV_BIN.parent))


@needs_compilers
def test_colcon_workspace_builds_it_beside_light3dpose(tmp_path: Path) -> None:
    """The README's workspace layout: the repository in src/light3dpose and a link
    src/light3dpose_msgs -> light3dpose/msg_defs; one plain `colcon build` builds both."""
    copy_package(tmp_path / "src" / "light3dpose")
    (tmp_path / "src" / "light3dpose_msgs").symlink_to("light3dpose/msg_defs")
    venv = VENV_BIN.parent
    env = {
        **_clean_env(),
        "PATH": f"{VENV_BIN}{os.pathsep}{os.environ['PATH']}",
        "CMAKE_PREFIX_PATH": str(venv),
        "AMENT_PREFIX_PATH": str(venv),
    }
    proc = subprocess.run(
        [
            str(VENV_BIN / "colcon"),
            "build",
            "--cmake-args",
            f"-DPython3_EXECUTABLE={sys.executable}",
            "-DBUILD_TESTING=OFF",
        ],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    for pkg in ("light3dpose", "light3dpose_msgs"):
        assert (tmp_path / "install" / pkg / "share" / pkg / "package.xml").is_file()
    out = subprocess.run(
        ["sh", "-c", f'. install/setup.sh && "{sys.executable}" -c "{CHECK}"'],
        cwd=tmp_path,
        env=_clean_env(),
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.split()[:3] == ["4", "2", "2"]
    assert out.stdout.split()[3].startswith(str(tmp_path / "install"))  # the workspace's
    lib = tmp_path / "install" / "light3dpose_msgs" / "lib"
    assert (lib / "liblight3dpose_msgs__rosidl_typesupport_c.so").is_file()


def test_the_built_type_hash_is_the_one_bags_carry(ros_domain: int) -> None:
    """rosbag2 metadata and the live graph name the type by its RIHS01 hash: the built package
    and the bag tools' typestore (registered from the same .msg text) must agree."""
    msgs = pytest.importorskip("light3dpose_msgs.msg", reason="light3dpose_msgs not built")
    import rclpy

    from light3dpose_ros.bags.msgtypes import SKELETON, SKELETON_ARRAY, typestore

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain)
    node = rclpy.create_node("type_hash", context=context)
    try:
        for cls, name in ((msgs.Skeleton3DArray, SKELETON_ARRAY), (msgs.Skeleton3D, SKELETON)):
            topic = f"/type_hash/{cls.__name__}"
            node.create_publisher(cls, topic, 1)
            live = str(node.get_publishers_info_by_topic(topic)[0].topic_type_hash)
            assert live == typestore().hash_rihs01(name)
    finally:
        node.destroy_node()
        rclpy.shutdown(context=context)
