"""`light3dpose live --source CAM=FILE --loop --foxglove 127.0.0.1:0` in its own process for a
few seconds: a WebSocket client of the Foxglove protocol (the real foxglove-sdk server, on
127.0.0.1 only) sees the channels advertised, subscribes to the skeletons and the scene and
decodes messages with people in them; a camera that never delivers is warned about once while
the others go on; SIGTERM closes every output complete (rc 0)."""

from __future__ import annotations

import base64
import json
import os
import queue
import re
import signal
import struct
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from conftest import REPO, mcap_topic_counts, shipped_model
from video_files import demo_frames, write_video

CAMS = ("00_03", "00_06", "00_12")
DEAD = "00_13"  # a stream nobody serves: never delivers
TIMEOUT = 120.0


def _decoder(channel: dict):
    """A protobuf class for an advertised channel (schema: a base64 FileDescriptorSet)."""
    # protobuf has no inline types (its stubs are the separate types-protobuf package)
    from google.protobuf import descriptor_pb2, descriptor_pool, message_factory  # type: ignore[import-untyped]

    fds = descriptor_pb2.FileDescriptorSet.FromString(base64.b64decode(channel["schema"]))
    pool = descriptor_pool.DescriptorPool()
    for f in fds.file:
        pool.Add(f)
    return message_factory.GetMessageClass(pool.FindMessageTypeByName(channel["schemaName"]))


def _lines(stream, out: queue.Queue) -> None:
    for line in iter(stream.readline, ""):
        out.put(line)
    out.put(None)


@pytest.mark.integration
@pytest.mark.skipif(not shipped_model(), reason="no shipped volumetric model: nobody to see")
def test_live_files_to_foxglove_websocket(tmp_path, demo_dir):
    from websockets.sync.client import connect
    from websockets.typing import Subprotocol

    for cam in CAMS:
        write_video(tmp_path / f"{cam}.mp4", demo_frames(demo_dir, cam))
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    cmd = [
        sys.executable,
        "-m",
        "light3dpose_ros.cli",
        "live",
        "--calibration",
        str(demo_dir / "camera_parameters.json"),
        *[a for cam in CAMS for a in ("--source", f"{cam}={tmp_path / f'{cam}.mp4'}")],
        "--source",
        f"{DEAD}=rtsp://127.0.0.1:9/nobody",
        "--loop",
        "--foxglove",
        "127.0.0.1:0",
        "--jsonl",
        str(tmp_path / "live.jsonl"),
        "-o",
        str(tmp_path / "live.mcap"),
        "--no-progress",
    ]
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=tmp_path
    )
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=_lines, args=(proc.stderr, lines), daemon=True).start()
    err: list[str] = []
    try:
        deadline = time.monotonic() + TIMEOUT
        url = None
        while url is None:
            line = lines.get(timeout=max(0.1, deadline - time.monotonic()))
            assert line is not None, "live ended early:\n" + "".join(err)
            err.append(line)
            m = re.search(r"Foxglove live view on (ws://127\.0\.0\.1:\d+)", line)
            url = m.group(1) if m else None
        with connect(
            url,
            subprotocols=[Subprotocol("foxglove.sdk.v1"), Subprotocol("foxglove.websocket.v1")],
            max_size=None,
            open_timeout=20,
        ) as ws:
            assert ws.subprotocol == "foxglove.sdk.v1"
            channels: dict[str, dict] = {}
            while not {"/light3dpose/skeletons", "/light3dpose/scene"} <= set(channels):
                msg = ws.recv(timeout=20)
                if isinstance(msg, str) and json.loads(msg)["op"] == "advertise":
                    channels.update({c["topic"]: c for c in json.loads(msg)["channels"]})
            assert {"/tf", "/00_03/image/compressed", "/00_03/calibration"} <= set(channels)
            assert channels["/light3dpose/skeletons"]["encoding"] == "json"
            scene_type = _decoder(channels["/light3dpose/scene"])
            ws.send(
                json.dumps(
                    {
                        "op": "subscribe",
                        "subscriptions": [
                            {"id": 1, "channelId": channels["/light3dpose/skeletons"]["id"]},
                            {"id": 2, "channelId": channels["/light3dpose/scene"]["id"]},
                        ],
                    }
                )
            )
            people, scene = None, None
            while people is None or scene is None:
                msg = ws.recv(timeout=max(1.0, deadline - time.monotonic()))
                if isinstance(msg, str) or msg[0] != 1:  # 1: message data
                    continue
                sub, _stamp = struct.unpack_from("<IQ", msg, 1)
                payload = msg[13:]
                if sub == 1 and json.loads(payload)["people"]:
                    people = json.loads(payload)
                elif sub == 2 and scene_type.FromString(payload).entities:
                    scene = scene_type.FromString(payload)
        assert all(len(p["joints"]) == 14 for p in people["people"])
        assert people["num_cameras"] == len(CAMS)
        entity = scene.entities[0]
        assert entity.frame_id == "world" and entity.id.startswith("person_")
        assert entity.spheres and entity.lines and entity.texts
        # the dead camera: warned about once, while the sets of the others went on
        while not any(f"camera {DEAD}: no frame" in line for line in err):
            line = lines.get(timeout=max(0.1, deadline - time.monotonic()))
            assert line is not None, "live ended early:\n" + "".join(err)
            err.append(line)
        proc.send_signal(signal.SIGTERM)
        rc = proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    while (line := lines.get(timeout=10)) is not None:
        err.append(line)
    text = "".join(err)
    assert rc == 0, text
    assert "Traceback" not in text
    assert sum(f"camera {DEAD}: no frame" in line for line in err) == 1
    out = proc.stdout.read() if proc.stdout else ""
    assert "live: interrupted" in out
    records = [json.loads(line) for line in (tmp_path / "live.jsonl").read_text().splitlines()]
    assert records and any(r["people"] for r in records)
    assert [r["stamp_ns"] for r in records] == sorted(r["stamp_ns"] for r in records)
    assert mcap_topic_counts(tmp_path / "live.mcap")["/light3dpose/skeletons"] == len(records)
    assert not list(Path(tmp_path).glob(".*partial"))


