"""DDS across separate network hosts: Linux network namespaces joined by veth through a bridge.

Each "host" is a network namespace with its own `eth0` (10.<net>.0.<i>/24) whose veth peer sits on
a bridge in a "switch" namespace; nothing touches the root namespace's network. Fast DDS runs with
UDPv4 only (FASTDDS_BUILTIN_TRANSPORTS=UDPv4), so no shared-memory shortcut can carry the data:
the tests check that the bytes really crossed the veth links. Needs root (`ip netns add`); skips
with the reason elsewhere.
"""

from __future__ import annotations

import functools
import itertools
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import textwrap
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from conftest import DEMO as DATA
from conftest import DomainLease, read_image, shipped_model

pytestmark = pytest.mark.integration

REPO = Path(__file__).resolve().parents[1]
CALIB = DATA / "camera_parameters.json"
FRAME = "00004500"
SIZE = (480, 270)  # published image size (the demo is 1920x1080)
_COUNTER = itertools.count()


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(["ip", *args], capture_output=True, text=True, check=check)


def _netns_unavailable() -> str | None:
    """The reason network namespaces cannot be made here, or None."""
    if shutil.which("ip") is None:
        return "the `ip` tool (iproute2) is not installed"
    probe = f"l3dprobe{os.getpid()}"
    res = _ip("netns", "add", probe, check=False)
    if res.returncode != 0:
        return f"`ip netns add` failed (needs root / CAP_SYS_ADMIN): {res.stderr.strip()}"
    try:
        for args in (
            ("link", "add", "probe0", "type", "veth", "peer", "name", "probe1"),
            ("link", "add", "br0", "type", "bridge"),
        ):
            res = _ip("-n", probe, *args, check=False)
            if res.returncode != 0:
                return f"`ip link add ... type {args[4]}` failed: {res.stderr.strip()}"
    finally:
        _ip("netns", "del", probe, check=False)
    return None


