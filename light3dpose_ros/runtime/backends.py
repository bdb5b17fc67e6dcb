"""Inference backends for the two networks: torch (in views2d.py / estimator.py), OpenVINO and
ONNX Runtime (here). Unprojection, decoding and refinement always stay in torch.

`resolve_backend("auto", device)` picks the fastest path for the machine kind (the figures:
docs/performance.md, "Backends"): torch on CUDA; OpenVINO on a CPU (bf16 where the CPU has
native bf16, else f32; faster than torch in both); torch when openvino is not installed.

A runner is built from the torch module: its ONNX export is cached on disk next to the 2D
weights (`<cache>/compiled/`, keyed by a hash of the weights, the input shape and the export
format), and OpenVINO keeps its compiled blobs in `<cache>/compiled/openvino` (its CACHE_DIR,
keyed by OpenVINO on the ONNX file's hash, the precision and the thread count), so a second
start skips both the export and the compilation. Each ONNX entry is written with a record of its
size and sha256 (`NAME.onnx.sha256`) that is checked when it is read: a damaged entry (or one
the runtime cannot load) is rebuilt once with a warning naming it. Reading needs no write
access: a read-only cache is used as it is, and a run that must write where it cannot uses a
private temporary cache instead (`fallback_dir`, one warning). Each runner holds one infer request / session,
reused for every call (inputs are passed without a copy); the 2D net's batch is dynamic (any
number of views; OpenVINO runs it view by view, `OpenVINORunner.per_item`).
"""

from __future__ import annotations

import contextlib
import hashlib
import importlib
import logging
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from ..config import BACKENDS
from ..outfiles import write_bytes_atomic
from . import onnx_io

LOG = logging.getLogger(__name__)

PACKAGES = {"openvino": "openvino", "onnxruntime": "onnxruntime"}
_KEY_VERSION = "light3dpose-onnx-1"  # bump when the export changes
CACHE_KEEP = 24  # newest ONNX files (and OpenVINO blobs) kept


class BackendError(ValueError):
    """A backend that cannot run here; one line saying what to do."""


def import_runtime(backend: str) -> Any:
    """The runtime's Python module, or a BackendError saying what to install."""
    try:
        return importlib.import_module(PACKAGES[backend])
    except ImportError as exc:
        raise BackendError(
            f"estimator.backend {backend!r}: the {PACKAGES[backend]} package is "
            f"not installed ({exc}); install it with: pip install "
            f"{PACKAGES[backend]}"
        ) from exc


def available(backend: str) -> bool:
    try:
        import_runtime(backend)
    except BackendError:
        return False
    return True


def resolve_backend(backend: str, device: torch.device) -> tuple[str, str]:
    """(backend, why) for estimator.backend; a BackendError for unknown or impossible choices."""
    if backend not in BACKENDS:
        raise BackendError(f"estimator.backend: expected one of {BACKENDS}, got {backend!r}")
    if backend == "auto":
        if device.type != "cpu":
            return "torch", f"auto: torch on {device.type}"
        if available("openvino"):
            return "openvino", "auto: OpenVINO is the fastest measured path on CPUs"
        return "torch", "auto: openvino is not installed (pip install openvino), torch"
    if backend == "openvino" and device.type != "cpu":
        raise BackendError(
            f"estimator.backend 'openvino' runs on the CPU here, not on "
            f"{device}; use backend torch or onnxruntime with device {device}"
        )
    if backend != "torch":
        import_runtime(backend)
    return backend, "as configured"


def resolve_threads(threads: int) -> int:
    """estimator.threads: 0 = torch's intra-op thread count in the calling thread."""
    return int(threads) if threads > 0 else max(1, torch.get_num_threads())


def compiled_dir() -> Path:
    from ..model.tfpose_weights import cache_dir

    return cache_dir() / "compiled"


