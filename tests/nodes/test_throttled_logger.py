"""ThrottledLogger: a held-back throttled call never reaches rclpy's logger (whose caller
lookup costs milliseconds), each call site is throttled on its own, and the next message
logged says how many were held back (a stand-in logger and clock, no DDS)."""

from __future__ import annotations

import pytest

from pliant_nodes.runtime import ThrottledLogger


class Inner:
    def __init__(self) -> None:
        self.lines: list[tuple[str, str]] = []

    def warning(self, message: str) -> bool:
        self.lines.append(("warning", message))
        return True

    def error(self, message: str) -> bool:
        self.lines.append(("error", message))
        return True

    def info(self, message: str) -> bool:
        self.lines.append(("info", message))
        return True

    def get_child(self, name: str) -> str:
        return f"child {name}"


def test_a_call_site_is_held_back_within_its_period_and_counted_after() -> None:
    inner, now = Inner(), [0.0]
    log = ThrottledLogger(inner, clock=lambda: now[0])

    def bad_message(i: int) -> bool:
        return log.warning(f"ignored message {i}", throttle_duration_sec=2.0)

    results = []
    for i in range(5):
        results.append(bad_message(i))
        now[0] += 0.5  # 0, 0.5, 1.0, 1.5, 2.0 s
    assert results == [True, False, False, False, True]
    assert inner.lines == [("warning", "ignored message 0"),
                           ("warning", "ignored message 4 (3 more like it held back in 2 s)")]


def test_call_sites_are_throttled_apart_and_plain_calls_pass() -> None:
    inner, now = Inner(), [0.0]
    log = ThrottledLogger(inner, clock=lambda: now[0])
    for _ in range(3):
        log.warning("stale estimate", throttle_duration_sec=1.0)
        log.error("stranger on the command topic", throttle_duration_sec=1.0)
        log.info("plain")
    assert inner.lines == [("warning", "stale estimate"), ("error", "stranger on the command topic"),
                           ("info", "plain"), ("info", "plain"), ("info", "plain")]
    assert log.get_child("x") == "child x", "anything else is rclpy's logger's"


def test_another_logging_filter_is_refused_by_name() -> None:
    log = ThrottledLogger(Inner())
    with pytest.raises(TypeError, match=r"only throttle_duration_sec is taken, got \['once'\]"):
        log.warning("x", once=True)


def test_a_node_logs_through_it() -> None:
    import rclpy

    from pliant_nodes.runtime import PliantNode

    context = rclpy.Context()
    rclpy.init(context=context, domain_id=231)
    try:
        node = PliantNode("throttle_probe", context=context)
        assert isinstance(node.get_logger(), ThrottledLogger)
        logged = [node.get_logger().warning("probe", throttle_duration_sec=60.0) for _ in range(3)]
        assert logged == [True, False, False]
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)