class Lan:
    """Hosts (network namespaces) on one bridged /24; `host(i)` is a namespace name."""

    def __init__(self, hosts: int, multicast: bool = True) -> None:
        n = next(_COUNTER)
        self.multicast = multicast
        self.prefix = f"l3d{os.getpid() % 100000}n{n}"
        self.net = 10 + (os.getpid() + n) % 200
        self.switch = f"{self.prefix}sw"
        self.hosts = [f"{self.prefix}h{i}" for i in range(hosts)]
        self.procs: list[subprocess.Popen] = []
        self._domain = DomainLease()
        self.domain_id = self._domain.id
        try:
            self._build()
        except BaseException:
            self.close()
            raise

    def _build(self) -> None:
        _ip("netns", "add", self.switch)
        _ip("-n", self.switch, "link", "add", "br0", "type", "bridge")
        # No IGMP querier on this LAN: snooping could prune the DDS discovery multicast.
        _ip("-n", self.switch, "link", "set", "br0", "type", "bridge", "mcast_snooping", "0")
        _ip("-n", self.switch, "link", "set", "br0", "up")
        for i, host in enumerate(self.hosts):
            _ip("netns", "add", host)
            _ip(
                "link",
                "add",
                "eth0",
                "netns",
                host,
                "type",
                "veth",
                "peer",
                "name",
                f"p{i}",
                "netns",
                self.switch,
            )
            _ip("-n", self.switch, "link", "set", f"p{i}", "master", "br0", "up")
            if not self.multicast:  # a switch that drops multicast: no SPDP discovery packets
                _ip("-n", self.switch, "link", "set", f"p{i}", "type", "bridge_slave", "mcast_flood", "off")
            _ip("-n", host, "link", "set", "lo", "up")
            _ip("-n", host, "addr", "add", self.address(i) + "/24", "dev", "eth0")
            _ip("-n", host, "link", "set", "eth0", "up")

    def address(self, i: int) -> str:
        return f"10.{self.net}.0.{i + 1}"

    def env(self, i: int | None = None, peers: bool = True) -> dict[str, str]:
        """The environment of host i's processes; on a LAN without multicast (and `peers`)
        ROS_STATIC_PEERS lists the other hosts (unicast discovery)."""
        env = dict(os.environ)
        env.pop("ROS_STATIC_PEERS", None)
        if not self.multicast and peers and i is not None:
            env["ROS_STATIC_PEERS"] = ";".join(self.address(j) for j in range(len(self.hosts)) if j != i)
        env.update(
            ROS_DOMAIN_ID=str(self.domain_id),
            ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET",
            FASTDDS_BUILTIN_TRANSPORTS="UDPv4",
            RMW_IMPLEMENTATION="rmw_fastrtps_cpp",
            PYTHONUNBUFFERED="1",
            PYTHONPATH=str(REPO),
            OMP_NUM_THREADS="1",
        )
        env.pop("ROS_LOCALHOST_ONLY", None)
        return env

    def spawn(
        self, i: int, argv: list[str], log: Path, pipe: bool = False, peers: bool = True
    ) -> subprocess.Popen:
        """Start `argv` inside host i; stdout + stderr to `log` (pipe: stdin/stdout are text
        pipes, stderr goes to `log`)."""
        out = open(log, "w")  # noqa: SIM115 (the child holds it; closed in stop())
        env = self.env(i, peers)
        proc: subprocess.Popen  # text pipes or none
        if pipe:
            proc = subprocess.Popen(
                ["ip", "netns", "exec", self.hosts[i], *argv],
                env=env,
                stdin=subprocess.PIPE,
                stdout=subprocess.PIPE,
                stderr=out,
                cwd=REPO,
                text=True,
                bufsize=1,
            )
        else:
            proc = subprocess.Popen(
                ["ip", "netns", "exec", self.hosts[i], *argv],
                env=env,
                stdout=out,
                stderr=subprocess.STDOUT,
                cwd=REPO,
            )
        out.close()
        self.procs.append(proc)
        return proc

    def tx_bytes(self, i: int) -> int:
        """Bytes host i has sent on its veth link."""
        res = _ip("-n", self.hosts[i], "-s", "-j", "link", "show", "eth0")
        return int(json.loads(res.stdout)[0]["stats64"]["tx"]["bytes"])

    def close(self) -> None:
        for proc in self.procs:
            if proc.poll() is None:
                proc.terminate()
        for proc in self.procs:
            try:
                proc.wait(timeout=10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
        for ns in [*self.hosts, self.switch]:
            _ip("netns", "del", ns, check=False)
        self._domain.release()


@pytest.fixture
def lan_factory() -> Iterator:
    reason = _netns_unavailable()
    if reason:
        pytest.skip(f"network namespaces unavailable: {reason}")
    lans: list[Lan] = []

    def make(hosts: int, multicast: bool = True) -> Lan:
        lans.append(Lan(hosts, multicast))
        return lans[-1]

    yield make
    for lan in lans:
        lan.close()
    left = [
        ns for lan in lans for ns in [*lan.hosts, lan.switch] if ns in _ip("netns", "list").stdout.split()
    ]
    assert not left, f"network namespaces left behind: {left}"


_BIG_PUBLISHER = textwrap.dedent("""
    import sys, time, numpy as np, rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Image
    rclpy.init(); node = rclpy.create_node("big_pub")
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    pub = node.create_publisher(Image, "big", qos)
    deadline = time.monotonic() + float(sys.argv[1])
    while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    for i in range(5):
        m = Image(); m.height, m.width, m.encoding, m.step = 920, 164, "mono8", 164
        m.header.frame_id = f"frame{i}"
        m.data = (np.arange(920 * 164, dtype=np.uint32) * (i + 1) % 251).astype(np.uint8).tobytes()
        pub.publish(m); time.sleep(0.2)
    time.sleep(2.0)
    rclpy.shutdown()
""")

_BIG_SUBSCRIBER = textwrap.dedent("""
    import sys, time, numpy as np, rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Image
    rclpy.init(); node = rclpy.create_node("big_sub"); got = {}
    def cb(m):
        i = int(m.header.frame_id[5:])
        want = (np.arange(920 * 164, dtype=np.uint32) * (i + 1) % 251).astype(np.uint8)
        got[i] = bool(np.array_equal(np.frombuffer(bytes(m.data), np.uint8), want))
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    node.create_subscription(Image, "big", cb, qos)
    deadline = time.monotonic() + float(sys.argv[1])
    while len(got) < 5 and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    print("RESULT", sorted(got.items()), flush=True)
    rclpy.shutdown()
""")


def _transfer(lan: Lan, tmp_path: Path, timeout: float, peers: bool = True) -> str:
    """Run the big-message publisher on host 0 and subscriber on host 1; the subscriber's log."""
    sub = lan.spawn(
        1, [sys.executable, "-c", _BIG_SUBSCRIBER, str(timeout)], tmp_path / "sub.log", peers=peers
    )
    pub = lan.spawn(
        0, [sys.executable, "-c", _BIG_PUBLISHER, str(timeout)], tmp_path / "pub.log", peers=peers
    )
    sub.wait(timeout=timeout + 30)
    pub.wait(timeout=timeout + 30)
    return (tmp_path / "sub.log").read_text() + (tmp_path / "pub.log").read_text()


ALL_RECEIVED = "RESULT [(0, True), (1, True), (2, True), (3, True), (4, True)]"


def test_dds_carries_large_messages_between_namespaces_over_veth(lan_factory, tmp_path):
    """The transport proof: 5 Images of 151 kB (the size of 8-bit raw maps) cross the LAN,
    discovered by multicast (Fast DDS's default)."""
    lan = lan_factory(2)
    before = lan.tx_bytes(0)
    out = _transfer(lan, tmp_path, 30.0)
    assert ALL_RECEIVED in out, out
    sent = lan.tx_bytes(0) - before
    assert sent >= 5 * 920 * 164, f"only {sent} bytes left host 0 on its veth link"


def test_without_multicast_static_peers_discover(lan_factory, tmp_path):
    """A switch that drops multicast: nothing is discovered, until ROS_STATIC_PEERS names the
    other hosts (unicast discovery, docs/split.md)."""
    lan = lan_factory(2, multicast=False)
    out = _transfer(lan, tmp_path, 5.0, peers=False)
    assert "RESULT []" in out, f"discovered without multicast or peers?\n{out}"
    assert ALL_RECEIVED in _transfer(lan, tmp_path, 30.0, peers=True)


# ------------------------------------------------------------------------------------------------
# Two view nodes and a fusion node on three hosts vs the single node
# ------------------------------------------------------------------------------------------------
SPLIT_CAMERAS = ("00_12", "00_13")
INPUT = (328, 184)  # 2D network input (default 656x368): small, the CPU is shared
STARTUP_TIMEOUT = 240.0  # seconds: torch import + model builds of 4 nodes on a loaded CPU
FRAME_TIMEOUT = 120.0
FRAMES = 4  # the tracker reports from the 2nd frame (birth_frames 2)
TOLERANCE = 0.02  # metres: 8-bit map codec + sub-pixel refinement on it (~1 cm apart)


class Lines:
    """A process's stdout lines, read by a thread; `wait(pred)` returns the first match."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        assert proc.stdin is not None and proc.stdout is not None, "Lines needs a process with pipes"
        self.proc, self.stdin, self.stdout = proc, proc.stdin, proc.stdout
        self.lines: list[str] = []
        self.cond = threading.Condition()
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        for line in self.stdout:
            with self.cond:
                self.lines.append(line.rstrip("\n"))
                self.cond.notify_all()

    def send(self, text: str) -> None:
        self.stdin.write(text + "\n")
        self.stdin.flush()

    def ask(self, command: str, reply: str, timeout: float) -> str:
        """Send `command`; the first line after it that starts with `reply`."""
        start = len(self.lines)
        self.send(command)
        line = self.wait(lambda l: l.startswith(reply), timeout, start)
        assert line is not None, f"no {reply} answer to {command!r} within {timeout} s"
        return line

    def wait(self, pred, timeout: float, start: int = 0) -> str | None:
        end = time.monotonic() + timeout
        with self.cond:
            while True:
                for line in self.lines[start:]:
                    if pred(line):
                        return line
                left = end - time.monotonic()
                if left <= 0 or self.proc.poll() is not None:
                    return None
                self.cond.wait(min(left, 0.5))


def _people(poses: list) -> np.ndarray:
    """PoseArray with missing="nan" -> (people, 14, 3)."""
    return np.asarray(poses, dtype=np.float64).reshape(-1, 14, 3)


def test_split_over_three_hosts_gives_the_single_nodes_skeletons(lan_factory, tmp_path):
    """Hosts 0 and 1: a camera + its view node; host 2: fusion node, single node, listener.
    Frames go one at a time (the next after both pipelines answered), so both trackers see the
    same history; the skeletons must agree within 1 cm for every frame both answered."""
    from light3dpose_ros.estimator import IDENTITY_MODEL

    if not CALIB.is_file():
        pytest.skip(f"demo data not found at {DATA}")
    lan = lan_factory(3)
    params = tmp_path / "params.yaml"
    params.write_text(
        textwrap.dedent(f"""\
        /**:
          ros__parameters:
            compressed: true
            input_width: {INPUT[0]}
            input_height: {INPUT[1]}
            precision: fp32
            pose_array_missing: "nan"
        """)
    )
    common = [
        "--calibration",
        str(CALIB),
        "--model",
        str(shipped_model() or IDENTITY_MODEL),
        "--params-file",
        str(params),
    ]
    cli = [sys.executable, "-m", "light3dpose_ros.cli"]
    logs = {}

    def node(host: int, kind: str, cameras: str, name: str) -> None:
        logs[name] = tmp_path / f"{name}.log"
        lan.spawn(
            host,
            [*cli, kind, *common, "--cameras", cameras, "--ros-args", "-r", f"__node:={name}"],
            logs[name],
        )

    for host, cam in enumerate(SPLIT_CAMERAS):
        node(host, "view_node", cam, f"view_{cam}")
    node(2, "fusion_node", ",".join(SPLIT_CAMERAS), "light3dpose")
    node(2, "node", ",".join(SPLIT_CAMERAS), "single")
    cams = [
        Lines(
            lan.spawn(
                h,
                [sys.executable, __file__, "cameras", json.dumps({"host": h, "cameras": [c]})],
                tmp_path / f"cameras{h}.log",
                pipe=True,
            )
        )
        for h, c in enumerate(SPLIT_CAMERAS)
    ]
    listener = Lines(
        lan.spawn(
            2,
            [sys.executable, __file__, "listener", json.dumps({"prefixes": ["/single", "/light3dpose"]})],
            tmp_path / "listener.log",
            pipe=True,
        )
    )

    def dump() -> str:
        return "\n".join(f"--- {n}\n{p.read_text()[-3000:]}" for n, p in logs.items())

    ready = {f"view_{c}": "publishing maps on" for c in SPLIT_CAMERAS}
    ready.update({"light3dpose": "publishing /light3dpose/markers", "single": "publishing /single/markers"})
    end = time.monotonic() + STARTUP_TIMEOUT
    while not all(text in logs[n].read_text() for n, text in ready.items()):
        dead = [n for n, p in zip(logs, lan.procs) if p.poll() is not None]
        assert not dead and time.monotonic() < end, f"nodes not ready ({dead} exited)\n{dump()}"
        time.sleep(0.5)
    assert all(c.wait(lambda l: l == "READY", 60) for c in [*cams, listener]), dump()

    # Discovery over the LAN: each camera seen by its view node and the single node; the maps
    # publishers of both view nodes seen from the fusion host.
    maps_topics = [f"/cam_{c}/maps" for c in SPLIT_CAMERAS] + [f"/cam_{c}/maps_info" for c in SPLIT_CAMERAS]
    end = time.monotonic() + 60
    while True:
        counts = [int(c.ask("subscribers", "SUBSCRIBERS", 10).split()[1]) for c in cams]
        publishers = listener.ask("publishers " + " ".join(maps_topics), "PUBLISHERS", 10)
        counts.append(2 * int(publishers.split()[1]))
        if min(counts) >= 2:
            break
        assert time.monotonic() < end, f"DDS discovery incomplete: {counts}\n{dump()}"
        time.sleep(1.0)
    time.sleep(1.0)

    before = [lan.tx_bytes(h) for h in range(2)]
    base = 1_700_000_000_000_000_000
    answered: dict[int, dict[str, dict]] = {}
    for i in range(FRAMES):
        stamp = base + i * 500_000_000
        start = len(listener.lines)
        for c in cams:
            c.send(f"frame {stamp}")
        got: dict[str, dict] = {}
        for topic in ("/single/poses", "/light3dpose/poses", "/single/markers", "/light3dpose/markers"):
            line = listener.wait(
                lambda l, t=topic, st=stamp: (
                    l.startswith("{")
                    and json.loads(l)["topic"] == t
                    and (
                        json.loads(l)["stamp"] in (st, None)
                        if t.endswith("markers")
                        else json.loads(l)["stamp"] == st
                    )
                ),
                FRAME_TIMEOUT,
                start,
            )
            assert line is not None, f"frame {i}: no {topic} for stamp {stamp}\n{dump()}"
            got[topic] = json.loads(line)
        answered[stamp] = got
    sent = [lan.tx_bytes(h) - b for h, b in enumerate(before)]

    compared, worst, people = 0, 0.0, []
    for stamp, got in answered.items():
        single = _people(got["/single/poses"]["poses"])
        split = _people(got["/light3dpose/poses"]["poses"])
        assert got["/light3dpose/poses"]["frame"] == "world"
        assert got["/single/markers"]["ns"] == got["/light3dpose/markers"]["ns"], (stamp, got)
        assert single.shape == split.shape, f"stamp {stamp}: {len(single)} vs {len(split)} people"
        if not len(single):
            continue
        from scipy.optimize import linear_sum_assignment

        cost = np.array([[np.nanmean(np.linalg.norm(a - b, axis=1)) for b in split] for a in single])
        rows, cols = linear_sum_assignment(np.nan_to_num(cost, nan=1e3))
        for r, c in zip(rows, cols):
            a, b = single[r], split[c]
            np.testing.assert_array_equal(np.isnan(a), np.isnan(b))
            err = np.linalg.norm(a - b, axis=1)
            assert np.nanmax(err) < TOLERANCE, f"stamp {stamp}: person {r} off by {np.nanmax(err):.4f} m"
            worst = max(worst, float(np.nanmax(err)))
        compared += 1
        people.append(len(single))
    print(
        f"split vs single: {compared} frames compared, people {people}, max joint distance "
        f"{1e3 * worst:.3f} mm; bytes sent by the view hosts {sent}"
    )
    assert compared >= 2, f"only {compared} frames with people to compare: {answered}"
    # The view hosts sent each frame's JPEG (~25 kB) and maps over their veth links.
    assert min(sent) > FRAMES * 30_000, f"bytes sent by the view hosts: {sent}"
    for name in logs:
        assert "Traceback" not in logs[name].read_text(), dump()


# ------------------------------------------------------------------------------------------------
# The nodes' own checks (one host, no namespaces needed)
# ------------------------------------------------------------------------------------------------
def test_view_node_needs_exactly_one_camera(ros_domain):
    env = dict(os.environ, ROS_DOMAIN_ID=str(ros_domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "light3dpose_ros.cli",
            "view_node",
            "--calibration",
            str(CALIB),
            "--cameras",
            "00_12,00_13",
        ],
        capture_output=True,
        text=True,
        cwd=REPO,
        env=env,
        timeout=120,
    )
    assert res.returncode == 2, res.stdout + res.stderr
    assert "parameter 'cameras' must name exactly one camera" in res.stdout


def _maps_pair(camera, h: int, stamp: int):
    """A valid (CompressedImage, CameraInfo) pair of all-zero maps for `camera`."""
    from light3dpose_ros.mapcodec import MapCodec
    from light3dpose_ros.ros.mapmsg import view_maps_to_msgs
    from light3dpose_ros.types import ViewMaps

    w = 2 * h
    A = np.array([[camera.width / w, 0, 0], [0, camera.height / h, 0]])
    maps = ViewMaps(camera, np.zeros((14, h, w), np.float32), np.zeros((13, 2, h, w), np.float32), A)
    msg, info, _ = view_maps_to_msgs(maps, MapCodec(), stamp, camera.name)
    return msg, info


def test_fusion_node_rejects_bad_maps_and_goes_on(tmp_path, ros_domain):
    """Bad maps and maps_info are counted by kind and warned about once, naming the topic;
    a set of mixed map sizes is rejected; the next good set is published."""
    if not CALIB.is_file():
        pytest.skip(f"demo data not found at {DATA}")
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PoseArray
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
    from sensor_msgs.msg import CameraInfo, CompressedImage

    from light3dpose_ros.calib.load import load_calibration

    domain = ros_domain
    env = dict(
        os.environ,
        ROS_DOMAIN_ID=str(domain),
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
        PYTHONUNBUFFERED="1",
        PYTHONPATH=str(REPO),
    )
    log = tmp_path / "fusion.log"
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "light3dpose_ros.cli",
            "fusion_node",
            "--calibration",
            str(CALIB),
            "--cameras",
            ",".join(SPLIT_CAMERAS),
            "--model",
            "identity",
            "--ros-args",
            "-p",
            "warn_interval:=300.0",
            "-p",
            "tracking:=false",
            "-p",
            "stats_period:=0.5",
        ],
        cwd=REPO,
        env=env,
        stdout=log.open("w"),
        stderr=subprocess.STDOUT,
    )
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=domain)
    node = rclpy.create_node("fusion_test", context=ctx)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    try:
        cams = load_calibration(CALIB).cameras
        pubs = {
            c: (
                node.create_publisher(CompressedImage, f"/cam_{c}/maps", qos_profile_sensor_data),
                node.create_publisher(CameraInfo, f"/cam_{c}/maps_info", qos_profile_sensor_data),
            )
            for c in SPLIT_CAMERAS
        }
        poses: list = []
        diags: list = []
        reliable = QoSProfile(depth=20, reliability=ReliabilityPolicy.RELIABLE)
        node.create_subscription(PoseArray, "/light3dpose/poses", poses.append, reliable)
        node.create_subscription(DiagnosticArray, "/diagnostics", diags.append, 10)

        def spin_until(cond, timeout: float, what: str) -> None:
            end = time.monotonic() + timeout
            while time.monotonic() < end:
                executor.spin_once(timeout_sec=0.05)
                if cond():
                    return
                assert proc.poll() is None, log.read_text()
            pytest.fail(f"timed out waiting for {what}\n{log.read_text()[-3000:]}")

        def send(c: str, msg, info) -> None:
            if info is not None:
                pubs[c][1].publish(info)
            if msg is not None:
                pubs[c][0].publish(msg)
            time.sleep(0.05)

        spin_until(
            lambda: all(p.get_subscription_count() >= 1 for pair in pubs.values() for p in pair),
            STARTUP_TIMEOUT,
            "the fusion node's subscriptions",
        )
        time.sleep(1.0)
        a, b = (cams[c] for c in SPLIT_CAMERAS)
        base = 1_700_000_000_000_000_000
        msg, info = _maps_pair(a, 12, base)
        msg.data = b"\x89PNG not really"
        send("00_12", msg, info)  # undecodable PNG
        msg, info = _maps_pair(a, 12, base + 1)
        info.r = [*list(info.r[:8]), 7.0]
        send("00_12", msg, info)  # unknown codec version
        msg, info = _maps_pair(a, 12, base + 2)
        info.r = [*list(info.r[:6]), 10.0, *list(info.r[7:])]
        send("00_12", msg, info)  # PNG size != maps_info size
        send("00_12", *_maps_pair(a, 12, base + 10))  # mixed map sizes in a set
        send("00_13", *_maps_pair(b, 6, base + 10))
        good = base + 20
        send("00_12", *_maps_pair(a, 12, good))
        send("00_13", *_maps_pair(b, 12, good))
        spin_until(
            lambda: any(
                p.header.stamp.nanosec == good % 1_000_000_000 and p.header.stamp.sec == good // 1_000_000_000
                for p in poses
            ),
            120,
            "the good set's PoseArray",
        )

        def counters() -> dict[str, str]:
            return {kv.key: kv.value for kv in diags[-1].status[0].values} if diags else {}

        spin_until(
            lambda: (
                int(counters().get("rejected_maps", 0)) >= 3
                and int(counters().get("rejected_maps_set", 0)) >= 1
                and int(counters().get("sets_processed", 0)) >= 1
            ),
            30,
            "the counters",
        )
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            assert proc.wait(timeout=30) == 0, log.read_text()[-3000:]
        finally:
            if proc.poll() is None:
                proc.kill()
            executor.shutdown()
            node.destroy_node()
            ctx.try_shutdown()
    text = log.read_text()
    assert len(re.findall(r"/cam_00_12/maps: dropped a message: ", text)) == 1, text  # throttled
    assert "fusion: dropped a message: fuse: all views need maps of one size" in text, text
    assert "Traceback" not in text, text


# ------------------------------------------------------------------------------------------------
# Processes of the split-vs-single test (this file run as a script inside a namespace)
# ------------------------------------------------------------------------------------------------


def cameras_main(options: dict) -> None:
    """Publish the demo frame of `cameras` as JPEG + CameraInfo once per 'frame STAMP' on stdin."""
    import cv2
    import rclpy
    from builtin_interfaces.msg import Time
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import CameraInfo, CompressedImage

    from light3dpose_ros.calib.load import load_calibration
    from light3dpose_ros.msgs.names import camera_topics
    from light3dpose_ros.msgs.sensor import bgr_to_compressed, camera_to_info
    from light3dpose_ros.msgs.stamps import ns_to_stamp
    from light3dpose_ros.ros.messages import rclpy_factory

    rclpy.init()
    node = rclpy.create_node(f"cameras_{options['host']}")
    calib = load_calibration(CALIB)
    w, h = SIZE
    out = {}
    for name in options["cameras"]:
        image = cv2.resize(
            read_image(DATA / name / f"{name}_{FRAME}.jpg"), (w, h), interpolation=cv2.INTER_AREA
        )
        image_topic, info_topic = camera_topics(name, compressed=True)
        make = rclpy_factory()
        out[name] = (
            bgr_to_compressed(make, image, 0, name, "jpeg", 90),
            camera_to_info(make, calib.cameras[name].scaled(w, h), 0, name),
            node.create_publisher(CompressedImage, image_topic, qos_profile_sensor_data),
            node.create_publisher(CameraInfo, info_topic, qos_profile_sensor_data),
        )
    print("READY", flush=True)
    for line in sys.stdin:
        cmd = line.split()
        if cmd[:1] == ["subscribers"]:  # how many subscribe to each image topic
            rclpy.spin_once(node, timeout_sec=0.05)
            print("SUBSCRIBERS", min(o[2].get_subscription_count() for o in out.values()), flush=True)
        elif cmd[:1] == ["frame"]:
            for image, info, image_pub, info_pub in out.values():
                image.header.stamp = info.header.stamp = ns_to_stamp(int(cmd[1]), Time)
                info_pub.publish(info)
                image_pub.publish(image)
            print("SENT", cmd[1], flush=True)
    node.destroy_node()
    rclpy.try_shutdown()


def listener_main(options: dict) -> None:
    """Print every PoseArray / MarkerArray under `prefixes` as one JSON line."""
    import json as json_

    import rclpy
    from geometry_msgs.msg import PoseArray
    from rclpy.executors import ExternalShutdownException
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from visualization_msgs.msg import MarkerArray

    rclpy.init()
    node = rclpy.create_node("split_listener")
    qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)

    def stamp(h) -> int:
        return h.stamp.sec * 1_000_000_000 + h.stamp.nanosec

    def on_poses(topic: str, msg: PoseArray) -> None:
        print(
            json_.dumps(
                {
                    "topic": topic,
                    "stamp": stamp(msg.header),
                    "frame": msg.header.frame_id,
                    "poses": [[p.position.x, p.position.y, p.position.z] for p in msg.poses],
                }
            ),
            flush=True,
        )

    def on_markers(topic: str, msg: MarkerArray) -> None:
        spheres = [m for m in msg.markers if m.type == 7]
        print(
            json_.dumps(
                {
                    "topic": topic,
                    "stamp": stamp(spheres[0].header) if spheres else None,
                    "ns": sorted(m.ns for m in spheres),
                }
            ),
            flush=True,
        )

    for prefix in options["prefixes"]:
        node.create_subscription(
            PoseArray, f"{prefix}/poses", functools.partial(on_poses, f"{prefix}/poses"), qos
        )
        node.create_subscription(
            MarkerArray, f"{prefix}/markers", functools.partial(on_markers, f"{prefix}/markers"), qos
        )

    def commands() -> None:  # "publishers TOPIC..." -> "PUBLISHERS <fewest of them>"
        for line in sys.stdin:
            cmd = line.split()
            if cmd[:1] == ["publishers"]:
                print("PUBLISHERS", min(node.count_publishers(t) for t in cmd[1:]), flush=True)

    import threading

    threading.Thread(target=commands, daemon=True).start()
    print("READY", flush=True)
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    {"cameras": cameras_main, "listener": listener_main}[sys.argv[1]](json.loads(sys.argv[2]))
