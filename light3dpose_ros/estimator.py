"""`Estimator`: the one inference entry (node, replay, lift, view/fusion nodes). No ROS import.

    est = Estimator(cfg, cameras)                       # cameras: name -> Camera (world metres)
    people = est.estimate({"cam0": bgr, ...}, stamp_ns)  # any subset of the cameras

Two halves, so they can run in different processes:
- `views(images) -> {name: ViewMaps}`: the 2D stage, all views batched in one forward pass;
- `fuse(view_maps, stamp_ns) -> [Skeleton3D]`: view-invariant features, unprojection into the voxel
  grid, the volumetric network, sub-voxel peaks, 3D PAF assembly, joint refinement on the 2D
  heatmaps (decode/refine.py), then the tracker if enabled.

An image whose size differs from its camera's calibrated size by one uniform scale (a camera
publishing at half resolution) is used with the intrinsics scaled to match; other sizes are an
error naming the camera. Work per frame has a fixed size: voxel centres are computed once and
camera tensors and the refinement's projector are cached per set of views (one bounded cache).
"""

from __future__ import annotations

import logging
import time
from collections import OrderedDict
from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import torch

from .config import EstimatorConfig
from .geometry import Camera
from .types import Skeleton3D, ViewMaps

LOG = logging.getLogger(__name__)

IDENTITY_MODEL = "identity"
"""`estimator.model: identity`: the untrained identity-start network (its output is its input, the
mean over views of the lifted 2D maps): a baseline without learned refinement, and what runs
before a trained model exists."""
_CAMERA_CACHE = 64  # camera-tensor sets kept (one per distinct subset of views)
_SCALE_TOL = 0.01  # relative: an image this close to a uniform rescale of its camera


class EstimatorError(ValueError):
    """Bad estimator input or setup; the message names the camera, file or key."""


class SpaceError(EstimatorError):
    """A detection space (centre, size) that gives no usable voxel grid."""


def shipped_model_path() -> Path:
    """The volumetric checkpoint shipped in the package (light3dpose_ros/shipped/)."""
    from .shipped import shipped_model_path as shipped

    try:
        return shipped()
    except FileNotFoundError as exc:
        raise EstimatorError(
            f"{exc}; or set estimator.model to a checkpoint path, or "
            f"'{IDENTITY_MODEL}' for the untrained baseline"
        ) from exc


def load_model(spec: str, device: Any) -> tuple[torch.nn.Module, Any, str]:
    """(net, VolumetricConfig, description) for estimator.model: "" (shipped), a path, or
    "identity"."""
    from .model.volumetric import VolumetricConfig, VolumetricNet, load_checkpoint

    if spec == IDENTITY_MODEL:
        cfg = VolumetricConfig()
        return VolumetricNet(cfg).to(device), cfg, "untrained identity-start network (vote only)"
    path = Path(spec) if spec else shipped_model_path()
    net, cfg, _ = load_checkpoint(path, device)
    return net, cfg, str(path)


def resolve_precision(precision: str, device: str | torch.device) -> str:
    """'fp32' or 'bf16' ('auto': bf16 on CUDA with bf16 support or on a CPU with native bf16)."""
    from .views2d import resolve_precision as resolve

    return resolve(precision, device)