def weights_key(model: torch.nn.Module, *extra: Any) -> str:
    """16 hex digits of sha256 over the weights (names, shapes, bytes) and `extra`."""
    digest = hashlib.sha256(_KEY_VERSION.encode())
    for name, value in model.state_dict().items():
        t = value.detach().to("cpu", torch.float32).contiguous()
        digest.update(f"{name}{tuple(t.shape)}".encode())
        digest.update(t.numpy().tobytes())
    digest.update(repr(extra).encode())
    return digest.hexdigest()[:16]


def _record_path(path: Path) -> Path:
    return path.with_name(path.name + ".sha256")


def _fingerprint(path: Path) -> str:
    """'<size> <sha256>' of a file: what the record beside a cache entry holds."""
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            digest.update(chunk)
    return f"{path.stat().st_size} {digest.hexdigest()}"


def _damage(path: Path) -> str | None:
    """Why the cache entry `path` cannot be used as it is (None: it matches its record, or it
    predates records and the runtime's load decides)."""
    try:
        if not path.is_file():
            return "missing"
        record = _record_path(path).read_text().split()
        if len(record) != 2:
            return f"its record {_record_path(path).name} is unreadable"
        size, digest = _fingerprint(path).split()
    except FileNotFoundError:  # no record beside the entry: nothing to check it against
        return None
    except (OSError, UnicodeDecodeError) as exc:
        return f"unreadable ({exc})"
    if size != record[0]:
        return f"{size} bytes where its record says {record[0]} (cut short or altered?)"
    if digest != record[1]:
        return "its sha256 differs from its record (altered?)"
    return None


def _write_entry(path: Path, data: bytes) -> None:
    """The entry and its record, each renamed into place when complete."""
    write_bytes_atomic(path, data)
    record = f"{len(data)} {hashlib.sha256(data).hexdigest()}\n".encode()
    write_bytes_atomic(_record_path(path), record)


_WARNED: set[str] = set()


def _warn_once(message: str) -> None:
    """One warning per distinct message in this process."""
    if message not in _WARNED:
        _WARNED.add(message)
        LOG.warning("%s", message)


def fallback_dir() -> Path:
    """A per-user temporary cache for a run whose cache cannot be written: `<tmp>/light3dpose-
    <uid>/compiled`, created private (mode 0700), or a fresh temporary folder where that name is
    someone else's."""
    import os
    import stat
    import tempfile

    root = Path(tempfile.gettempdir()) / f"light3dpose-{os.getuid()}"
    try:
        root.mkdir(mode=0o700, exist_ok=True)
        st = root.lstat()
        if (
            stat.S_ISDIR(st.st_mode)
            and st.st_uid == os.getuid()
            and not st.st_mode & (stat.S_IWGRP | stat.S_IWOTH)
        ):
            return root / "compiled"
    except OSError:
        pass
    return Path(tempfile.mkdtemp(prefix="light3dpose-")) / "compiled"


def cache_writable(folder: Path) -> bool:
    """Whether files can be created in `folder` (created if need be): a real try, since a
    read-only mount passes os.access for root."""
    import tempfile

    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=folder, prefix=".probe-"):
            pass
    except OSError:
        return False
    return True


