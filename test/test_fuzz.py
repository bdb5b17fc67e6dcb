"""Property tests (hypothesis) over everything that parses outside input: calibration files of
every format, lift lines, Image / CompressedImage / CameraInfo conversions, and synchronizer
stamp sequences. Properties: nothing raises but the package's own error classes, nothing hangs,
and the synchronizer keeps its invariants whatever one camera sends.

Deterministic and bounded for CI: one fixed profile (derandomize, no deadline, no example
database), 400 examples per property; the whole module runs in well under 2 minutes.
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml
from calib_samples import CAMS, READS_OF, SAMPLES, TMP
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from light3dpose_ros.bags.msgtypes import typestore
from light3dpose_ros.calib.load import load_calibration
from light3dpose_ros.calib.ours import save_calibration
from light3dpose_ros.calib.rig import Calibration, CalibrationError
from light3dpose_ros.msgs.sensor import ConvertError, camera_from_info, compressed_to_bgr, image_to_bgr
from light3dpose_ros.sync import ApproximateTimeSynchronizer
from light3dpose_ros.tools.lift import LineError, parse_line

settings.register_profile(
    "light3dpose-fuzz",
    derandomize=True,
    deadline=None,
    database=None,
    print_blob=False,
    max_examples=400,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much, HealthCheck.data_too_large],
)
FUZZ = settings.get_profile("light3dpose-fuzz")
S = 1_000_000_000


def test_every_sample_is_valid() -> None:
    """The mutations below start from files that load."""
    d = TMP / "valid"
    d.mkdir(exist_ok=True)
    for name, data in SAMPLES.items():
        (d / name).write_bytes(data)
    for name in SAMPLES:
        if name != "caminfo.yaml":
            assert load_calibration(d / READS_OF.get(name, name)).cameras, name


def _load_mutated(name: str, data: bytes) -> None:
    d = Path(tempfile.mkdtemp(dir=TMP))
    for other, text in SAMPLES.items():
        (d / other).write_bytes(text)
    (d / name).write_bytes(data)
    try:
        calib = load_calibration(d / READS_OF.get(name, name))
    except CalibrationError:
        return
    assert calib.cameras
    for cam in calib.cameras.values():
        assert np.all(np.isfinite(cam.K)) and cam.width > 0 and cam.height > 0


@st.composite
def _mutated_bytes(draw: Any, sample: bytes) -> bytes:
    data = bytearray(sample)
    for _ in range(draw(st.integers(1, 6))):
        op = draw(st.sampled_from(["flip", "delete", "insert", "truncate", "dup"]))
        if not data:
            break
        i = draw(st.integers(0, len(data) - 1))
        if op == "flip":
            data[i] ^= draw(st.integers(1, 255))
        elif op == "delete":
            del data[i : i + draw(st.integers(1, 16))]
        elif op == "insert":
            data[i:i] = (
                draw(st.binary(min_size=1, max_size=8))
                if draw(st.booleans())
                else draw(
                    st.sampled_from(
                        [
                            b"nan",
                            b"1e400",
                            b"-",
                            b'"',
                            b"{",
                            b"[",
                            b"\n  ",
                            b"\xff",
                            b"0" * 400,
                            b": ",
                            b"c0",
                            b"10" * 200,
                        ]
                    )
                )
            )
        elif op == "truncate":
            del data[i:]
        else:
            j = draw(st.integers(i, min(len(data), i + 64)))
            data[j:j] = data[i:j]
    return bytes(data)


@FUZZ
@given(data=st.data(), name=st.sampled_from(sorted(SAMPLES)))
def test_damaged_calibration_files_raise_only_calibration_errors(data: Any, name: str) -> None:
    _load_mutated(name, data.draw(_mutated_bytes(SAMPLES[name])))


JSONISH = st.recursive(
    st.none()
    | st.booleans()
    | st.integers(-(10**30), 10**30)
    | st.sampled_from([10**400, -1, 0])
    | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=10) | st.dictionaries(st.text(max_size=6), inner, max_size=5),
    max_leaves=25,
)


@st.composite
def _replaced_values(draw: Any, sample: Any) -> Any:
    """The sample's structure with a few values (at any depth) replaced by arbitrary ones."""

    def paths(node: Any, prefix: tuple) -> list[tuple]:
        out = [prefix]
        if isinstance(node, dict):
            for k, v in node.items():
                out += paths(v, (*prefix, k))
        elif isinstance(node, list):
            for i, v in enumerate(node):
                out += paths(v, (*prefix, i))
        return out

    obj = json.loads(json.dumps(sample))
    for _ in range(draw(st.integers(1, 3))):
        where = draw(st.sampled_from(paths(obj, ())))
        value = draw(JSONISH)
        if not where:
            obj = value
            continue
        node = obj
        try:
            for key in where[:-1]:
                node = node[key]
            node[where[-1]] = value
        except (KeyError, IndexError, TypeError):
            pass
    return obj


