"""CommanderGuard's verdicts from what discovery shows (a stand-in node, no DDS)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from pliant_nodes.runtime import UNKNOWN_NODE, CommanderGuard


@dataclass
class Info:
    node_name: str
    node_namespace: str
    endpoint_gid: list[int]


@dataclass
class FakeNode:
    infos: list[Info] = field(default_factory=list)
    logged: list[str] = field(default_factory=list)

    def steady_s(self) -> float:
        return 0.0

    def count_publishers(self, _topic: str) -> int:
        return len(self.infos)

    def get_publishers_info_by_topic(self, _topic: str) -> list[Info]:
        return list(self.infos)

    def get_fully_qualified_name(self) -> str:
        return "/deformable_sim"

    def get_logger(self) -> Any:
        node = self

        class Log:
            def error(self, m: str, **_k: Any) -> None:
                node.logged.append(m)

            warning = error

        return Log()


def test_an_unnamed_endpoint_is_refused_unless_an_earlier_process_saw_it_named() -> None:
    ctrl = Info("finger_controller", "/finger_1", [1] * 16)
    node = FakeNode([ctrl])
    guard = CommanderGuard(node, "/fingers/command", "/finger_*/finger_controller", "fingers")  # type: ignore[arg-type]
    assert not guard.refuses() and guard.verified == {bytes([1] * 16)}
    # A respawned simulator: discovery knows the same endpoint, not yet its node.
    node2 = FakeNode([Info(UNKNOWN_NODE, "", [1] * 16)])
    fresh = CommanderGuard(node2, "/fingers/command", "/finger_*/finger_controller", "fingers")  # type: ignore[arg-type]
    assert fresh.refuses(), "an unnamed endpoint is refused"
    resumed = CommanderGuard(node2, "/fingers/command", "/finger_*/finger_controller", "fingers")  # type: ignore[arg-type]
    resumed.trusted = set(guard.verified)
    assert not resumed.refuses(), "the endpoint its predecessor saw named commands on"
    node2.infos.append(Info(UNKNOWN_NODE, "", [2] * 16))
    assert resumed.refuses(), "another unnamed endpoint is still refused"
    node2.infos[-1] = Info("stranger", "/", [2] * 16)
    assert resumed.refuses() and resumed.foreign == ["/stranger"]