def cached_onnx(name: str, key: str, build: Callable[[], bytes], rebuild: bool = False) -> Path:
    """`<compiled>/<name>-<key>.onnx`, exported with `build` when it is missing or does not
    match the size + sha256 recorded with it (rebuilt once, with a warning naming the file).
    Reading needs no write access: a read-only cache that holds the entry is used as it is;
    one that must be written to is replaced for this run by `fallback_dir()` (one warning)."""
    path = compiled_dir() / f"{name}-{key}.onnx"
    damage = "the runtime could not load it" if rebuild else _damage(path)
    if damage is None:
        with contextlib.suppress(OSError):  # a read-only cache: LRU order is best effort
            path.touch()  # newest use first: prune() drops the unused
        return path
    if damage != "missing" and not rebuild:  # (load_cached warned about its rebuild)
        LOG.warning("compiled-model cache entry %s is damaged: %s; rebuilding it", path, damage)
    folder = path.parent
    if not cache_writable(folder):
        fallback = fallback_dir()
        _warn_once(
            f"the compiled-model cache {folder} cannot be written; using {fallback} for "
            "this run (set LIGHT3DPOSE_CACHE to a writable folder to keep the models)"
        )
        path = fallback / path.name
        if not rebuild and _damage(path) is None:
            return path
        folder = fallback
    LOG.info("exporting %s to %s (once; later starts reuse it)", name, path)
    try:
        _write_entry(path, build())
    except OSError as exc:
        raise BackendError(
            f"cannot write the compiled-model cache {path}: {exc}; set "
            "LIGHT3DPOSE_CACHE to a writable folder (or use backend torch)"
        ) from exc
    prune(folder)
    return path


def prune(folder: Path, keep: int = CACHE_KEEP) -> None:
    """Keep the `keep` newest ONNX files of `folder` (and their records), int8 IR files and
    OpenVINO blobs of folder/openvino (every new checkpoint or untrained network adds files;
    nothing else bounds them)."""
    for sub, pattern in (
        (folder, "*.onnx"),
        (folder, "*-int8.xml"),
        (folder, "*-int8.bin"),
        (folder / "openvino", "*.blob"),
    ):
        try:
            files = sorted(sub.glob(pattern), key=lambda p: p.stat().st_mtime, reverse=True)
            for old in files[keep:]:
                old.unlink(missing_ok=True)
                _record_path(old).unlink(missing_ok=True)
        except OSError:  # another process pruned it first: fine
            pass
    try:  # records whose entry another version pruned
        for record in folder.glob("*.onnx.sha256"):
            if not record.with_name(record.name[: -len(".sha256")]).exists():
                record.unlink(missing_ok=True)
    except OSError:
        pass


def openvino_cache(onnx_path: Path) -> Path:
    """OpenVINO's CACHE_DIR beside an ONNX entry. OpenVINO reads its blobs from a read-only
    folder (and compiles without caching where none fits), so one that holds blobs is used as it
    is; one that can neither be written nor holds any gives way to the fallback cache."""
    folder = onnx_path.parent / "openvino"
    if cache_writable(folder) or any(folder.glob("*.blob")):
        return folder
    return fallback_dir() / "openvino"


def load_cached(name: str, key: str, build: Callable[[], bytes], make: Callable[[Path], Any]) -> Any:
    """`make(path)` of the cached ONNX; when the runtime cannot read an entry that was there
    already (one without a record, or damaged in a way the record misses), it is rebuilt once."""
    path = compiled_dir() / f"{name}-{key}.onnx"
    existed = path.is_file()
    path = cached_onnx(name, key, build)
    try:
        return make(path)
    except BackendError:
        raise
    except Exception as exc:  # the runtime's own errors (OpenVINO, onnxruntime): rebuild once
        if not existed:
            raise
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        LOG.warning("compiled-model cache entry %s cannot be loaded (%s); rebuilding it", path, first[:200])
        return make(cached_onnx(name, key, build, rebuild=True))


class _PerThreadCount:
    """A runner compiled once per thread count: `threads` > 0 fixes it; 0 follows torch's
    thread count in the calling thread (what the node's stage threads set), so a stage that
    gives torch 1 thread runs its network on 1 thread too. Thread-safe (one call at a time)."""

    def __init__(self, threads: int) -> None:
        self.fixed = int(threads)
        self._built: dict[int, Any] = {}
        self._lock = threading.Lock()
        self._get(self.threads())  # compile now: errors at start, not at 1st call

    def threads(self) -> int:
        return resolve_threads(self.fixed)

    def _build(self, threads: int) -> Any:
        raise NotImplementedError

    def _get(self, threads: int) -> Any:
        hit = self._built.get(threads)
        if hit is None:
            hit = self._built[threads] = self._build(threads)
        return hit

    def __call__(self, x: np.ndarray) -> np.ndarray:
        x = np.ascontiguousarray(x, dtype=np.float32)
        n = self.threads()
        with self._lock:
            return self._run(self._get(n), x)

    def _run(self, built: Any, x: np.ndarray) -> np.ndarray:
        raise NotImplementedError


