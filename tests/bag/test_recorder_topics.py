"""Which graph topics the recorder takes: hidden ones (a name part starting with ``_``) only
when named, as ``ros2 bag record`` does — the contract's ``graph_reannounce`` never carries
data, and a bag of every run would otherwise hold an empty connection for it."""

from __future__ import annotations

from pathlib import Path

import pytest

rclpy = pytest.importorskip("rclpy")

from rclpy.parameter import Parameter  # noqa: E402

from pliant_bag.recorder import Recorder  # noqa: E402


def _wanted(tmp_path: Path, domain: int, names: list[str], **params: object) -> list[bool]:
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=domain)
    try:
        overrides = [Parameter("output", value=str(tmp_path / "bag"))]
        overrides += [Parameter(k, value=v) for k, v in params.items()]
        rec = Recorder(context=context, parameter_overrides=overrides)
        try:
            return [rec.wanted(n) for n in names]
        finally:
            rec.destroy_node()  # closes its (empty) bag
    finally:
        rclpy.try_shutdown(context=context)


def test_hidden_topics_are_recorded_only_when_named(tmp_path: Path, ros_domain: int) -> None:
    names = ["/_pliant/reannounce", "/finger_3/_pliant/reannounce", "/fingers/state", "/lab/extra"]
    assert _wanted(tmp_path / "a", ros_domain, names) == [False, False, True, False], "contract topics"
    assert _wanted(tmp_path / "b", ros_domain, names, all_topics=True) == [False, False, True, True]
    assert _wanted(tmp_path / "c", ros_domain, names, topics="/_pliant/reannounce") == [True, False, False, False]
