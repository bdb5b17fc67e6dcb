"""Inference backends (runtime/backends.py): OpenVINO / ONNX Runtime against torch, on maps and
on skeletons; auto's choice, the compiled-model cache, threads, a missing package (no ROS)."""

from __future__ import annotations

import importlib
import threading

import cv2
import numpy as np
import pytest
import torch
from conftest import DEMO as DATA
from conftest import clean_scene, read_image

from light3dpose_ros.config import EstimatorConfig
from light3dpose_ros.estimator import Estimator, EstimatorError
from light3dpose_ros.runtime import backends
from light3dpose_ros.views2d import Views2D

CAMERAS = ["00_03", "00_06", "00_12", "00_13", "00_23"]


def config(**kw) -> EstimatorConfig:
    cfg = EstimatorConfig(model="", precision="fp32", backend="torch")
    cfg.tracker.enabled = False
    cfg.views2d.input_width, cfg.views2d.input_height = 328, 184
    for k, v in kw.items():
        setattr(cfg, k, v)
    return cfg


@pytest.fixture(scope="module")
def images() -> list[np.ndarray]:
    return [
        cv2.resize(read_image(DATA / n / f"{n}_00004500.jpg"), (480, 270), interpolation=cv2.INTER_AREA)
        for n in ("00_12", "00_13", "00_03")
    ]


def test_openvino_and_onnxruntime_fp32_maps_match_torch(images) -> None:
    cfg = config().views2d
    ref = Views2D(cfg, "cpu", "fp32")
    for backend in ("openvino", "onnxruntime"):
        other = Views2D(cfg, "cpu", "fp32", backend)
        for n in (1, 3):  # dynamic batch: any number of views
            for (h0, p0, a0), (h1, p1, a1) in zip(ref(images[:n]), other(images[:n])):
                assert h1.shape == h0.shape == (14, 23, 41)
                assert np.abs(h1 - h0).max() < 1e-3 and np.abs(p1 - p0).max() < 1e-3, backend
                np.testing.assert_array_equal(a0, a1)
        assert h0.max() > 0.3  # people are there


def test_the_openvino_2d_runner_infers_view_by_view_with_the_batched_result(images) -> None:
    views = Views2D(config().views2d, "cpu", "bf16", "openvino")
    runner = views.runner
    assert runner is not None and runner.per_item  # one plan for any number of views
    x = np.stack([views.preprocess(im)[0] for im in images])
    shapes: list[tuple] = []
    request = runner._get(runner.threads())[1]
    real_infer = request.infer

    def infer(inputs, **kw):
        shapes.append(tuple(inputs[0].shape))
        return real_infer(inputs, **kw)

    runner._built[runner.threads()] = (
        runner.compiled,
        type("R", (), {"infer": staticmethod(infer), "get_output_tensor": request.get_output_tensor})(),
    )
    per_view = runner(x)
    assert shapes == [(1, *x.shape[1:])] * len(images)
    runner.per_item = False
    batched = runner(x)
    assert shapes[-1] == x.shape
    # equal to float rounding: OpenVINO may pick other kernels per batch size on some CPUs
    np.testing.assert_allclose(per_view, batched, rtol=0, atol=1e-4)
    assert per_view.shape == (len(images), 57, 23, 41) and per_view.max() > 0.3


def test_openvino_fp32_volume_matches_torch() -> None:
    torch_est = Estimator(config(), {})
    ov_est = Estimator(config(backend="openvino"), {})
    x = torch.rand(
        1, torch_est.net_cfg.in_channels, *torch_est.grid.shape, generator=torch.Generator().manual_seed(0)
    )
    with torch.inference_mode():
        a, b = torch_est._run_net(x), ov_est._run_net(x)
    assert a.shape == b.shape and float((a - b).abs().max()) < 1e-3


def mean_error(skel, gt: np.ndarray) -> float:
    ok = skel.valid & np.isfinite(gt).all(axis=1)
    return float(np.linalg.norm(skel.joints[ok] - gt[ok], axis=1).mean())