@FUZZ
@given(
    data=st.data(),
    name=st.sampled_from(
        ["ours.yaml", "ours.json", "panoptic.json", "voxelpose.json", "rig_caminfo.yaml", "caminfo.yaml"]
    ),
)
def test_calibration_with_arbitrary_values_raises_only_calibration_errors(data: Any, name: str) -> None:
    obj = data.draw(_replaced_values(yaml.safe_load(SAMPLES[name])))
    try:
        text = (yaml.safe_dump(obj) if name.endswith(".yaml") else json.dumps(obj, allow_nan=True)).encode()
    except (ValueError, OverflowError, yaml.YAMLError):
        return
    _load_mutated(name, text)


# --- lift lines ----------------------------------------------------------------------------------
PERSON = {"layout": "cmu14", "keypoints": [[100.0 + j, 200.0 + j, 0.9] for j in range(14)]}
LINE = {"stamp_ns": 1, "views": {"c0": [PERSON], "c1": []}}


@FUZZ
@given(data=st.data())
def test_lift_lines_raise_only_line_errors(data: Any) -> None:
    kind = data.draw(st.sampled_from(["values", "bytes", "json"]))
    if kind == "values":
        text = json.dumps(data.draw(_replaced_values(LINE)), allow_nan=True)
    elif kind == "bytes":
        text = data.draw(_mutated_bytes(json.dumps(LINE).encode())).decode("utf-8", "replace")
    else:
        text = json.dumps(data.draw(JSONISH), allow_nan=True)
    try:
        stamp, views = parse_line(text, CAMS, 0.05)
    except LineError:
        return
    assert isinstance(stamp, int) and 0 <= stamp < 2**63
    for people in views.values():
        for kp in people:
            assert kp.shape == (14, 3)


# --- live message conversions -------------------------------------------------------------------
TYPES = typestore().types
ENCODINGS = [
    "bgr8",
    "rgb8",
    "mono8",
    "bgra8",
    "rgba8",
    "mono16",
    "16UC1",
    "32FC1",
    "yuv422",
    "bayer_rggb8",
    "",
    "BGR8",
    "8UC3",
    "nonsense",
]


