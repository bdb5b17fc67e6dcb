"""ament_python package `light3dpose` (Python package `light3dpose_ros`)."""

from glob import glob

from setuptools import find_packages, setup

PACKAGE = "light3dpose"

setup(
    name=PACKAGE,
    version="0.1.0",
    packages=find_packages(include=["light3dpose_ros", "light3dpose_ros.*"]),
    package_data={"light3dpose_ros": ["shipped/*.pt", "shipped/*.json"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{PACKAGE}"]),
        (f"share/{PACKAGE}", ["package.xml"]),
        (f"share/{PACKAGE}/config", glob("config/*.yaml") + glob("config/*.rviz")),
        (f"share/{PACKAGE}/launch", glob("launch/*.launch.py")),
        (f"share/{PACKAGE}/msg_defs", glob("msg_defs/*.msg")),
    ],
    install_requires=["setuptools"],
    zip_safe=True,
    maintainer="light3dpose maintainers",
    maintainer_email="maintainers@light3dpose.org",
    description="Real-time multi-person 3D pose estimation from calibrated multi-camera rigs.",
    license="Apache-2.0",
    tests_require=["pytest"],
    entry_points={
        "console_scripts": [
            "light3dpose = light3dpose_ros.cli:main",
            "node = light3dpose_ros.cli:node_main",
            "view_node = light3dpose_ros.cli:view_node_main",
            "fusion_node = light3dpose_ros.cli:fusion_node_main",
        ],
    },
)