_OV_CORE: list[Any] = []
_OV_CORE_LOCK = threading.Lock()


def openvino_core() -> Any:
    """The process's one ov.Core. Runners on separate Cores that infer at the same time (the
    pipelined node's 2D and 3D stages) fight over their thread pools; on one Core they share
    them (docs/performance.md, "One OpenVINO Core per process")."""
    with _OV_CORE_LOCK:
        if not _OV_CORE:
            _OV_CORE.append(import_runtime("openvino").Core())
        return _OV_CORE[0]


class OpenVINORunner(_PerThreadCount):
    """OpenVINO on the CPU: LATENCY hint, one stream, no core pinning (the CPU is shared with
    torch and ROS threads), one reused infer request per compiled model, inputs not copied.

    `per_item`: a batch runs as one inference per item. For the 2D net that is both faster and
    steady: every new batch size costs OpenVINO a new plan at its first call, which a camera
    that drops out of the set and comes back would pay each time (docs/performance.md)."""

    def __init__(self, onnx_path: Path, precision: str, threads: int, per_item: bool = False) -> None:
        ov = import_runtime("openvino")
        self.core = openvino_core()
        self.path = str(onnx_path)
        self.hint = "bf16" if precision == "bf16" else "f32"
        from .cpu import has_bf16

        if self.hint == "bf16" and not has_bf16():
            # CPUs without native bf16 (AVX2; an ONEDNN_MAX_CPU_ISA cap below it) have no bf16
            # kernels: OpenVINO either runs f32 silently or, capped, fails to build its nodes
            _warn_once("OpenVINO runs f32 here: bf16 needs native bf16 (AMX or AVX-512 BF16)")
            self.hint = "f32"
        self.name = f"OpenVINO {ov.__version__.split('-')[0]} {self.hint}"
        self.per_item = per_item
        super().__init__(threads)

    def _build(self, threads: int) -> Any:
        config = {
            "PERFORMANCE_HINT": "LATENCY",
            "NUM_STREAMS": 1,
            "INFERENCE_NUM_THREADS": threads,
            "ENABLE_CPU_PINNING": False,
            "INFERENCE_PRECISION_HINT": self.hint,
            "CACHE_DIR": str(openvino_cache(Path(self.path))),
        }
        compiled = self.core.compile_model(self.path, "CPU", config)
        return compiled, compiled.create_infer_request()

    @property
    def compiled(self) -> Any:
        """The compiled model for the current thread count."""
        return self._get(self.threads())[0]

    def _run(self, built: Any, x: np.ndarray) -> np.ndarray:
        request = built[1]
        if not self.per_item or len(x) <= 1:
            request.infer({0: x}, share_inputs=True)
            return request.get_output_tensor(0).data.copy()
        out: np.ndarray | None = None
        for i in range(len(x)):
            request.infer({0: x[i : i + 1]}, share_inputs=True)
            item = request.get_output_tensor(0).data
            if out is None:
                out = np.empty((len(x), *item.shape[1:]), item.dtype)
            out[i] = item[0]
        assert out is not None
        return out


