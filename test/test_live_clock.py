"""The live node with one camera's clock 10 years ahead (stamps of 2036): the other
cameras keep producing results, the node names the camera and its offset once, /diagnostics
says WARN, and when the clock comes back the camera is used again. Real rclpy processes (the
fake rig of node_rig.py)."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
from node_rig import STARTUP_TIMEOUT, Rig, node_args, stamp_of

YEARS_S = 10 * 365 * 86400  # 2036: builtin_interfaces/Time.sec is an int32


@pytest.mark.integration
@pytest.mark.slow
def test_one_camera_years_ahead_costs_only_its_own_frames(tmp_path: Path, ros_domain: int) -> None:
    cams = ["00_12", "00_13", "00_03"]
    rig = Rig(
        tmp_path,
        ros_domain,
        cams,
        node_args(cams, "identity", "-p", "min_cameras:=2", "-p", "tracking:=false"),
    )
    try:
        rig.spin_until(lambda: len(rig.poses) >= 1, STARTUP_TIMEOUT, "a first result")
        rig.command(f"clock 00_03 {YEARS_S}")
        jumped = time.time_ns()
        rig.spin_until(
            lambda: sum(stamp_of(m) > jumped + 10**9 for _, m in rig.poses) >= 3,
            120,
            "results while 00_03 is 10 years ahead",
        )
        rig.spin_until(lambda: "camera 00_03: stamps" in rig.log(), 30, "the clock warning")
        rig.spin_until(
            lambda: any(
                s.status[0].level == b"\x01" and "00_03" in s.status[0].message for s in rig.diagnostics
            ),
            30,
            "a WARN naming 00_03",
        )
        rig.command("clock 00_03 0")
        back = time.time_ns()
        rig.spin_until(
            lambda: sum(stamp_of(m) > back + 10**9 for _, m in rig.poses) >= 2,
            120,
            "results after the clock came back",
        )
        n = len(rig.diagnostics)
        rig.spin_until(
            lambda: any(d.status[0].level == b"\x00" for d in rig.diagnostics[n + 2 :]),
            60,
            "diagnostics OK again (00_03's images join sets)",
        )
        # results keep the healthy cameras' stamps, never 2036's
        assert all(stamp_of(m) < jumped + 3600 * 10**9 for _, m in rig.poses)
        log = rig.log()
        assert log.count("camera 00_03: stamps") == 1 and "ahead of the rig's" in log
        assert f"{YEARS_S:,}"[:3] in log.split("camera 00_03: stamps", 1)[1][:20]
        assert "Traceback" not in log
    finally:
        rig.close()
