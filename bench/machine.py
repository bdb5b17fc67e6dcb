"""What a benchmark ran on, printed first and stored in its JSON: CPU model, vector ISA (and
whether ONEDNN_MAX_CPU_ISA emulates a lesser one), cores, load, versions; and, for an Estimator,
its backend, precision, speed profile and 2D input size. Numbers are only comparable between
runs whose lines match."""

from __future__ import annotations

import os
import platform
from typing import Any


def machine_info() -> dict[str, Any]:
    import torch

    from light3dpose_ros.runtime.cpu import cpu_info

    cpu = cpu_info()
    info: dict[str, Any] = {
        "cpu": cpu.model,
        "isa": cpu.isa,
        "hardware_isa": cpu.hardware_isa,
        "isa_emulated": cpu.emulated,
        "onednn_max_cpu_isa": cpu.cap,
        "bf16": cpu.bf16,
        "cores": cpu.cores,
        "load_1min": round(os.getloadavg()[0], 2),
        "python": platform.python_version(),
        "torch": torch.__version__,
        "torch_cpu_capability": torch.backends.cpu.get_cpu_capability(),
    }
    try:
        import openvino

        info["openvino"] = openvino.__version__.split("-")[0]
    except ImportError:
        info["openvino"] = None
    return info


def machine_line(info: dict[str, Any] | None = None) -> str:
    i = info or machine_info()
    emulated = (
        f" capped to {i['isa']} by ONEDNN_MAX_CPU_ISA={i['onednn_max_cpu_isa']} "
        f"(EMULATED: real {i['isa']} hardware is the reference)"
        if i["isa_emulated"]
        else ""
    )
    bf16 = " + native bf16" if i["bf16"] else ""
    return (
        f"machine: {i['cpu']}, {i['cores']} cores, ISA {i['hardware_isa']}{emulated}{bf16}; "
        f"load {i['load_1min']}; torch {i['torch']} ({i['torch_cpu_capability']}), "
        f"OpenVINO {i['openvino']}"
    )


def estimator_info(est: Any) -> dict[str, Any]:
    """The path an Estimator runs, as the benchmarks report it."""
    v2d = est.cfg.views2d
    return {
        "backend": est.backend,
        "precision": est.precision,
        "v2v_precision": getattr(est, "v2v_precision", est.precision),
        "speed": est.speed.name,
        "speed_why": est.speed.why,
        "input": f"{v2d.input_width}x{v2d.input_height}",
        "stages": v2d.stages,
    }