def test_openvino_bf16_skeletons_agree_with_torch_fp32(calib) -> None:
    _, maps = clean_scene(calib, 7, tuple(CAMERAS))
    cams = {n: calib.cameras[n] for n in CAMERAS}
    fp32 = Estimator(config(), cams).fuse(maps, 0)
    bf16_est = Estimator(config(backend="openvino", precision="bf16"), cams)
    assert "backend openvino" in bf16_est.describe() and "bf16" in bf16_est.describe()
    # OpenVINO runs bf16 only where the CPU has native bf16 (else f32, and its name says so)
    from light3dpose_ros.runtime.cpu import has_bf16

    assert bf16_est._net_runner.name.endswith("bf16") == has_bf16()
    bf16 = bf16_est.fuse(maps, 0)
    assert len(fp32) == len(bf16) == 3
    for sa in fp32:
        sb = min(bf16, key=lambda s: mean_error(s, sa.joints))
        both = sa.valid & sb.valid
        assert both.sum() >= 12
        assert np.linalg.norm(sa.joints[both] - sb.joints[both], axis=1).max() < 0.03


def test_auto_picks_openvino_on_cpu_and_torch_on_cuda() -> None:
    assert backends.resolve_backend("auto", torch.device("cpu"))[0] == "openvino"
    assert backends.resolve_backend("auto", torch.device("cuda"))[0] == "torch"
    est = Estimator(config(backend="auto", precision="auto"), {})
    assert est.backend == "openvino" and "auto: OpenVINO" in est.describe()
    with pytest.raises(EstimatorError, match="expected one of"):
        Estimator(config(backend="tensorflow"), {})
    with pytest.raises(EstimatorError, match="fp32 only"):
        Estimator(config(backend="onnxruntime", precision="bf16"), {})


def test_a_missing_package_is_one_line_saying_what_to_install(monkeypatch) -> None:
    real = importlib.import_module

    def without_openvino(name: str, *args):
        if name == "openvino":
            raise ImportError("No module named 'openvino'")
        return real(name, *args)

    monkeypatch.setattr(importlib, "import_module", without_openvino)
    with pytest.raises(EstimatorError) as info:
        Estimator(config(backend="openvino"), {})
    msg = str(info.value)
    assert "pip install openvino" in msg and "\n" not in msg
    est = Estimator(config(backend="auto"), {})  # auto falls back to torch and says why
    assert est.backend == "torch" and "openvino is not installed" in est.describe()


def test_compiled_models_are_cached_and_threads_follow_the_setting(tmp_path, monkeypatch) -> None:
    monkeypatch.setenv("LIGHT3DPOSE_CACHE", str(tmp_path))  # the volume needs no 2D weights
    small = dict(model="identity", backend="openvino")
    first = Estimator(config(threads=1, **small), {})
    onnx = sorted((tmp_path / "compiled").glob("volumetric_*.onnx"))
    assert len(onnx) == 1 and any((tmp_path / "compiled" / "openvino").iterdir())
    stamp = onnx[0].stat().st_mtime_ns
    assert first._net_runner.compiled.get_property("INFERENCE_NUM_THREADS") == 1
    second = Estimator(config(threads=0, **small), {})  # 0 = torch's thread count
    assert onnx[0].stat().st_mtime_ns == stamp  # not exported again
    assert second._net_runner.compiled.get_property("INFERENCE_NUM_THREADS") == torch.get_num_threads()
    x = torch.rand(1, first.net_cfg.in_channels, *first.grid.shape)
    np.testing.assert_allclose(first._run_net(x).numpy(), second._run_net(x).numpy(), atol=1e-5)
    # threads 0 follows torch's count in the calling thread (the node's stage threads set it)
    seen = {}

    def stage() -> None:
        torch.set_num_threads(1)
        seen["out"] = second._run_net(x).numpy()
        seen["threads"] = second._net_runner.compiled.get_property("INFERENCE_NUM_THREADS")

    worker = threading.Thread(target=stage)
    worker.start()
    worker.join()
    assert seen["threads"] == 1
    np.testing.assert_allclose(seen["out"], first._run_net(x).numpy(), atol=1e-5)


def test_the_split_2d_graph_computes_the_same_network() -> None:
    from light3dpose_ros.model.tfpose_weights import load_mobilenet_thin
    from light3dpose_ros.runtime.fast2d import SplitMobileNetThin, for_runtime

    model = load_mobilenet_thin()
    split = for_runtime(model)
    assert isinstance(split, SplitMobileNetThin)
    x = torch.rand(2, 3, 64, 96, generator=torch.Generator().manual_seed(0)) * 255
    with torch.inference_mode():
        a, b = model(x), split(x)
    assert a.shape == b.shape == (2, 57, 8, 12)
    assert float((a - b).abs().max()) < 1e-4


