"""DDS across separate network hosts: Linux network namespaces joined by veth through a bridge.

Each "host" is a network namespace with its own `eth0` (10.<net>.0.<i>/24) whose veth peer sits on
a bridge in a "switch" namespace; nothing touches the root namespace's network. Fast DDS runs with
UDPv4 only (FASTDDS_BUILTIN_TRANSPORTS=UDPv4), so no shared-memory shortcut can carry the data:
the tests check that the bytes really crossed the veth links. Needs root (`ip netns add`); skips
with the reason elsewhere.
"""
from __future__ import annotations

import itertools
import json
import os
import shutil
import subprocess
import sys
import textwrap
import time
from pathlib import Path
from typing import Iterator

import pytest

REPO = Path(__file__).resolve().parents[1]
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
    _ip("netns", "del", probe, check=False)
    return None


class Lan:
    """Hosts (network namespaces) on one bridged /24; `host(i)` is a namespace name."""

    def __init__(self, hosts: int) -> None:
        n = next(_COUNTER)
        self.prefix = f"l3d{os.getpid() % 100000}n{n}"
        self.net = 10 + (os.getpid() + n) % 200
        self.switch = f"{self.prefix}sw"
        self.hosts = [f"{self.prefix}h{i}" for i in range(hosts)]
        self.procs: list[subprocess.Popen] = []
        self.domain_id = 1 + (os.getpid() * 7 + n * 13) % 200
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
            _ip("link", "add", "eth0", "netns", host, "type", "veth",
                "peer", "name", f"p{i}", "netns", self.switch)
            _ip("-n", self.switch, "link", "set", f"p{i}", "master", "br0", "up")
            _ip("-n", host, "link", "set", "lo", "up")
            _ip("-n", host, "addr", "add", self.address(i) + "/24", "dev", "eth0")
            _ip("-n", host, "link", "set", "eth0", "up")

    def address(self, i: int) -> str:
        return f"10.{self.net}.0.{i + 1}"

    def env(self) -> dict[str, str]:
        env = dict(os.environ)
        env.update(ROS_DOMAIN_ID=str(self.domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET",
                   FASTDDS_BUILTIN_TRANSPORTS="UDPv4", RMW_IMPLEMENTATION="rmw_fastrtps_cpp",
                   PYTHONUNBUFFERED="1", PYTHONPATH=str(REPO), OMP_NUM_THREADS="1")
        env.pop("ROS_LOCALHOST_ONLY", None)
        return env

    def spawn(self, i: int, argv: list[str], log: Path) -> subprocess.Popen:
        """Start `argv` inside host i, stdout + stderr to `log`."""
        out = open(log, "w")
        proc = subprocess.Popen(["ip", "netns", "exec", self.hosts[i], *argv], env=self.env(),
                                stdout=out, stderr=subprocess.STDOUT, cwd=REPO)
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


@pytest.fixture
def lan_factory() -> Iterator:
    reason = _netns_unavailable()
    if reason:
        pytest.skip(f"network namespaces unavailable: {reason}")
    lans: list[Lan] = []

    def make(hosts: int) -> Lan:
        lans.append(Lan(hosts))
        return lans[-1]

    yield make
    for lan in lans:
        lan.close()
    left = [ns for lan in lans for ns in [*lan.hosts, lan.switch]
            if ns in _ip("netns", "list").stdout.split()]
    assert not left, f"network namespaces left behind: {left}"


_BIG_PUBLISHER = textwrap.dedent("""
    import sys, time, numpy as np, rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from sensor_msgs.msg import Image
    rclpy.init(); node = rclpy.create_node("big_pub")
    pub = node.create_publisher(Image, "big", QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    deadline = time.monotonic() + 20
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
    node.create_subscription(Image, "big", cb, QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE))
    deadline = time.monotonic() + 30
    while len(got) < 5 and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
    print("RESULT", sorted(got.items()), flush=True)
    rclpy.shutdown()
""")


def test_dds_carries_large_messages_between_namespaces_over_veth(lan_factory, tmp_path):
    """The transport proof: 5 Images of 151 kB (the size of 8-bit raw maps) cross the LAN."""
    lan = lan_factory(2)
    before = lan.tx_bytes(0)
    sub = lan.spawn(1, [sys.executable, "-c", _BIG_SUBSCRIBER], tmp_path / "sub.log")
    pub = lan.spawn(0, [sys.executable, "-c", _BIG_PUBLISHER], tmp_path / "pub.log")
    sub.wait(timeout=60)
    pub.wait(timeout=30)
    out = (tmp_path / "sub.log").read_text()
    assert "RESULT [(0, True), (1, True), (2, True), (3, True), (4, True)]" in out, \
        out + (tmp_path / "pub.log").read_text()
    sent = lan.tx_bytes(0) - before
    assert sent >= 5 * 920 * 164, f"only {sent} bytes left host 0 on its veth link"
