"""The node's image subscriptions follow the type a topic is published with (real rclpy, one
process, a domain of this test's own): a CompressedImage publisher on a topic the node took for
Image is found, warned about naming both types, and its images then arrive."""

from __future__ import annotations

import time

import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import CompressedImage, Image

from light3dpose_ros.msgs.sensor import bgr_to_compressed
from light3dpose_ros.ros.common import ImageSubscriptions, image_type_name
from light3dpose_ros.ros.messages import rclpy_factory


def test_the_compressed_suffix_picks_compressed_image() -> None:
    assert image_type_name("/cam_00_03/image_raw/compressed", False).endswith("CompressedImage")
    assert image_type_name("/cam/image_raw", True).endswith("CompressedImage")
    assert image_type_name("/cam/image_raw", False).endswith("/Image")


@pytest.mark.integration
def test_a_topic_published_as_the_other_type_is_followed(ros_domain: int) -> None:
    ctx, pub_ctx = rclpy.Context(), rclpy.Context()  # two participants, as two processes
    rclpy.init(context=ctx, domain_id=ros_domain)
    rclpy.init(context=pub_ctx, domain_id=ros_domain)
    try:
        node = rclpy.create_node("image_types_node", context=ctx)
        pub_node = rclpy.create_node("image_types_pub", context=pub_ctx)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        got: list[tuple[int, int]] = []
        subs = ImageSubscriptions(node, period=0.2)
        first = subs.add("c0", "/c0/image_raw", False, lambda decode, msg: got.append(decode(msg).shape[:2]))
        assert first == "sensor_msgs/msg/Image"
        pub = pub_node.create_publisher(CompressedImage, "/c0/image_raw", 10)
        img = np.full((24, 32, 3), 120, np.uint8)
        end = time.time() + 20
        while time.time() < end and not got:
            pub.publish(bgr_to_compressed(rclpy_factory(), img, 0, "c0"))
            ex.spin_once(timeout_sec=0.05)
        assert got and got[0] == (24, 32)
        assert subs._subs["/c0/image_raw"][1] == "sensor_msgs/msg/CompressedImage"
        assert ("/c0/image_raw", "sensor_msgs/msg/CompressedImage") in subs._warned
        # and back: an Image publisher alone on a topic taken for CompressedImage
        back: list[tuple[int, int]] = []
        subs.add(
            "c1", "/c1/image_raw/compressed", False, lambda decode, msg: back.append(decode(msg).shape[:2])
        )
        raw = pub_node.create_publisher(Image, "/c1/image_raw/compressed", 10)
        msg = Image(height=24, width=32, encoding="bgr8", step=96, data=img.tobytes())
        end = time.time() + 20
        while time.time() < end and not back:
            raw.publish(msg)
            ex.spin_once(timeout_sec=0.05)
        assert back == back[:1] * len(back) and back and back[0] == (24, 32)
        node.destroy_node()
        pub_node.destroy_node()
    finally:
        rclpy.try_shutdown(context=ctx)
        rclpy.try_shutdown(context=pub_ctx)