def test_an_unwritable_cache_falls_back_to_a_temporary_one_with_one_warning(
    tmp_path, monkeypatch, caplog
) -> None:
    """A cache that cannot be written (here a file where the folder should be) does not fail
    the run: the models go to a private temporary cache, and one warning names the remedy."""
    import tempfile

    blocker = tmp_path / "not_a_folder"
    blocker.write_text("")
    monkeypatch.setenv("LIGHT3DPOSE_CACHE", str(blocker))
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    monkeypatch.setattr(backends, "_WARNED", set())
    with caplog.at_level("WARNING", logger="light3dpose_ros.runtime.backends"):
        Estimator(config(model=str(_checkpoint(tmp_path)), backend="openvino"), {})
        Estimator(config(model=str(_checkpoint(tmp_path)), backend="openvino"), {})
    warnings = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert len(warnings) == 1 and "LIGHT3DPOSE_CACHE" in warnings[0], warnings
    assert list((tmp_path / "tmp").glob("light3dpose-*/compiled/volumetric_*.onnx"))


def _checkpoint(tmp_path):
    """A volumetric checkpoint with fixed weights ("identity" draws new ones per process)."""
    from light3dpose_ros.model.volumetric import VolumetricConfig, VolumetricNet, save_checkpoint

    path = tmp_path / "net.pt"
    if not path.exists():
        torch.manual_seed(0)
        save_checkpoint(path, VolumetricNet(VolumetricConfig()))
    return path


def _cache_with_2d_weights(tmp_path):
    """A cache of this test's own holding a copy of the converted 2D weights."""
    import shutil

    from light3dpose_ros.model.tfpose_weights import converted_path

    cache = tmp_path / "cache"
    cache.mkdir()
    shutil.copy(converted_path(), cache / "mobilenet_thin.pt")  # a copy: the real cache is read
    return cache


