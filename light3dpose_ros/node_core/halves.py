"""The two halves of estimating a set, as the stages of the nodes and `live` run them.

`views_half`: the set's images that fit their cameras -> 2D maps (`Estimator.views`);
`FuseHalf`: maps -> people (`Estimator.fuse`) after the tracker's timeout rule. Each records
its time in `job.times` under the stage's name.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

from .stages import Job
from .tracker_timeout import TrackerTimeout


def usable_images(core: Any, estimator: Any, job: Job) -> dict[str, Any]:
    """Apply the job's CameraInfo updates; the set's images whose size fits their camera (the
    others are counted, throttled rejects)."""
    from ..estimator import EstimatorError

    for name, cam in job.camera_updates.items():
        estimator.update_camera(name, cam)
    usable = {}
    for name, (bgr, _) in job.sync_set.items.items():
        try:
            estimator.camera_for_image(name, bgr.shape[1], bgr.shape[0])
        except EstimatorError as exc:
            core.reject(f"camera {name}", "image_size", str(exc))
            continue
        usable[name] = bgr
    return usable


def views_half(core: Any, estimator: Any, job: Job) -> tuple[dict[str, Any], dict[str, Any]]:
    """(usable images, their maps) of the job's set, timed as `job.times["views"]`; both empty
    (and untimed) when no image fits its camera."""
    images = usable_images(core, estimator, job)
    if not images:
        return {}, {}
    t0 = time.perf_counter()
    maps = estimator.views(images, job.stamp_ns)
    job.times["views"] = time.perf_counter() - t0
    return images, maps


class FuseHalf:
    """Maps of a set -> people: the tracker's timeout kept above the set gap (`TrackerTimeout`,
    left alone where `fixed_timeout`), then `Estimator.fuse`, timed as `job.times["fuse"]`."""

    def __init__(self, estimator: Any, fixed_timeout: bool, log: Callable[[str], Any]) -> None:
        self.estimator = estimator
        self.tracker_timeout = TrackerTimeout(estimator.tracker, fixed_timeout, log)

    def __call__(self, job: Job, maps: dict[str, Any]) -> list:
        self.tracker_timeout.update(job.stamp_ns)
        t0 = time.perf_counter()
        people = self.estimator.fuse(maps, job.stamp_ns)
        job.times["fuse"] = time.perf_counter() - t0
        return people
