"""The one on-set callback of live parameters: checked, applied, and always answered."""

from __future__ import annotations

from typing import Any

from rclpy.parameter import Parameter

from pliant_core.errors import ConfigError
from pliant_core.params import Param
from pliant_nodes.params import set_live


class _Log:
    def __init__(self) -> None:
        self.lines: list[str] = []

    def info(self, text: str) -> None:
        self.lines.append(text)

    error = info


class _Node:
    def __init__(self) -> None:
        self.log = _Log()

    def get_logger(self) -> _Log:
        return self.log


KP = Param(150.0, "gain, N/m", 0.0, 1e4)


def test_a_failing_apply_refuses_the_set_with_its_reason() -> None:
    # An apply that wrote into read-only values raised TypeError: the set was never answered
    # ("no answer from the parameter service") instead of being refused.
    def broken(value: Any) -> None:
        raise TypeError("'Values' object does not support item assignment")

    node = _Node()
    res = set_live(node, {"kp": (KP, broken)}, [Parameter("kp", value=300.0)])
    assert not res.successful and "kp: not applied" in res.reason and "item assignment" in res.reason
    assert any("applying parameter kp = 300.0 failed" in ln for ln in node.log.lines)


def test_a_value_is_checked_then_applied_and_a_refusal_keeps_the_old_one() -> None:
    applied: list[float] = []

    def apply(value: Any) -> None:
        if value > 1000.0:
            raise ConfigError("above the stage's limit")
        applied.append(value)

    node = _Node()
    ok = set_live(node, {"kp": (KP, apply)}, [Parameter("kp", value=300)])
    assert ok.successful and applied == [300.0] and type(applied[0]) is float
    bad = set_live(node, {"kp": (KP, apply)}, [Parameter("kp", value=-1.0)])
    assert not bad.successful and "outside its range" in bad.reason and applied == [300.0]
    bad = set_live(node, {"kp": (KP, apply)}, [Parameter("kp", value=2000.0)])
    assert not bad.successful and bad.reason == "kp: above the stage's limit" and applied == [300.0]
    # Not ours (e.g. use_sim_time): left to ROS's own rules.
    assert set_live(node, {"kp": (KP, apply)}, [Parameter("use_sim_time", value=True)]).successful
