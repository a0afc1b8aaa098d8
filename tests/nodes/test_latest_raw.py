"""A planner's inputs kept raw and read when used: only the newest, decoded once, bad bytes named."""

from __future__ import annotations

import pytest

rclpy = pytest.importorskip("rclpy")

from geometry_msgs.msg import Point32, PolygonStamped  # noqa: E402
from rclpy.serialization import serialize_message  # noqa: E402

from pliant_nodes.runtime import LatestRaw, PliantNode, read_polygon  # noqa: E402


def polygon(x: float) -> bytes:
    msg = PolygonStamped()
    msg.polygon.points = [Point32(x=x, y=0.0, z=0.0), Point32(x=0.0, y=1.0, z=0.0), Point32(x=-1.0, y=0.0, z=0.0)]
    return serialize_message(msg)


def test_latest_raw_decodes_only_the_newest_once_and_names_bad_bytes(ros_domain: int) -> None:
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=ros_domain)
    try:
        node = PliantNode("latest_raw_test", context=context)
        reads: list[bytes] = []

        def read(raw: bytes) -> PolygonStamped:
            reads.append(raw)
            return read_polygon(raw)

        held = LatestRaw(node, read, "object boundary")
        assert held.take() is None, "nothing came yet"
        for x in (1.0, 2.0, 3.0):
            held.put(polygon(x))
        msg = held.take()
        assert msg is not None and msg.polygon.points[0].x == 3.0, "the newest of three"
        assert len(reads) == 1, "the older two were never decoded"
        assert held.take() is None, "nothing new since: no message, no decoding"
        assert len(reads) == 1
        warnings: list[str] = []
        node.get_logger().warning = lambda text, **kw: warnings.append(text)  # type: ignore[method-assign]
        held.put(b"\x00\x01\x00\x00garbage")
        assert held.take() is None
        assert len(warnings) == 1 and "ignored object boundary: undecodable" in warnings[0]
        held.put(polygon(4.0))
        msg = held.take()
        assert msg is not None and msg.polygon.points[0].x == 4.0, "good bytes after bad ones are read"
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)
