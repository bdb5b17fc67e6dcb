"""Shared test fixtures: the real data beside the project, ROS domain ids, markers.

Markers (registered in setup.cfg): `integration` = starts processes or a ROS graph (nodes, play,
network namespaces, colcon); `slow` = more than ~20 s of CPU on its own. The fast set:
`pytest -m "not slow and not integration" test`.
"""

from __future__ import annotations

import fcntl
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest

if TYPE_CHECKING:
    import numpy as np
    import torch

    from light3dpose_ros.model.volumetric import VolumetricNet

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = REPO.parent / "shared" / "data"
DEMO = SHARED_DATA / "panoptic_demo"
DEMO_CALIB = DEMO / "camera_parameters.json"
DEMO_CAMERAS = ("00_03", "00_06", "00_12", "00_13", "00_23")

# Domain ids whose DDS ports stay out of Linux's ephemeral range (ROS 2 docs: 0-101, 215-232).
DOMAIN_IDS = (*range(1, 102), *range(215, 233))
DOMAIN_LOCKS = Path(tempfile.gettempdir()) / "light3dpose-ros-domains"


_TORCH_THREADS: int | None = None


@pytest.fixture(autouse=True)
def torch_threads() -> Iterator[None]:
    """Every test leaves torch's thread count as the session started with it, so no test's
    result depends on the order the tests run in (a test or fixture may set 1 thread)."""
    global _TORCH_THREADS
    import torch

    if _TORCH_THREADS is None:
        _TORCH_THREADS = torch.get_num_threads()
    yield
    if torch.get_num_threads() != _TORCH_THREADS:
        torch.set_num_threads(_TORCH_THREADS)


def read_image(path: Path, flags: int | None = None) -> np.ndarray:
    """The pixels of an image file (OpenCV's colour BGR unless `flags` says otherwise); fails
    naming the file where OpenCV cannot read it (`cv2.imread` answers None then)."""
    import cv2

    image = cv2.imread(str(path), cv2.IMREAD_COLOR if flags is None else flags)
    assert image is not None, f"cannot read the image {path}"
    return image


def mcap_topic_counts(path: Path) -> dict[str, int]:
    """{topic: messages} from an MCAP file's summary statistics (the file must be finalized)."""
    from mcap.reader import make_reader

    with path.open("rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.statistics is not None, f"{path} has no summary"
    return {summary.channels[c].topic: n for c, n in summary.statistics.channel_message_counts.items()}


def fit_volumetric_net(
    x: torch.Tensor, target: torch.Tensor, steps: int
) -> tuple[VolumetricNet, list[float]]:
    """A fresh VolumetricNet (V2V width 8) after `steps` Adam steps (lr 2e-3) from `x` towards
    `target` under the volumetric loss, and the loss before each step (seed torch first)."""
    import torch

    from light3dpose_ros.model.targets import volumetric_loss
    from light3dpose_ros.model.volumetric import VolumetricConfig, VolumetricNet

    net = VolumetricNet(VolumetricConfig(v2v_width=8))
    opt = torch.optim.Adam(net.parameters(), lr=2e-3)
    losses = []
    for _ in range(steps):
        loss = volumetric_loss(net(x), target)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(loss.item())
    return net, losses


def shipped_model() -> Path | None:
    """The shipped volumetric model, or None while there is none (tests then run the untrained
    "identity" vote or skip)."""
    from light3dpose_ros.estimator import EstimatorError, shipped_model_path

    try:
        return shipped_model_path()
    except EstimatorError:
        return None


class DomainLease:
    """A ROS_DOMAIN_ID no other test run on this machine holds: an exclusive lock on a file per
    id under the temp dir, kept until `release()` (or the process ends, where the OS drops it)."""

    def __init__(self) -> None:
        DOMAIN_LOCKS.mkdir(parents=True, exist_ok=True)
        start = os.getpid() % len(DOMAIN_IDS)  # spread concurrent runs over the ids
        for k in range(len(DOMAIN_IDS)):
            domain = DOMAIN_IDS[(start + k) % len(DOMAIN_IDS)]
            fd = os.open(DOMAIN_LOCKS / f"{domain}.lock", os.O_CREAT | os.O_RDWR, 0o666)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                os.close(fd)
                continue
            self.id, self._fd = domain, fd
            return
        raise RuntimeError(f"all ROS domain ids are held (locks in {DOMAIN_LOCKS})")

    def release(self) -> None:
        if self._fd >= 0:
            os.close(self._fd)  # closing drops the lock
            self._fd = -1


@pytest.fixture
def ros_domain() -> Iterator[int]:
    """A ROS_DOMAIN_ID of this test's own (see DomainLease)."""
    lease = DomainLease()
    try:
        yield lease.id
    finally:
        lease.release()


@pytest.fixture(scope="session")
def demo_dir() -> Path:
    """The real Panoptic demo frames + calibration (../shared/data/panoptic_demo); skips the
    test where they are not."""
    if not DEMO.is_dir():
        pytest.skip(f"real demo data not found at {DEMO}")
    return DEMO


@pytest.fixture(scope="session")
def calib(demo_dir: Path) -> Any:
    """The demo rig's calibration (5 HD cameras, world metres, z up)."""
    from light3dpose_ros.calib.load import load_calibration

    return load_calibration(demo_dir / "camera_parameters.json")


def clean_scene(calib: Any, seed: int, cameras: tuple[str, ...] = DEMO_CAMERAS) -> tuple:
    """(people (3, 14, 3), {camera: ViewMaps}): 3 people in the middle of the Panoptic dome and
    the noise-free maps the demo cameras see of them (seeded)."""
    import numpy as np

    from light3dpose_ros.synth.poses import sample_scene
    from light3dpose_ros.synth.render import CLEAN, render_view
    from light3dpose_ros.types import ViewMaps

    rng = np.random.default_rng(seed)
    people = sample_scene(rng, 3, (0.0, 0.0), (1.0, 1.0), min_gap=0.6)
    maps = {}
    for name in cameras:
        cam = calib.cameras[name]
        heat, paf, A = render_view(rng, cam, people, CLEAN)
        maps[name] = ViewMaps(cam, heat, paf, A)
    return people, maps


PACKAGE_SOURCES = (
    "setup.py",
    "setup.cfg",
    "package.xml",
    "resource",
    "config",
    "launch",
    "msg_defs",
    "light3dpose_ros",
    "requirements-msgs.txt",
)
"""What colcon needs to build the package (big model files are left out where it is copied)."""


def copy_package(dst: Path) -> Path:
    """A copy of the package's sources (PACKAGE_SOURCES, without caches and weights) at `dst`,
    the way it sits in a colcon workspace's src/; returns `dst`."""
    import shutil

    dst.mkdir(parents=True)
    for name in PACKAGE_SOURCES:
        path = REPO / name
        if path.is_dir():
            shutil.copytree(path, dst / name, ignore=shutil.ignore_patterns("__pycache__", "*.pt", "*.pth"))
        else:
            shutil.copy2(path, dst / name)
    return dst
