"""Compact wire form of one view's 2D maps (`ViewMaps`), for the split view node -> fusion node.

No ROS import: `ros/mapmsg.py` puts the result into sensor_msgs messages.

Layout ("mosaic"): the 40 map channels (14 heatmaps, then the 13 PAFs as x, y pairs in
CMU14_LIMBS order) stacked vertically into one single-channel image of (40 * h, w) pixels, row
block c = channel c. A mono image keeps the payload a standard image (viewable in any image tool)
and lets PNG's row filters see each channel as a continuous picture.

Quantization: affine with an exactly representable zero, per group (heatmaps, PAFs):
    q = clip(round(v / scale) + zero, 0, 2**bits - 1),   v' = (q - zero) * scale
from a fixed value range and a depth (8..16 bits) per group: the 3D result is sensitive to the
heatmaps' precision and hardly to the PAFs' (docs/split.md), so the default is 12 bit heatmaps,
8 bit PAFs. Fixed ranges keep the metadata constant over a stream, so a receiver never depends on
pairing a per-frame scale with the right frame. Values outside the range are clipped and counted.

Payload: "png" (lossless PNG of the mosaic, 8 bit when both groups are, else 16 bit) or "raw"
(the mosaic's bytes; 16 bit little-endian unless told otherwise). See docs/split.md for the
measured bytes and errors.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from .geometry import Camera
from .layout import NUM_JOINTS, NUM_LIMBS
from .types import ViewMaps

CODEC_VERSION = 1
NUM_CHANNELS = NUM_JOINTS + 2 * NUM_LIMBS  # 40
COMPRESSIONS = ("png", "raw")
BITS = tuple(range(8, 17))  # quantization levels 2**bits; stored in 8 bit (bits == 8) or 16 bit
# The real 2D network's maps (docs/2d-maps.md): heatmaps dip to -0.10 and peak below 1; PAF
# components reach about +-1.17. These ranges cover them with room; 8 bit steps are then
# 0.0059 (heat) and 0.0098 (PAF).
DEFAULT_HEAT_RANGE = (-0.25, 1.25)
DEFAULT_PAF_RANGE = (-1.25, 1.25)
PNG_LEVEL = 1  # zlib level: the fastest; higher levels save few bytes for much more time (docs/split.md)


def storage_dtype(*bits: int) -> type:
    """The mosaic's pixel type: uint8 when every group has 8 bits, else uint16."""
    return np.uint8 if max(bits) <= 8 else np.uint16


class MapCodecError(ValueError):
    """Maps or metadata that cannot be encoded or decoded; the message says which field."""


@dataclass(frozen=True)
class Quantizer:
    """One group's affine quantization: v' = (q - zero) * scale."""

    scale: float
    zero: int
    bits: int

    @classmethod
    def for_range(cls, lo: float, hi: float, bits: int) -> Quantizer:
        if bits not in BITS:
            raise MapCodecError(f"bits: expected an integer in 8..16, got {bits!r}")
        if not (np.isfinite(lo) and np.isfinite(hi) and lo <= 0.0 <= hi and hi > lo):
            raise MapCodecError(f"value range: expected finite lo <= 0 <= hi with hi > lo, got ({lo}, {hi})")
        qmax = (1 << bits) - 1
        scale = (hi - lo) / qmax
        return cls(float(scale), int(min(qmax, max(0, round(-lo / scale)))), bits)

    @property
    def qmax(self) -> int:
        return (1 << self.bits) - 1

    def quantize(self, values: np.ndarray, out: np.ndarray) -> int:
        """Write q into `out` (an integer view); return how many were clipped (NaN counts, -> 0)."""
        finite = np.isfinite(values)
        q = np.rint(np.where(finite, values, 0.0) / self.scale) + self.zero
        clipped = int(np.count_nonzero((q < 0) | (q > self.qmax) | ~finite))
        np.clip(q, 0, self.qmax, out=q)
        out[...] = q
        return clipped

    def dequantize(self, q: np.ndarray) -> np.ndarray:
        return (q.astype(np.float32) - np.float32(self.zero)) * np.float32(self.scale)