@FUZZ
@given(
    encoding=st.sampled_from(ENCODINGS),
    width=st.integers(-2, 2**32),
    height=st.integers(-2, 2**32),
    step=st.integers(-2, 2**32),
    data=st.binary(max_size=512),
    bigendian=st.integers(0, 255),
    small=st.booleans(),
)
def test_image_messages_raise_only_convert_errors(
    encoding: str, width: int, height: int, step: int, data: bytes, bigendian: int, small: bool
) -> None:
    if small:  # sizes that can match the data, so the decoding itself runs
        width, height, step = width % 9, height % 9, step % 40
    msg = TYPES["sensor_msgs/msg/Image"](
        header=TYPES["std_msgs/msg/Header"](
            stamp=TYPES["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id=""
        ),
        height=height,
        width=width,
        encoding=encoding,
        is_bigendian=bigendian,
        step=step,
        data=np.frombuffer(data, np.uint8),
    )
    try:
        img = image_to_bgr(msg)
    except ConvertError:
        return
    assert img.ndim == 3 and img.shape[2] == 3 and img.dtype == np.uint8
    assert img.shape[:2] == (height, width)


_JPEG = cv2.imencode(".jpg", np.full((8, 8, 3), 99, np.uint8))[1].tobytes()
_PNG = cv2.imencode(".png", np.full((8, 8, 3), 99, np.uint8))[1].tobytes()


@FUZZ
@given(
    data=st.data(),
    fmt=st.sampled_from(
        ["jpeg", "png", "jpg", "bgr8; jpeg compressed bgr8", "rgb8; png compressed", "tiff", "", "JPEG"]
    ),
)
def test_compressed_images_raise_only_convert_errors(data: Any, fmt: str) -> None:
    raw = data.draw(st.sampled_from([_JPEG, _PNG, b""]) | st.binary(max_size=256))
    if raw and data.draw(st.booleans()):
        raw = data.draw(_mutated_bytes(raw))
    msg = TYPES["sensor_msgs/msg/CompressedImage"](
        header=TYPES["std_msgs/msg/Header"](
            stamp=TYPES["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id=""
        ),
        format=fmt,
        data=np.frombuffer(raw, np.uint8),
    )
    try:
        img = compressed_to_bgr(msg)
    except ConvertError:
        return
    assert img.ndim == 3 and img.shape[2] == 3


FLOATS = st.floats(allow_nan=True, allow_infinity=True) | st.sampled_from([0.0, 1e-300, 1e300])


@FUZZ
@given(
    k=st.lists(FLOATS, max_size=12) | st.just([900.0, 0, 640, 0, 900, 360, 0, 0, 1]),
    d=st.lists(FLOATS, max_size=9),
    model=st.sampled_from(["plumb_bob", "rational_polynomial", "equidistant", "none", "", "PLUMB_BOB"]),
    width=st.integers(-1, 2**32 - 1),
    height=st.integers(-1, 2**32 - 1),
)
def test_camera_info_raises_only_convert_errors(
    k: list, d: list, model: str, width: int, height: int
) -> None:
    msg = TYPES["sensor_msgs/msg/CameraInfo"](
        header=TYPES["std_msgs/msg/Header"](
            stamp=TYPES["builtin_interfaces/msg/Time"](sec=0, nanosec=0), frame_id=""
        ),
        height=height,
        width=width,
        distortion_model=model,
        d=np.asarray(d, np.float64),
        k=np.asarray(k, np.float64),
        r=np.eye(3).ravel(),
        p=np.zeros(12),
        binning_x=0,
        binning_y=0,
        roi=TYPES["sensor_msgs/msg/RegionOfInterest"](
            x_offset=0, y_offset=0, height=0, width=0, do_rectify=False
        ),
    )
    try:
        cam = camera_from_info(msg, CAMS["c0"])
    except ConvertError:
        return
    assert np.all(np.isfinite(cam.K)) and cam.width == width


# --- synchronizer --------------------------------------------------------------------------------
BAD_STAMP = st.one_of(
    st.integers(-(2**63) + 1, 2**63 - 1),  # anything
    st.integers(0, 40).map(lambda k: 1000 * S + k * S // 5),  # a healthy frame's time
    st.integers(-50, 50).map(lambda k: 1000 * S + k * 10**7),  # near the healthy ones
    st.sampled_from([0, 2**63 - 1, 200 * 365 * 86400 * S, -(2**62)]),
)  # far past / future


@FUZZ
@given(n=st.integers(2, 6), data=st.data())
def test_a_healthy_subset_keeps_producing_sets_whatever_one_camera_sends(n: int, data: Any) -> None:
    """Cameras 0..n-2 send one stamp per frame (period 0.2 s, jitter <= 5 ms, shuffled within
    the frame); camera n-1 sends arbitrary stamps at arbitrary moments, or stops. With
    min_cameras <= n-1 every healthy frame comes out as one set holding all n-1 healthy
    messages of that frame, every set spreads less than slop and has >= min_cameras cameras."""
    names = [f"c{i}" for i in range(n)]
    m = data.draw(st.integers(1, n - 1))
    slop = 0.05
    out: list = []
    sync = ApproximateTimeSynchronizer(names, data.draw(st.integers(3, 12)), slop, m, out.append)
    frames = 40
    bad = data.draw(st.lists(st.tuples(st.integers(0, frames - 1), BAD_STAMP), max_size=80))
    bad_at: dict[int, list[int]] = {}
    for k, stamp in bad:
        bad_at.setdefault(k, []).append(stamp)
    for k in range(frames):
        order = data.draw(st.permutations(names[:-1]))
        for i, name in enumerate(order):
            jitter = data.draw(st.integers(-5, 5)) * 10**6
            sync.add(name, 1000 * S + k * S // 5 + jitter, (name, k))
            if i == len(order) // 2:
                for stamp in bad_at.get(k, []):
                    sync.add(names[-1], stamp, (names[-1], -1))
    sync.flush()
    for s in out:
        assert s.spread_ns < slop * S
        assert len(s.items) >= m
    healthy = [
        frozenset((nm, k) for nm, (_, k) in ((nm, v) for nm, v in s.items.items()) if nm != names[-1])
        for s in out
    ]
    for k in range(frames):
        assert frozenset((nm, k) for nm in names[:-1]) in healthy, f"frame {k} lost"


@FUZZ
@given(n=st.integers(1, 5), data=st.data())
def test_any_stamp_sequence_keeps_the_invariants(n: int, data: Any) -> None:
    """Out of order, duplicates, far past and future, unknown cameras: sets spread < slop, hold
    >= min_cameras distinct cameras, each message at most once; the queues stay bounded."""
    names = [f"c{i}" for i in range(n)]
    m = data.draw(st.integers(0, n))
    q = data.draw(st.integers(1, 8))
    slop = data.draw(st.sampled_from([0.001, 0.05, 1.0]))
    out: list = []
    sync = ApproximateTimeSynchronizer(names, q, slop, m, out.append)
    msgs = data.draw(st.lists(st.tuples(st.sampled_from([*names, "zz"]), BAD_STAMP), max_size=120))
    for i, (name, stamp) in enumerate(msgs):
        sync.add(name, stamp, i)
        assert sync.stats()["queued"] <= q * n
    sync.flush()
    used = [i for s in out for i in s.items.values()]
    assert len(used) == len(set(used))
    for s in out:
        assert s.spread_ns < slop * S
        assert len(s.items) >= (m or n)
    stats = sync.stats()
    assert stats["received"] == len(msgs) and stats["queued"] == 0
    dropped = sum(v for k, v in stats.items() if k.startswith("drop_"))
    assert len(used) + dropped == len(msgs)


# --- no output onto an input, for every command --------------------------------------------------
def _tree(folder: Path) -> dict[str, bytes]:
    """Every entry under `folder` (links as their target's text) and every file's bytes."""
    out: dict[str, bytes] = {}
    for p in sorted(folder.rglob("*")):
        key = str(p.relative_to(folder))
        out[key] = (
            b"-> " + str(os.readlink(p)).encode()
            if p.is_symlink()
            else p.read_bytes()
            if p.is_file()
            else b"<dir>"
        )
    return out


def _inputs(d: Path) -> dict[str, Path]:
    """Small input files of every kind the commands read (the refusal comes before parsing)."""
    save_calibration(Calibration(dict(CAMS)), d / "rig.yaml")
    (d / "cfg.yaml").write_text("sync: {slop: 0.05}\n")
    (d / "bag.mcap").write_bytes(b"\x89MCAP0\r\n" + bytes(range(256)))
    (d / "v.jsonl").write_text(json.dumps(LINE) + "\n")
    cv2.imwrite(str(d / "a.png"), np.zeros((8, 8, 3), np.uint8))
    (d / "r.json").write_text("{}")
    (d / "images" / "c0").mkdir(parents=True)
    cv2.imwrite(str(d / "images" / "c0" / "000.png"), np.zeros((8, 8, 3), np.uint8))
    (d / "init.pt").write_bytes(b"PK\x03\x04 not a checkpoint")
    (d / "sub").mkdir()
    return {
        p: d / p
        for p in (
            "rig.yaml",
            "cfg.yaml",
            "bag.mcap",
            "v.jsonl",
            "a.png",
            "r.json",
            "images",
            "images/c0/000.png",
            "init.pt",
        )
    }


# command -> (the inputs it reads, argv builder from (inputs, output path))
COMMANDS = {
    "replay": (
        ["bag.mcap", "rig.yaml", "cfg.yaml"],
        lambda i, o: [
            "replay",
            str(i["bag.mcap"]),
            "-o",
            o,
            "--calibration",
            str(i["rig.yaml"]),
            "--config",
            str(i["cfg.yaml"]),
        ],
    ),
    "replay --png": (
        ["bag.mcap", "rig.yaml"],
        lambda i, o: [
            "replay",
            str(i["bag.mcap"]),
            "-o",
            str(i["bag.mcap"].parent / "new.mcap"),
            "--png",
            o,
            "--calibration",
            str(i["rig.yaml"]),
        ],
    ),
    "lift": (
        ["v.jsonl", "rig.yaml", "cfg.yaml"],
        lambda i, o: [
            "lift",
            "--cameras",
            str(i["rig.yaml"]),
            "--detections",
            str(i["v.jsonl"]),
            "--output",
            o,
            "--config",
            str(i["cfg.yaml"]),
        ],
    ),
    "convert-calib": (["rig.yaml"], lambda i, o: ["convert-calib", str(i["rig.yaml"]), "-o", o]),
    "make-bag": (
        ["images", "images/c0/000.png", "rig.yaml"],
        lambda i, o: ["make-bag", "--images", str(i["images"]), "--calibration", str(i["rig.yaml"]), "-o", o],
    ),
    "make-bag --calib-out": (
        ["images", "images/c0/000.png", "rig.yaml"],
        lambda i, o: [
            "make-bag",
            "--images",
            str(i["images"]),
            "--calibration",
            str(i["rig.yaml"]),
            "-o",
            str(i["images"].parent / "new_bag"),
            "--calib-out",
            o,
        ],
    ),
    "detect2d": (["a.png"], lambda i, o: ["detect2d", str(i["a.png"]), "-o", o]),
    "eval --plot": (["r.json"], lambda i, o: ["eval", "--replot", str(i["r.json"]), "--plot", o]),
    "eval --json": (
        ["r.json"],
        lambda i, o: [
            "eval",
            "--replot",
            str(i["r.json"]),
            "--plot",
            str(i["r.json"].parent / "p.png"),
            "--json",
            o,
        ],
    ),
}
ALIASES = ["same", "dotdot", "symlink", "hardlink", "dirlink", "parent", "inside"]


def _alias(kind: str, target: Path, d: Path) -> Path | None:
    """A path that names `target` (or something a command reads there) another way."""
    if kind == "same":
        return target
    if kind == "dotdot":
        return d / "sub" / ".." / target.relative_to(d)
    if kind == "symlink":
        os.symlink(target, d / f"alias{target.suffix}")
        return d / f"alias{target.suffix}"
    if kind == "hardlink":
        if target.is_dir():
            return None
        os.link(target, d / f"hard{target.suffix}")
        return d / f"hard{target.suffix}"
    if kind == "dirlink":
        os.symlink(d, d / "dl")
        return d / "dl" / target.relative_to(d)
    if kind == "parent":
        return target.parent
    return target / "new.mcap" if target.is_dir() else None  # inside an input directory


@FUZZ
@given(command=st.sampled_from(sorted(COMMANDS)), data=st.data(), kind=st.sampled_from(ALIASES))
def test_no_command_writes_an_output_that_resolves_to_an_input(command: str, data: Any, kind: str) -> None:
    """Whatever way the output names an input (itself, `..`, a symlink, a hard link, a linked
    directory, the directory holding it, a file inside an input directory), the command refuses
    with rc 2 before writing and every file stays as it was."""
    import contextlib
    import io

    from light3dpose_ros.cli import main

    reads, argv = COMMANDS[command]
    with tempfile.TemporaryDirectory(dir=TMP) as tmp:
        d = Path(tmp)
        inputs = _inputs(d)
        output = _alias(kind, inputs[data.draw(st.sampled_from(reads))], d)
        if output is None:
            return
        before = _tree(d)
        err = io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
            rc = main(argv(inputs, str(output)))
        assert rc == 2 and "refusing" in err.getvalue(), (rc, err.getvalue())
        assert _tree(d) == before
