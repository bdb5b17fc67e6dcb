"""What the CPU can do fast: its model, cores and vector ISA, the one source for every choice
that depends on it (`precision: auto`, `speed: auto`) and for what the benchmarks report.

The ISA tiers, best first: `amx` (AMX bf16 tiles), `avx512`, `avx2` (with FMA), `other`; and
`bf16`: native bf16 dot products (AMX, or AVX-512 BF16 as on AMD Zen 4 and Intel Cooper Lake),
where bf16 inference pays off (docs/performance.md, "bf16 without AMX"). `ONEDNN_MAX_CPU_ISA`
caps the tier as it caps oneDNN's kernels in torch and in OpenVINO's CPU plugin (both honour
it: docs/performance.md, "Measuring the AVX2 path"), so `ONEDNN_MAX_CPU_ISA=AVX2` on an AMX
machine runs, and reports, the AVX2 path. Emulated: real AVX2 hardware stays the reference for
speed.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

ISA_TIERS = ("other", "avx2", "avx512", "amx")  # worst to best
# ONEDNN_MAX_CPU_ISA values (oneDNN's names, lower case) -> our tier
_ONEDNN_CAPS = {
    "sse41": "other",
    "avx": "other",
    "avx2": "avx2",
    "avx2_vnni": "avx2",
    "avx2_vnni_2": "avx2",
    "avx512_core": "avx512",
    "avx512_core_vnni": "avx512",
    "avx512_core_bf16": "avx512",
    "avx10_1_512": "avx512",
    "avx512_core_fp16": "avx512",
    "avx512_core_amx": "amx",
    "avx10_1_512_amx": "amx",
    "avx512_core_amx_fp16": "amx",
    "avx10_1_512_amx_fp16": "amx",
    "default": "amx",
    "all": "amx",
}


@dataclass(frozen=True)
class CpuInfo:
    """The CPU as the speed choices see it."""

    model: str  # /proc/cpuinfo "model name"
    cores: int  # CPUs this process may run on
    hardware_isa: str  # the best tier the CPU has
    isa: str  # the tier used: hardware_isa capped by ONEDNN_MAX_CPU_ISA
    cap: str  # ONEDNN_MAX_CPU_ISA as set ("" = none)
    bf16: bool = False  # native bf16 (AMX or AVX-512 BF16), not capped away

    @property
    def emulated(self) -> bool:
        """True when ONEDNN_MAX_CPU_ISA holds the CPU below what it has."""
        return self.isa != self.hardware_isa

    def describe(self) -> str:
        cap = f", capped to {self.isa} by ONEDNN_MAX_CPU_ISA={self.cap} (emulated)" if self.emulated else ""
        bf16 = " + bf16" if self.bf16 else ""
        return f"{self.model}, {self.cores} cores, {self.hardware_isa}{bf16}{cap}"


def isa_from_flags(flags: set[str]) -> str:
    """The ISA tier of a /proc/cpuinfo flag set."""
    if "amx_bf16" in flags and "amx_tile" in flags:
        return "amx"
    if {"avx512f", "avx512bw", "avx512vl"} <= flags:
        return "avx512"
    if {"avx2", "fma"} <= flags:
        return "avx2"
    return "other"


_CAPS_WITHOUT_BF16 = ("avx512_core", "avx512_core_vnni")


def has_native_bf16(flags: set[str], isa: str, cap: str) -> bool:
    """AMX or AVX-512 BF16 in the flags, and usable under the cap (tier avx512 or above and not
    an AVX-512 cap below AVX512_CORE_BF16)."""
    if not ({"amx_bf16", "avx512_bf16"} & flags) or isa not in ("avx512", "amx"):
        return False
    return cap.strip().lower() not in _CAPS_WITHOUT_BF16


def cap_isa(isa: str, cap: str) -> str:
    """`isa` held at or below the tier of an ONEDNN_MAX_CPU_ISA value (unknown values: no cap)."""
    tier = _ONEDNN_CAPS.get(cap.strip().lower())
    if tier is None:
        return isa
    return min(isa, tier, key=ISA_TIERS.index)


@lru_cache(maxsize=1)
def _proc_cpuinfo() -> tuple[str, frozenset[str]]:
    model, flags = "unknown CPU", frozenset[str]()
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return model, flags
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key = key.strip()
        if key == "model name" and model == "unknown CPU":
            model = value.strip()
        elif key == "flags" and not flags:
            flags = frozenset(value.split())
    return model, flags


def cpu_info() -> CpuInfo:
    """This machine's CpuInfo (the cap read from the environment at each call)."""
    model, flags = _proc_cpuinfo()
    hardware = isa_from_flags(set(flags))
    cap = os.environ.get("ONEDNN_MAX_CPU_ISA", "")
    try:
        cores = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        cores = os.cpu_count() or 1
    isa = cap_isa(hardware, cap)
    return CpuInfo(model, cores, hardware, isa, cap, has_native_bf16(set(flags), isa, cap))


def has_amx() -> bool:
    """AMX bf16 usable (and not capped away)."""
    return cpu_info().isa == "amx"


def has_bf16() -> bool:
    """Native bf16 usable (AMX or AVX-512 BF16, not capped away): where bf16 inference pays."""
    return cpu_info().bf16