@dataclass(frozen=True)
class MapMeta:
    """Everything besides the payload and the camera needed to rebuild a `ViewMaps`."""

    height: int  # map rows h (the mosaic has NUM_CHANNELS * h rows)
    width: int  # map columns w
    map_to_image: np.ndarray  # (2, 3) float64
    heat: Quantizer
    paf: Quantizer
    version: int = CODEC_VERSION

    @property
    def dtype(self) -> type:
        return storage_dtype(self.heat.bits, self.paf.bits)

    @property
    def storage_bits(self) -> int:
        """8 or 16: the mosaic's pixel size (mono8 / mono16)."""
        return 8 * np.dtype(self.dtype).itemsize

    # The packing into sensor_msgs/CameraInfo's fixed arrays (docs/split.md, "Wire format"):
    #   r (9)  = map_to_image row-major (6), map h, map w, codec version
    #   p (12) = heat bits, heat scale, heat zero, paf scale, paf zero, 14, 13, paf bits, 0 x 4
    def to_fields(self) -> tuple[list[float], list[float]]:
        """(r, p): 9 and 12 float64 values for CameraInfo.r / CameraInfo.p."""
        r = [float(x) for x in self.map_to_image.ravel()] + [
            float(self.height),
            float(self.width),
            float(self.version),
        ]
        p = [
            float(self.heat.bits),
            self.heat.scale,
            float(self.heat.zero),
            self.paf.scale,
            float(self.paf.zero),
            float(NUM_JOINTS),
            float(NUM_LIMBS),
            float(self.paf.bits),
        ] + [0.0] * 4
        return r, p

    @classmethod
    def from_fields(
        cls, r: np.ndarray | list[float], p: np.ndarray | list[float], where: str = "map metadata"
    ) -> MapMeta:
        """Inverse of `to_fields`; every inconsistency is a MapCodecError naming the field."""
        r_a = np.asarray(r, dtype=np.float64).ravel()
        p_a = np.asarray(p, dtype=np.float64).ravel()
        if r_a.size != 9 or p_a.size != 12:
            raise MapCodecError(f"{where}: expected r of 9 and p of 12 values, got {r_a.size} and {p_a.size}")
        if not (np.all(np.isfinite(r_a)) and np.all(np.isfinite(p_a))):
            raise MapCodecError(f"{where}: non-finite value in r {r_a.tolist()} or p {p_a.tolist()}")
        version = int(r_a[8])
        if version != CODEC_VERSION:
            raise MapCodecError(
                f"{where}: codec version r[8] = {r_a[8]:g}, this build reads version {CODEC_VERSION}"
            )
        if (int(p_a[5]), int(p_a[6])) != (NUM_JOINTS, NUM_LIMBS):
            raise MapCodecError(
                f"{where}: p[5:7] = ({p_a[5]:g}, {p_a[6]:g}) joints, limbs; "
                f"expected ({NUM_JOINTS}, {NUM_LIMBS}) (CMU14)"
            )
        for i, name in ((0, "heat bits"), (7, "PAF bits")):
            if p_a[i] not in BITS:
                raise MapCodecError(f"{where}: p[{i}] ({name}) = {p_a[i]:g}, expected an integer in 8..16")
        h, w = int(r_a[6]), int(r_a[7])
        if h <= 0 or w <= 0 or h != r_a[6] or w != r_a[7]:
            raise MapCodecError(
                f"{where}: r[6:8] (map h, w) = ({r_a[6]:g}, {r_a[7]:g}), expected positive integers"
            )
        quant = []
        for name, i, bits in (("heat", 1, int(p_a[0])), ("paf", 3, int(p_a[7]))):
            scale, zero = float(p_a[i]), int(p_a[i + 1])
            if scale <= 0 or not 0 <= zero <= (1 << bits) - 1 or zero != p_a[i + 1]:
                raise MapCodecError(
                    f"{where}: {name} scale p[{i}] = {scale:g} must be > 0 and "
                    f"zero p[{i + 1}] = {p_a[i + 1]:g} an integer in "
                    f"[0, {(1 << bits) - 1}]"
                )
            quant.append(Quantizer(scale, zero, bits))
        return cls(h, w, r_a[:6].reshape(2, 3).copy(), quant[0], quant[1], version)


@dataclass(frozen=True)
class MapCodec:
    """Encoder/decoder settings; both ends agree through the metadata, not through config."""

    heat_bits: int = 12  # 8 bit heatmaps flip marginal 3D decisions (docs/split.md)
    paf_bits: int = 8  # PAFs at 8 bit leave the 3D result as at 12
    compression: str = "png"
    heat_range: tuple[float, float] = DEFAULT_HEAT_RANGE
    paf_range: tuple[float, float] = DEFAULT_PAF_RANGE

    def __post_init__(self) -> None:
        if self.compression not in COMPRESSIONS:
            raise MapCodecError(f"compression: expected one of {COMPRESSIONS}, got {self.compression!r}")
        self.quantizers()

    @classmethod
    def uniform(cls, bits: int, compression: str = "png") -> MapCodec:
        """Both groups at `bits`."""
        return cls(heat_bits=bits, paf_bits=bits, compression=compression)

    def quantizers(self) -> tuple[Quantizer, Quantizer]:
        return (
            Quantizer.for_range(*self.heat_range, self.heat_bits),
            Quantizer.for_range(*self.paf_range, self.paf_bits),
        )

    def quantize(self, maps: ViewMaps) -> tuple[np.ndarray, MapMeta, int]:
        """ViewMaps -> (mosaic (40 h, w) uint8/uint16, metadata, number of clipped values)."""
        h, w = maps.shape
        heat, paf = self.quantizers()
        meta = MapMeta(h, w, np.asarray(maps.map_to_image, dtype=np.float64), heat, paf)
        mosaic: np.ndarray = np.empty((NUM_CHANNELS, h, w), dtype=meta.dtype)
        clipped = heat.quantize(maps.heatmaps, mosaic[:NUM_JOINTS])
        clipped += paf.quantize(maps.pafs.reshape(2 * NUM_LIMBS, h, w), mosaic[NUM_JOINTS:])
        return mosaic.reshape(NUM_CHANNELS * h, w), meta, clipped

    def encode(self, maps: ViewMaps) -> tuple[bytes, MapMeta, int]:
        """ViewMaps -> (payload bytes, metadata, number of clipped values)."""
        mosaic, meta, clipped = self.quantize(maps)
        return payload_from_mosaic(mosaic, self.compression), meta, clipped


