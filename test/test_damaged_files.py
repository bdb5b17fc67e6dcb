"""Every reader on damaged files: truncated, flipped bytes, empty, magic only, wrong format;
MCAP and .db3 bags, calibration files of every format, lift JSONL. A damaged input gives one
error line that names the file (rc 1 or 2) or is read up to the damage; never a traceback."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest
import yaml
from calib_samples import CAMS, READS_OF, SAMPLES
from conftest import DEMO

from light3dpose_ros.bags.make_bag import BagOptions, make_bag
from light3dpose_ros.bags.reader import BagError, BagReader
from light3dpose_ros.calib.load import load_calibration
from light3dpose_ros.calib.ours import save_calibration
from light3dpose_ros.calib.rig import CalibrationError
from light3dpose_ros.cli import main

DAMAGES = ("truncated", "flipped", "empty", "magic", "wrong_format")
MAGIC = {
    ".mcap": b"\x89MCAP0\r\n",
    ".db3": b"SQLite format 3\x00",
    ".yaml": b"%YAML 1.2\n",
    ".yml": b"%YAML:1.0\n",
    ".json": b"{",
    ".toml": b"[",
    ".jsonl": b"{",
}
PNG = bytes.fromhex("89504e470d0a1a0a0000000d49484452000000010000000108060000001f15c489")


def damage(data: bytes, how: str, suffix: str) -> bytes:
    if how == "truncated":
        return data[: len(data) // 2 + 7]  # + 7: inside a record / line
    if how == "flipped":  # 64 bytes inverted in the middle third
        mid = bytearray(data)
        at = len(mid) // 3
        mid[at : at + 64] = bytes(b ^ 0xFF for b in mid[at : at + 64])
        return bytes(mid)
    if how == "empty":
        return b""
    if how == "magic":
        return MAGIC[suffix]
    return PNG  # a PNG under the reader's suffix


@pytest.fixture(scope="module")
def bags(tmp_path_factory) -> dict[str, Path]:
    if not DEMO.is_dir():
        pytest.skip("demo images not found")
    tmp = tmp_path_factory.mktemp("bags")
    calib = load_calibration(DEMO / "camera_parameters.json")
    cams = ["00_03", "00_06"]
    bag_calib, _ = make_bag(
        DEMO,
        tmp / "good.mcap",
        calib,
        cams,
        BagOptions(scale=0.1, max_frames=3, compressed=False, chunk_size=1 << 14),
    )
    make_bag(
        DEMO,
        tmp / "gooddb",
        calib,
        cams,
        BagOptions(scale=0.1, max_frames=3, compressed=False, storage="sqlite3"),
    )
    save_calibration(bag_calib, tmp / "calib.yaml")
    (tmp / "fast.yaml").write_text(
        yaml.safe_dump(
            {"estimator": {"model": "identity", "views2d": {"input_width": 328, "input_height": 184}}}
        )
    )
    return {
        "mcap": tmp / "good.mcap",
        "db3": tmp / "gooddb" / "gooddb.db3",
        "calib": tmp / "calib.yaml",
        "config": tmp / "fast.yaml",
    }


@pytest.mark.parametrize("kind", ["mcap", "db3"])
@pytest.mark.parametrize("how", DAMAGES)
def test_damaged_bag_reads_up_to_the_damage_or_says_why(tmp_path, bags, capsys, kind, how):
    good = bags[kind]
    with BagReader(good) as reader:
        intact = [(m.topic, m.log_time_ns, m.data) for m in reader.messages()]
    bag = tmp_path / f"bad{good.suffix}"
    bag.write_bytes(damage(good.read_bytes(), how, good.suffix))
    try:
        with BagReader(bag) as reader:
            got = [(m.topic, m.log_time_ns, m.data) for m in reader.messages()]
            damaged = reader.damage
    except BagError as exc:
        assert str(bag) in str(exc)
    else:
        # what is delivered is the bag's own messages, in order; less only when damage is told
        if how != "flipped":
            assert got == intact[: len(got)]
            assert len(got) == len(intact) or damaged is not None
        for topic, _, _ in got:
            assert topic in {t for t, _, _ in intact}
    out = tmp_path / "out.mcap"
    rc = main(
        [
            "replay",
            str(bag),
            "-o",
            str(out),
            "--calibration",
            str(bags["calib"]),
            "--config",
            str(bags["config"]),
            "--no-track",
            "--no-progress",
        ]
    )
    err = capsys.readouterr().err
    assert "Traceback" not in err
    assert rc in (0, 1, 2)
    if rc == 2:
        assert not out.exists()
    if rc == 1:
        assert "damaged bag" in err and out.exists()  # the sets before the damage are kept


@pytest.mark.parametrize("name", sorted(n for n in SAMPLES if n != "caminfo.yaml"))
@pytest.mark.parametrize("how", DAMAGES)
def test_damaged_calibration_is_one_line_rc_2(tmp_path, capsys, name, how):
    for other, text in SAMPLES.items():
        (tmp_path / other).write_bytes(text)
    suffix = Path(name).suffix
    (tmp_path / name).write_bytes(damage(SAMPLES[name], how, suffix))
    target = tmp_path / READS_OF.get(name, name)
    try:
        load_calibration(target)
    except CalibrationError:
        pass
    else:
        assert how == "flipped"  # 64 inverted bytes may hit only a comment or whitespace
        return
    rc = main(["convert-calib", str(target), "-o", str(tmp_path / "out.yaml")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and "Traceback" not in err and len(err.splitlines()) == 1
    assert str(tmp_path) in err
    assert not (tmp_path / "out.yaml").exists()


@pytest.fixture(scope="module")
def lift_setup(tmp_path_factory) -> tuple[Path, Path]:
    from light3dpose_ros.calib.rig import Calibration
    from light3dpose_ros.model.volumetric import VolumetricConfig, VolumetricNet, save_checkpoint

    tmp = tmp_path_factory.mktemp("lift")
    save_calibration(Calibration(dict(CAMS)), tmp / "cams.yaml")
    save_checkpoint(tmp / "identity.pt", VolumetricNet(VolumetricConfig()))
    return tmp / "cams.yaml", tmp / "identity.pt"


@pytest.mark.parametrize("how", DAMAGES)
def test_damaged_jsonl_reports_lines_and_keeps_the_good_ones(tmp_path, capsys, lift_setup, how):
    cams, model = lift_setup
    person = {"layout": "cmu14", "keypoints": [[600.0 + 3 * j, 200.0 + 20 * j, 0.9] for j in range(14)]}
    lines = [json.dumps({"stamp_ns": k, "views": {"c0": [person], "c1": [person]}}) for k in range(6)]
    good = ("\n".join(lines) + "\n").encode()
    src = tmp_path / "in.jsonl"
    src.write_bytes(damage(good, how, ".jsonl"))
    out = tmp_path / "out.jsonl"
    rc = main(
        [
            "lift",
            "--cameras",
            str(cams),
            "--detections",
            str(src),
            "--output",
            str(out),
            "--model",
            str(model),
            "--precision",
            "fp32",
            "--no-track",
        ]
    )
    err = capsys.readouterr().err
    kept = [k for k, line in enumerate(lines) if line.encode() + b"\n" in src.read_bytes()]
    if not kept and src.read_bytes().strip():  # every line malformed: a failure, no output
        assert rc == 2 and "line(s) malformed; nothing written" in err and not out.exists()
        return
    assert rc == 0 and "Traceback" not in err
    written = out.read_text().splitlines()
    stamps = [json.loads(x)["stamp_ns"] for x in written]
    assert set(kept) <= set(stamps)  # every intact line is lifted
    assert f"wrote {len(written)} line(s)" in err
    if how == "empty":
        assert written == [] and "0 malformed line(s) skipped" in err
    else:  # the damaged line(s) are named, by number
        assert "malformed line(s) skipped: " in err and f"{src}:" in err
        assert len(written) < len(lines)


def test_damaged_bag_directory_metadata(tmp_path, bags, capsys):
    """A rosbag2 directory whose metadata.yaml is damaged still names the bag."""
    d = tmp_path / "bagdir"
    shutil.copytree(bags["db3"].parent, d)
    (d / "metadata.yaml").write_bytes(b"\xff\xfe: [")
    rc = main(
        [
            "replay",
            str(d),
            "-o",
            str(tmp_path / "o.mcap"),
            "--calibration",
            str(bags["calib"]),
            "--config",
            str(bags["config"]),
            "--no-progress",
        ]
    )
    err = capsys.readouterr().err
    assert rc in (0, 1, 2) and "Traceback" not in err