@pytest.mark.parametrize("network, record", [("views2d", True), ("volumetric", True), ("volumetric", False)])
def test_a_truncated_cache_entry_is_rebuilt_once_with_a_warning(
    tmp_path, monkeypatch, caplog, network, record
) -> None:
    """A cached ONNX cut to half its size (OpenVINO cannot parse it): the next start warns naming the file, rebuilds it and gives the same output; the
    start after that is silent. Without its size + sha256 record (an entry written before
    records) the runtime's failure to load it triggers the same rebuild."""
    from light3dpose_ros.model.tfpose_weights import converted_path

    if network == "views2d" and not converted_path().exists():
        pytest.skip("converted 2D weights not found (light3dpose setup-weights)")
    monkeypatch.setenv("LIGHT3DPOSE_CACHE", str(_cache_with_2d_weights(tmp_path)))
    ckpt = _checkpoint(tmp_path)

    def run() -> np.ndarray:
        if network == "views2d":
            cfg = config().views2d
            views = Views2D(cfg, "cpu", "fp32", backend="openvino")
            assert views.runner is not None
            return views.runner(rng.uniform(0, 255, (1, 3, 184, 328)).astype(np.float32))
        est = Estimator(config(model=str(ckpt), backend="openvino"), {})
        x = torch.rand(
            1, est.net_cfg.in_channels, *est.grid.shape, generator=torch.Generator().manual_seed(0)
        )
        return est._run_net(x).numpy()

    rng = np.random.default_rng(0)
    before = run()
    (entry,) = (tmp_path / "cache" / "compiled").glob(f"{network}_*.onnx")
    size = entry.stat().st_size
    if not record:
        entry.with_name(entry.name + ".sha256").unlink()
    entry.write_bytes(entry.read_bytes()[: size // 2])
    for blob in (tmp_path / "cache" / "compiled" / "openvino").glob("*.blob"):
        blob.unlink()  # what OpenVINO compiled from the whole file
    caplog.clear()
    with caplog.at_level("WARNING", logger="light3dpose_ros.runtime.backends"):
        rng = np.random.default_rng(0)
        again = run()
    warnings = [r.getMessage() for r in caplog.records if r.levelname == "WARNING"]
    assert len(warnings) == 1 and str(entry) in warnings[0] and "rebuilding" in warnings[0]
    np.testing.assert_allclose(again, before, atol=1e-5)
    assert entry.stat().st_size == size and entry.with_name(entry.name + ".sha256").exists()
    caplog.clear()
    with caplog.at_level("WARNING", logger="light3dpose_ros.runtime.backends"):
        run()
    assert not [r for r in caplog.records if r.levelname == "WARNING"]


def _read_only(cache, *command: str) -> list[str]:
    """`command` in a user + mount namespace where `cache` is a read-only bind mount."""
    import shlex

    return [
        "unshare",
        "-rm",
        "sh",
        "-c",
        f"mount --bind {shlex.quote(str(cache))} {shlex.quote(str(cache))} && "
        f"mount -o remount,bind,ro {shlex.quote(str(cache))} && "
        f"exec {' '.join(shlex.quote(c) for c in command)}",
    ]


PROBE = """
import logging, sys, torch
logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(message)s")
from light3dpose_ros.config import EstimatorConfig
from light3dpose_ros.estimator import Estimator
cfg = EstimatorConfig(model=sys.argv[1], precision="fp32", backend="openvino")
est = Estimator(cfg, {})
x = torch.rand(1, est.net_cfg.in_channels, *est.grid.shape,
               generator=torch.Generator().manual_seed(0))
print(repr(float(est._run_net(x).double().sum())))
"""


def test_a_read_only_cache_is_used_as_it_is(tmp_path) -> None:
    """A cache on a read-only mount (a container image, a system install) that holds every
    model runs with no warning and writes nothing anywhere; an empty read-only cache runs too,
    from a temporary cache, with one warning."""
    import os
    import subprocess
    import sys
    from pathlib import Path

    if subprocess.run(["unshare", "-rm", "true"], capture_output=True).returncode != 0:
        pytest.skip("no user namespaces here for a read-only bind mount")
    cache, empty, tmp = tmp_path / "cache", tmp_path / "empty", tmp_path / "tmp"
    for d in (cache, empty, tmp):
        d.mkdir()
    ckpt = _checkpoint(tmp_path)
    env = dict(
        os.environ,
        PYTHONPATH=str(Path(__file__).resolve().parents[1]),
        LIGHT3DPOSE_CACHE=str(cache),
        TMPDIR=str(tmp),
    )
    cmd = [sys.executable, "-c", PROBE, str(ckpt)]
    filled = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    assert filled.returncode == 0, filled.stderr
    files = sorted(p.relative_to(cache) for p in cache.rglob("*"))
    assert any(p.suffix == ".blob" for p in files)
    ro = subprocess.run(_read_only(cache, *cmd), env=env, capture_output=True, text=True, timeout=300)
    assert ro.returncode == 0, ro.stderr
    assert "WARNING" not in ro.stderr and "Traceback" not in ro.stderr, ro.stderr
    assert ro.stdout == filled.stdout
    assert sorted(p.relative_to(cache) for p in cache.rglob("*")) == files
    assert not list(tmp.iterdir())  # no fallback was needed
    env["LIGHT3DPOSE_CACHE"] = str(empty)
    bare = subprocess.run(_read_only(empty, *cmd), env=env, capture_output=True, text=True, timeout=300)
    assert bare.returncode == 0, bare.stderr
    warnings = [line for line in bare.stderr.splitlines() if line.startswith("WARNING")]
    assert len(warnings) == 1 and "cannot be written" in warnings[0], bare.stderr
    assert bare.stdout == filled.stdout
    assert not list(empty.iterdir()) and list(tmp.glob("light3dpose-*/compiled/*.onnx"))


def test_prune_keeps_the_newest_entries_with_their_records(tmp_path) -> None:
    import os

    for k in range(4):
        entry = tmp_path / f"volumetric_x-{k}.onnx"
        entry.write_bytes(b"x")
        (tmp_path / f"{entry.name}.sha256").write_text("1 00\n")
        os.utime(entry, (k, k))
    (tmp_path / "volumetric_x-gone.onnx.sha256").write_text("1 00\n")  # its entry pruned
    backends.prune(tmp_path, keep=2)
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "volumetric_x-2.onnx",
        "volumetric_x-2.onnx.sha256",
        "volumetric_x-3.onnx",
        "volumetric_x-3.onnx.sha256",
    ]