class OnnxRuntimeRunner(_PerThreadCount):
    """An onnxruntime session (CPU, or CUDA where onnxruntime-gpu is installed)."""

    def __init__(self, onnx_path: Path, device: torch.device, threads: int) -> None:
        self.ort = ort = import_runtime("onnxruntime")
        self.providers: list[Any] = ["CPUExecutionProvider"]
        if device.type == "cuda":
            if "CUDAExecutionProvider" not in ort.get_available_providers():
                raise BackendError(
                    "estimator.backend 'onnxruntime' on CUDA needs "
                    "onnxruntime-gpu: pip install onnxruntime-gpu"
                )
            self.providers = [("CUDAExecutionProvider", {"device_id": device.index or 0})]
        self.path = str(onnx_path)
        self.name = f"onnxruntime {ort.__version__} fp32"
        super().__init__(threads)

    def _build(self, threads: int) -> Any:
        opts = self.ort.SessionOptions()
        opts.intra_op_num_threads = threads
        opts.inter_op_num_threads = 1
        opts.add_session_config_entry("session.intra_op.allow_spinning", "0")  # shared CPUs
        session = self.ort.InferenceSession(self.path, opts, providers=self.providers)
        return session, session.get_inputs()[0].name

    def _run(self, built: Any, x: np.ndarray) -> np.ndarray:
        session, name = built
        return session.run(None, {name: x})[0]


def _runner(
    backend: str, path: Path, precision: str, threads: int, device: torch.device, per_item: bool = False
) -> Any:
    if backend == "openvino":
        return OpenVINORunner(path, precision, threads, per_item)
    if backend == "onnxruntime":
        return OnnxRuntimeRunner(path, device, threads)
    raise BackendError(f"no runner for backend {backend!r}")


def views2d_runner(
    backend: str, model: torch.nn.Module, cfg: Any, precision: str, threads: int, device: torch.device
) -> Any:
    """Runner for the 2D network: (N, 3, H, W) BGR 0-255 -> (N, 57, H/8, W/8)."""
    from ..config import to_dict
    from .fast2d import for_runtime

    size = (cfg.input_width, cfg.input_height)
    graph = for_runtime(model)
    key = weights_key(graph, cfg.backbone, size)
    return load_cached(
        f"views2d_{cfg.backbone}_{size[0]}x{size[1]}",
        key,
        lambda: onnx_io.views2d_onnx(graph, size, to_dict(cfg)),
        lambda path: _runner(backend, path, precision, threads, device, per_item=True),
    )


def volumetric_runner(
    backend: str,
    net: torch.nn.Module,
    net_cfg: Any,
    grid: Any,
    precision: str,
    threads: int,
    device: torch.device,
) -> Any:
    """Runner for the volumetric network on the grid's shape: (B, C, X, Y, Z) -> (B, 53, ...)."""
    from ..config import to_dict

    x, y, z = (int(s) for s in grid.shape)
    shape = (x, y, z)
    key = weights_key(net, to_dict(net_cfg), shape)
    name = f"volumetric_v2v{net_cfg.v2v_width}_{'x'.join(map(str, shape))}"

    def build() -> bytes:
        return onnx_io.volumetric_onnx(net, net_cfg, shape, to_dict(grid))

    if precision == "int8":
        if backend != "openvino":
            raise BackendError(f"an int8 V2V runs on backend openvino only, not {backend!r}")
        return load_cached(name, key, build, lambda path: _int8_runner(path, net_cfg, grid, threads, device))
    return load_cached(name, key, build, lambda path: _runner(backend, path, precision, threads, device))


def _int8_runner(path: Path, net_cfg: Any, grid: Any, threads: int, device: torch.device) -> Any:
    """The OpenVINO runner of the int8 IR quantized from the f32 ONNX at `path` (once, cached
    beside it: runtime/int8.py); the f32 network with a warning where that cannot be had."""
    from .int8 import Int8Error, quantized_ir

    try:
        xml = quantized_ir(path, net_cfg, grid)
    except (Int8Error, OSError) as exc:
        LOG.warning("%s; the V2V runs in f32", exc)
        return _runner("openvino", path, "fp32", threads, device)
    runner = OpenVINORunner(xml, "fp32", threads)
    runner.name = runner.name.replace(" f32", " int8")
    return runner