@pytest.mark.parametrize(
    "sources, message",
    [
        (["00_03={a}"], "give at least 2 cameras"),
        (["00_03={a}", "cam9={a}"], "camera(s) ['cam9'] not in the calibration"),
        (["00_03={a}", "00_06={b}"], "camera 00_06: {b}: cannot open as a video"),
        (["00_03={a}", "00_06=ftp://host/x"], "--source 00_06=ftp://host/x: unknown scheme ftp://"),
        (
            ["00_03={a}", "00_06=nothing.mp4"],
            "not a device (/dev/videoN or N), a stream URL or an existing video file",
        ),
    ],
)
def test_bad_sources_are_one_line_and_rc_2(tmp_path, demo_dir, capsys, monkeypatch, sources, message):
    from light3dpose_ros.cli import main

    monkeypatch.chdir(tmp_path)
    write_video(tmp_path / "a.mp4", demo_frames(demo_dir, "00_03", 1))
    (tmp_path / "b.mp4").write_text("not a video")
    files = {"a": tmp_path / "a.mp4", "b": tmp_path / "b.mp4"}  # a video, and a text file
    args = [a for s in sources for a in ("--source", s.format(**files))]
    rc = main(
        ["live", "--calibration", str(demo_dir / "camera_parameters.json"), *args, "--jsonl", "o.jsonl"]
    )
    err = capsys.readouterr().err
    assert rc == 2, err
    assert message.format(**files) in err and "Traceback" not in err
    assert not (tmp_path / "o.jsonl").exists()


def test_video_and_live_import_no_ros():
    """The commands and everything they write with import neither rclpy nor a message
    package (a pip user has no ROS graph)."""
    code = (
        "import sys\n"
        "import light3dpose_ros.standalone.video, light3dpose_ros.standalone.live\n"
        "from light3dpose_ros.standalone.outputs import Outputs\n"
        "from light3dpose_ros.standalone.foxglove_view import FoxgloveView\n"
        "import light3dpose_ros.bags.outputs, light3dpose_ros.bags.make_bag\n"
        "roots = {'rclpy', 'rosidl_runtime_py', 'sensor_msgs', 'light3dpose_msgs'}\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in roots))\n"
    )
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120, check=True
    )
    assert out.stdout.strip() == "[]"