def payload_from_mosaic(mosaic: np.ndarray, compression: str) -> bytes:
    """The mosaic as PNG bytes or as its raw (little-endian) bytes."""
    if compression == "png":
        ok, buf = cv2.imencode(".png", mosaic, [cv2.IMWRITE_PNG_COMPRESSION, PNG_LEVEL])
        if not ok:
            raise MapCodecError(f"PNG encoding of a {mosaic.shape} {mosaic.dtype} mosaic failed")
        return buf.tobytes()
    if compression == "raw":
        return mosaic.astype(mosaic.dtype.newbyteorder("<"), copy=False).tobytes()
    raise MapCodecError(f"compression: expected one of {COMPRESSIONS}, got {compression!r}")


def mosaic_from_payload(
    data: bytes | bytearray | memoryview | np.ndarray,
    compression: str,
    meta: MapMeta,
    big_endian: bool = False,
) -> np.ndarray:
    """Payload bytes -> mosaic (40 h, w), checked against the metadata's size and bit depth."""
    rows, cols = NUM_CHANNELS * meta.height, meta.width
    dtype = np.dtype(meta.dtype)
    buf = (
        np.frombuffer(data, dtype=np.uint8)
        if not isinstance(data, np.ndarray)
        else data.view(np.uint8).ravel()
    )
    if compression == "png":
        mosaic = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED)
        if mosaic is None:
            raise MapCodecError(f"payload: not a decodable PNG ({buf.size} bytes)")
    elif compression == "raw":
        need = rows * cols * dtype.itemsize
        if buf.size != need:
            raise MapCodecError(
                f"payload: {buf.size} bytes, expected {need} ({rows} x {cols} x {dtype.itemsize})"
            )
        mosaic = buf.view(dtype.newbyteorder(">" if big_endian else "<")).reshape(rows, cols)
    else:
        raise MapCodecError(f"compression: expected one of {COMPRESSIONS}, got {compression!r}")
    if mosaic.shape != (rows, cols) or mosaic.dtype.itemsize != dtype.itemsize:
        raise MapCodecError(
            f"payload: a {mosaic.shape} {mosaic.dtype} image, expected "
            f"({rows}, {cols}) {dtype} for {NUM_CHANNELS} channels of "
            f"{meta.height} x {meta.width} at {meta.storage_bits} bit"
        )
    return mosaic


def dequantize(mosaic: np.ndarray, meta: MapMeta, camera: Camera, stamp_ns: int = 0) -> ViewMaps:
    """Mosaic + metadata + camera -> ViewMaps (float32 maps)."""
    h, w = meta.height, meta.width
    if mosaic.shape != (NUM_CHANNELS * h, w):
        raise MapCodecError(f"mosaic: shape {mosaic.shape}, expected ({NUM_CHANNELS * h}, {w})")
    chans = mosaic.reshape(NUM_CHANNELS, h, w)
    heat = meta.heat.dequantize(chans[:NUM_JOINTS])
    pafs = meta.paf.dequantize(chans[NUM_JOINTS:]).reshape(NUM_LIMBS, 2, h, w)
    return ViewMaps(camera, heat, pafs, meta.map_to_image.copy(), int(stamp_ns))


def decode(
    data: bytes | bytearray | memoryview | np.ndarray,
    compression: str,
    meta: MapMeta,
    camera: Camera,
    stamp_ns: int = 0,
    big_endian: bool = False,
) -> ViewMaps:
    """Payload bytes + metadata + camera -> ViewMaps."""
    return dequantize(mosaic_from_payload(data, compression, meta, big_endian), meta, camera, stamp_ns)


def max_abs_error(a: ViewMaps, b: ViewMaps) -> tuple[float, float]:
    """(heatmaps, PAFs) max absolute difference between two ViewMaps of the same shape."""
    return (float(np.abs(a.heatmaps - b.heatmaps).max()), float(np.abs(a.pafs - b.pafs).max()))
