"""Speed profiles: the CPU's ISA (and its ONEDNN_MAX_CPU_ISA cap), the profile `auto` picks, the
2D input sized from the rig, settings that win over the profile, the int8 V2V (no ROS)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
import torch
from conftest import DEMO_CAMERAS

from light3dpose_ros.config import EstimatorConfig
from light3dpose_ros.estimator import Estimator, EstimatorError
from light3dpose_ros.letterbox import FULL_INPUT
from light3dpose_ros.runtime import cpu, speed

FLAGS_AMX = {"avx2", "fma", "avx512f", "avx512bw", "avx512vl", "amx_bf16", "amx_tile"}
FLAGS_ZEN4 = {"avx2", "fma", "avx512f", "avx512bw", "avx512vl", "avx512_bf16", "avx512_vnni"}
FLAGS_ZEN3 = {"avx2", "fma", "avx", "sse4_2"}


def test_isa_tiers_from_flags_and_the_onednn_cap() -> None:
    assert cpu.isa_from_flags(FLAGS_AMX) == "amx"
    assert cpu.isa_from_flags(FLAGS_ZEN4) == "avx512"  # AVX-512 bf16 is not AMX
    assert cpu.isa_from_flags(FLAGS_ZEN3) == "avx2"
    assert cpu.isa_from_flags({"avx", "sse4_2"}) == "other"
    assert cpu.cap_isa("amx", "AVX2") == "avx2"
    assert cpu.cap_isa("amx", "avx512_core_bf16") == "avx512"
    assert cpu.cap_isa("avx2", "AVX512_CORE_AMX") == "avx2"  # a cap never raises the tier
    assert cpu.cap_isa("avx512", "no-such-isa") == "avx512"
    # native bf16: AMX or AVX-512 BF16, unless the cap takes it away
    assert cpu.has_native_bf16(FLAGS_AMX, "amx", "")
    assert cpu.has_native_bf16(FLAGS_ZEN4, "avx512", "")
    assert not cpu.has_native_bf16(FLAGS_ZEN4, "avx512", "AVX512_CORE")
    assert not cpu.has_native_bf16(FLAGS_ZEN4, "avx2", "AVX2")
    assert not cpu.has_native_bf16(FLAGS_ZEN3, "avx2", "")


def test_cap_from_the_environment_is_reported_as_emulated(monkeypatch) -> None:
    hardware = cpu.cpu_info().hardware_isa
    monkeypatch.setenv("ONEDNN_MAX_CPU_ISA", "AVX2")
    info = cpu.cpu_info()
    assert info.isa == ("avx2" if hardware != "other" else "other")
    assert info.emulated == (hardware in ("avx512", "amx"))
    assert not cpu.has_amx() and not cpu.has_bf16()
    from light3dpose_ros.views2d import resolve_precision

    assert resolve_precision("auto", "cpu") == "fp32"  # the AVX2 path is f32
    assert info.cores >= 1 and info.model
    if info.emulated:
        assert "emulated" in info.describe()


def test_auto_is_full_on_cuda_and_amx_and_balanced_elsewhere(monkeypatch) -> None:
    assert speed.resolve_speed_name("auto", "cuda")[0] == "full"
    monkeypatch.setenv("ONEDNN_MAX_CPU_ISA", "AVX2")
    name, why = speed.resolve_speed_name("auto", "cpu")
    assert name == "balanced" and "without AMX" in why
    assert speed.resolve_speed_name("fast", "cpu") == ("fast", "as configured")
    with pytest.raises(speed.SpeedError, match=r"estimator\.speed"):
        speed.resolve_speed_name("turbo", "cpu")


def test_input_for_rig_grows_with_the_distance(calib) -> None:
    cams = [calib.cameras[n] for n in DEMO_CAMERAS]
    centre, voxel = (0.0, 0.0, 1.2), 0.15
    size, why = speed.input_for_rig(cams, centre, voxel)
    assert size == (432, 240) and "from the rig" in why
    limit = speed.CELL_PER_VOXEL["balanced"] * voxel
    assert max(speed.cell_footprint(c, size, centre) for c in cams) <= limit
    smaller = speed.INPUT_LADDER[speed.INPUT_LADDER.index(size) - 1]
    assert max(speed.cell_footprint(c, smaller, centre) for c in cams) > limit
    # the same cameras twice as far from the stage (centres scaled about it): bigger input
    far = [replace(c, t=c.t * 2.0) for c in cams]
    assert speed.input_for_rig(far, centre, voxel)[0] > size
    assert speed.input_for_rig([], centre, voxel)[0] == FULL_INPUT
    assert speed.input_for_rig(cams, centre, voxel, speed.CELL_PER_VOXEL["fast"])[0] < size


def test_plan_settings_in_the_config_win() -> None:
    p = speed.plan("balanced", "cpu", (0, 0), [], (0, 0, 1.2), 0.15)
    assert p.input_size == FULL_INPUT and p.stages == 3 and p.v2v_precision == ""
    p = speed.plan("fast", "cpu", (328, 184), [], (0, 0, 1.2), 0.15, configured_stages=5)
    assert (p.input_size, p.input_why, p.stages, p.v2v_precision) == ((328, 184), "as configured", 5, "int8")
    assert speed.plan("full", "cpu", (0, 0), [], (0, 0, 1.2), 0.15).stages == 0
    with pytest.raises(speed.SpeedError, match="set both or neither"):
        speed.plan("full", "cpu", (432, 0), [], (0, 0, 1.2), 0.15)


def _config(**kw) -> EstimatorConfig:
    cfg = EstimatorConfig(model="identity", backend="torch", precision="fp32")
    cfg.tracker.enabled = False
    for k, v in kw.items():
        setattr(cfg, k, v)
    return cfg


def test_estimator_runs_and_describes_the_profile(calib) -> None:
    cams = {n: calib.cameras[n] for n in DEMO_CAMERAS}
    est = Estimator(_config(speed="balanced"), cams)
    v2d = est.cfg.views2d
    assert (v2d.input_width, v2d.input_height, v2d.stages) == (432, 240, 3)
    text = est.describe()
    assert "speed balanced (as configured)" in text and "432x240 (from the rig" in text
    assert "3 stages" in text
    full = Estimator(_config(speed="full"), cams)
    assert (full.cfg.views2d.input_width, full.cfg.views2d.stages) == (656, 0)
    with pytest.raises(EstimatorError, match=r"estimator\.speed"):
        Estimator(_config(speed="warp"), cams)
    # fast without OpenVINO: the V2V stays in the estimator's precision (and says so in the log)
    assert Estimator(_config(speed="fast"), cams).v2v_precision == "fp32"


def test_fewer_stages_give_the_same_map_contract(calib) -> None:
    from conftest import DEMO, read_image

    from light3dpose_ros.config import Views2DConfig
    from light3dpose_ros.model.mobilenet_thin import MobileNetThin
    from light3dpose_ros.views2d import Views2D

    image = read_image(DEMO / "00_12" / "00_12_00004500.jpg")
    out = {}
    for stages in (0, 3):
        views = Views2D(Views2DConfig(input_width=328, input_height=184, stages=stages))
        assert isinstance(views.model, MobileNetThin)
        assert len(views.model.stages) == (6 if stages == 0 else 3)
        out[stages] = views([image])[0]
    (h6, p6, a6), (h3, p3, a3) = out[0], out[3]
    assert h6.shape == h3.shape and p6.shape == p3.shape and np.array_equal(a6, a3)
    assert 0 < float(np.abs(h6 - h3).max()) < 0.8  # other maps, same people
    assert h3.max() > 0.3
    with pytest.raises(ValueError, match=r"views2d\.stages"):
        Views2D(Views2DConfig(input_width=328, input_height=184, stages=7))


@pytest.mark.slow
def test_int8_v2v_is_close_to_f32_and_cached(tmp_path, monkeypatch) -> None:
    pytest.importorskip("openvino")
    pytest.importorskip("nncf")
    monkeypatch.setenv("LIGHT3DPOSE_CACHE", str(tmp_path))
    f32 = Estimator(_config(backend="openvino", model="", speed="balanced"), {})
    int8 = Estimator(_config(backend="openvino", model="", speed="fast"), {})
    assert int8.v2v_precision == "int8" and "int8" in int8._net_runner.name
    ir = sorted(tmp_path.rglob("*-int8.xml"))
    assert len(ir) == 1 and ir[0].with_suffix(".bin").is_file()
    stamp = ir[0].stat().st_mtime_ns
    from light3dpose_ros.runtime.int8 import calibration_volumes

    x = torch.from_numpy(calibration_volumes(int8.net_cfg, int8.cfg.grid)[4])
    a, b = f32._run_net(x).numpy(), int8._run_net(x).numpy()
    diff = np.abs(a - b)
    assert 0 < diff.max() < 0.3 and diff.mean() < 0.01
    again = Estimator(_config(backend="openvino", model="", speed="fast"), {})
    assert ir[0].stat().st_mtime_ns == stamp  # read from the cache, not redone
    np.testing.assert_allclose(again._run_net(x).numpy(), b, atol=1e-5)