class Estimator:
    """Frames + cameras in, 3D skeletons out (see the module docstring).

    cfg: EstimatorConfig; cameras: name -> Camera; net / net_cfg: a VolumetricNet and its
    VolumetricConfig (None: load cfg.model); views2d: a ready 2D stage (None: built from
    cfg.views2d on first use of `views`, so a fusion-only process never loads it);
    volumetric=False: the 2D half only (a view node): no volumetric model is loaded and `fuse`
    is an error. space / space_center / space_size: place cfg.grid on a detection space
    (`model.voxels.grid_for_space` with the model's divisor; `self.cfg` is then a copy).
    """

    def __init__(
        self,
        cfg: EstimatorConfig,
        cameras: Mapping[str, Camera],
        net: Any = None,
        net_cfg: Any = None,
        views2d: Any = None,
        volumetric: bool = True,
        space: Any = None,
        space_center: Sequence[float] | None = None,
        space_size: Sequence[float] | None = None,
    ) -> None:
        self.cfg = cfg
        try:
            self.device = torch.device(cfg.device)
        except RuntimeError as exc:
            raise EstimatorError(f"estimator.device: {exc}") from exc
        if self.device.type == "cuda" and not torch.cuda.is_available():
            raise EstimatorError(
                f"estimator.device {cfg.device!r}: CUDA is not available here (use device: cpu)"
            )
        self.precision = resolve_precision(cfg.precision, self.device)
        from .runtime.backends import BackendError, resolve_backend
        from .runtime.speed import SpeedError, plan, resolve_speed_name

        try:
            speed_name, _ = resolve_speed_name(cfg.speed, self.device.type)
        except SpeedError as exc:
            raise EstimatorError(str(exc)) from exc
        try:
            self.backend, self.backend_why = resolve_backend(cfg.backend, self.device)
        except BackendError as exc:
            raise EstimatorError(str(exc)) from exc
        if self.backend == "onnxruntime":
            if cfg.precision == "bf16":
                raise EstimatorError(
                    "estimator.backend 'onnxruntime' runs fp32 only; use "
                    "precision fp32 or auto, or backend openvino for bf16"
                )
            self.precision = "fp32"
        # the V2V's own precision: int8 in the `fast` profile where OpenVINO runs it
        self.v2v_precision = self.precision
        if speed_name == "fast":
            if self.backend == "openvino":
                self.v2v_precision = "int8"
            else:
                LOG.warning(
                    "estimator.speed fast: the int8 V2V needs backend openvino; the V2V runs in %s on %s",
                    self.precision,
                    self.backend,
                )
        self.net: Any = None
        self.net_cfg: Any = None
        self._net_runner: Any = None
        self.model_source = "none (2D half only)"
        if volumetric:
            self._load_volumetric(net, net_cfg, space, space_center, space_size)
        self.cameras: dict[str, Camera] = dict(cameras)
        v2d, grid_cfg = self.cfg.views2d, self.cfg.grid
        try:
            self.speed = plan(
                cfg.speed,
                self.device.type,
                (v2d.input_width, v2d.input_height),
                self.cameras.values(),
                grid_cfg.center,
                grid_cfg.voxel_size,
                v2d.stages,
            )
        except SpeedError as exc:
            raise EstimatorError(str(exc)) from exc
        w, h = self.speed.input_size
        self.cfg = replace(
            self.cfg, views2d=replace(v2d, input_width=w, input_height=h, stages=self.speed.stages)
        )
        self._scaled: dict[tuple[str, int, int], Camera] = {}
        self._tensors: OrderedDict[tuple, Any] = OrderedDict()  # -> (CameraTensors, MapProjector)
        self._views2d = views2d
        self.tracker = None
        if cfg.tracker.enabled and volumetric:
            from .tracker import Tracker

            self.tracker = Tracker(cfg.tracker)
        self.timing: dict[str, float] = {}
        LOG.info("%s", self.describe())

    @classmethod
    def for_maps(
        cls,
        cfg: EstimatorConfig,
        cameras: Mapping[str, Camera] | None = None,
        *,
        model_grid: bool = False,
        space: Any = None,
        space_center: Sequence[float] | None = None,
        space_size: Sequence[float] | None = None,
    ) -> Estimator:
        """An Estimator for ready maps (lift, eval, the fusion node): the 2D stage is never
        built; the checkpoint cfg.model is loaded once; `model_grid`: start from the model's own
        grid instead of cfg.grid; then placed on the space as in `__init__`."""
        net, net_cfg, source = load_model(cfg.model, cfg.device)
        if model_grid:
            cfg = replace(cfg, grid=net_cfg.grid)
        est = cls(
            cfg,
            cameras or {},
            net=net,
            net_cfg=net_cfg,
            space=space,
            space_center=space_center,
            space_size=space_size,
        )
        est.model_source = source
        return est

    def _load_volumetric(
        self, net: Any, net_cfg: Any, space: Any, center: Sequence[float] | None, size: Sequence[float] | None
    ) -> None:
        """The volumetric network (given, or cfg.model), the voxel grid it runs on (placed on
        the detection space if given) and, for a backend other than torch, its compiled
        runner."""
        from .model.voxels import VoxelGrid, grid_for_space
        from .runtime.backends import BackendError

        cfg = self.cfg
        if net is None:
            net, net_cfg, source = load_model(cfg.model, self.device)
        else:
            net_cfg = net_cfg or getattr(net, "cfg", None)
            source = "given network"
        if net_cfg is None:
            raise EstimatorError("Estimator: a network without a VolumetricConfig (pass net_cfg)")
        if net_cfg.feature_mode == "learned":
            raise EstimatorError(
                "Estimator: feature_mode 'learned' (Reduction features) is not "
                "supported by the map-based 2D stage; use a paf3d/heat model"
            )
        self.net_cfg = net_cfg
        if space is not None or center is not None or size is not None:
            try:
                grid = grid_for_space(cfg.grid, space, center, size, step=net_cfg.grid_divisor)
            except ValueError as exc:
                raise SpaceError(str(exc)) from exc
            self.cfg = cfg = replace(cfg, grid=grid)
        self.net = net.to(self.device).eval()
        if self.precision == "bf16":
            self.net = self.net.to(memory_format=torch.channels_last_3d)
        self.grid = VoxelGrid.from_config(cfg.grid)
        step = net_cfg.grid_divisor
        if any(s % step for s in self.grid.shape):
            raise EstimatorError(
                f"estimator.grid.shape {self.grid.shape}: every size must be "
                f"divisible by {step} for this model (2 ** v2v_depth)"
            )
        if abs(self.grid.voxel_size - net_cfg.grid.voxel_size) > 1e-9:
            LOG.warning(
                "estimator.grid.voxel_size %.3f m differs from the model's %.3f m: the "
                "network sees people at another scale",
                self.grid.voxel_size,
                net_cfg.grid.voxel_size,
            )
        self._points = self.grid.centers(self.device)[None]  # (1, X, Y, Z, 3)
        if self.backend != "torch":
            from .runtime.backends import volumetric_runner

            try:
                self._net_runner = volumetric_runner(
                    self.backend, self.net, net_cfg, cfg.grid, self.v2v_precision, cfg.threads, self.device
                )
            except BackendError as exc:
                raise EstimatorError(str(exc)) from exc
        self.model_source = source

    # --- set-up -------------------------------------------------------------------------------
    def describe(self) -> str:
        """One line saying which path runs (device, precision and why, model, grid)."""
        why = ""
        if self.backend == "onnxruntime":
            why = " (onnxruntime: fp32 only)"
        elif self.cfg.precision == "auto":
            from .runtime.cpu import has_amx

            why = (
                " (auto: CUDA)"
                if self.device.type == "cuda"
                else " (auto: CPU has AMX bf16)"
                if self.precision == "bf16" and has_amx()
                else " (auto: CPU has AVX-512 bf16)"
                if self.precision == "bf16"
                else " (auto: no native bf16 on this CPU)"
            )
        runner = f": {self._net_runner.name}" if self._net_runner is not None else ""
        sp = self.speed
        head = (
            f"Estimator: device {self.device}, backend {self.backend}{runner} "
            f"({self.backend_why}), precision {self.precision}{why}; speed {sp.name} "
            f"({sp.why}); 2D {self.cfg.views2d.backbone} {self.cfg.views2d.input_width}x"
            f"{self.cfg.views2d.input_height} ({sp.input_why}), "
            f"{f'{sp.stages} stages' if sp.stages else 'all stages'}"
        )
        if self.net is None:
            return f"{head}; no volumetric half; {len(self.cameras)} cameras"
        g = self.grid
        v2v = f" {self.v2v_precision}" if self.v2v_precision != self.precision else ""
        return (
            f"{head}; volumetric V2V{self.net_cfg.v2v_width}{v2v} "
            f"{self.net_cfg.feature_mode} from {self.model_source}; grid "
            f"{'x'.join(map(str, g.shape))} @ {g.voxel_size:.3f} m centred at "
            f"({', '.join(f'{c:.2f}' for c in g.center)}); tracker "
            f"{'on' if self.tracker else 'off'}; {len(self.cameras)} cameras"
        )

    @property
    def views2d(self) -> Any:
        if self._views2d is None:
            from .runtime.backends import BackendError
            from .views2d import Views2D

            try:
                self._views2d = Views2D(
                    self.cfg.views2d, str(self.device), self.precision, self.backend, self.cfg.threads
                )
            except BackendError as exc:
                raise EstimatorError(str(exc)) from exc
        return self._views2d

    def update_camera(self, name: str, camera: Camera) -> None:
        """New intrinsics (from CameraInfo) or a new camera."""
        self.cameras[name] = camera
        self._scaled = {k: v for k, v in self._scaled.items() if k[0] != name}
        # (the camera-tensor cache is keyed by the cameras' values: nothing stale to clear, and
        # `fuse` may run in another thread than this, the pipelined node's 2D stage)

    def reset(self) -> None:
        """Forget the tracker's state (a new run: ids from 0)."""
        if self.tracker is not None:
            self.tracker.reset()

    # --- the two halves -----------------------------------------------------------------------
    def camera_for_image(self, name: str, width: int, height: int) -> Camera:
        """The camera `name` with intrinsics for an image of width x height (see module doc)."""
        cam = self.cameras.get(name)
        if cam is None:
            raise EstimatorError(f"camera {name!r} is not in the calibration (it has {sorted(self.cameras)})")
        if (cam.width, cam.height) == (width, height):
            return cam
        key = (name, width, height)
        if key not in self._scaled:
            sx, sy = width / cam.width, height / cam.height
            if abs(sx / sy - 1) > _SCALE_TOL:
                raise EstimatorError(
                    f"camera {name!r}: image {width}x{height} is not a uniform rescale of the "
                    f"calibrated {cam.width}x{cam.height} (publish CameraInfo for this size)"
                )
            self._scaled[key] = cam.scaled(width, height)
            LOG.info(
                "camera %s: %dx%d images, intrinsics scaled from the calibrated %dx%d",
                name,
                width,
                height,
                cam.width,
                cam.height,
            )
        return self._scaled[key]

    def views(self, images: Mapping[str, np.ndarray], stamp_ns: int = 0) -> dict[str, ViewMaps]:
        """The 2D half: BGR uint8 (H, W, 3) images by camera name -> ViewMaps by name."""
        names = [n for n in images]
        if not names:
            return {}
        cams = [self.camera_for_image(n, images[n].shape[1], images[n].shape[0]) for n in names]
        t0 = time.perf_counter()
        outputs = self.views2d([images[n] for n in names])
        self.timing["views_ms"] = 1e3 * (time.perf_counter() - t0)
        return {
            n: ViewMaps(cam, heat, paf, affine, int(stamp_ns))
            for n, cam, (heat, paf, affine) in zip(names, cams, outputs)
        }

    def fuse(self, view_maps: Mapping[str, ViewMaps], stamp_ns: int) -> list[Skeleton3D]:
        """The volumetric half: ViewMaps of any set of views -> skeletons (tracked if enabled)."""
        from .decode.refine import refine_joints
        from .decode.skeletons import decode
        from .model.features import view_features
        from .model.unproject import unproject_views

        if self.net is None:
            raise EstimatorError("fuse: this Estimator has the 2D half only (volumetric=False)")
        t0 = time.perf_counter()
        names = sorted(view_maps)
        if not names:
            people: list[Skeleton3D] = []
        else:
            shapes = {view_maps[n].shape for n in names}
            if len(shapes) != 1:
                raise EstimatorError(
                    f"fuse: all views need maps of one size, got { {n: view_maps[n].shape for n in names} }"
                )
            heat = torch.from_numpy(np.stack([view_maps[n].heatmaps for n in names])[None])
            paf = torch.from_numpy(np.stack([view_maps[n].pafs for n in names])[None])
            heat = heat.to(self.device, torch.float32)  # (1, V, 14, h, w)
            paf = paf.to(self.device, torch.float32)  # (1, V, 13, 2, h, w)
            cams, project = self._camera_tensors(names, [view_maps[n] for n in names])
            with torch.inference_mode():
                feats = view_features(heat, paf, cams.R, self.net_cfg.feature_mode)
                volume = unproject_views(feats, cams, self._points)  # (1, C, X, Y, Z)
                out = self._run_net(volume)  # (1, 53, X, Y, Z)
                people = decode(out[0], self.grid, self.cfg.decode)
                people = refine_joints(people, heat, project, self.cfg.decode, out[0], self.grid, paf)
        self.timing["fuse_ms"] = 1e3 * (time.perf_counter() - t0)
        if self.tracker is not None:
            people = self.tracker.update(people, int(stamp_ns))
        return people

    def estimate(self, images: Mapping[str, np.ndarray], stamp_ns: int) -> list[Skeleton3D]:
        """Both halves: BGR images of any subset of the cameras -> skeletons."""
        return self.fuse(self.views(images, stamp_ns), stamp_ns)

    # --- internals ----------------------------------------------------------------------------
    def _run_net(self, volume: torch.Tensor) -> torch.Tensor:
        if self._net_runner is not None:
            out = self._net_runner(volume.detach().to("cpu", torch.float32).contiguous().numpy())
            return torch.from_numpy(out).to(self.device)
        if self.precision == "bf16":
            volume = volume.contiguous(memory_format=torch.channels_last_3d)
            with torch.autocast(self.device.type, dtype=torch.bfloat16):
                return self.net(volume).float()
        return self.net(volume)

    def _camera_tensors(self, names: Sequence[str], maps: Sequence[ViewMaps]) -> tuple[Any, Any]:
        """The views' CameraTensors (model/unproject.stack_cameras) and their MapProjector (the
        refinement's constants), cached per view set by the cameras' values: the one cache of
        camera constants (a node's cameras rarely change)."""
        from .decode.sampling import MapProjector
        from .model.unproject import stack_cameras

        key = tuple(
            (
                n,
                m.camera.K.tobytes(),
                m.camera.dist.tobytes(),
                m.camera.R.tobytes(),
                m.camera.t.tobytes(),
                m.camera.width,
                m.camera.height,
                m.map_to_image.tobytes(),
            )
            for n, m in zip(names, maps)
        )
        hit = self._tensors.get(key)
        if hit is not None:
            self._tensors.move_to_end(key)
            return hit
        cams = stack_cameras(
            [m.camera for m in maps], [m.map_to_image for m in maps], self.device, torch.float32
        )
        out = (cams, MapProjector(cams))
        self._tensors[key] = out
        while len(self._tensors) > _CAMERA_CACHE:
            self._tensors.popitem(last=False)
        return out
