"""Who may call a restricted service (the simulator's reset/pause/resume): verdicts from what
discovery shows, with a stand-in node (no DDS), including a caller discovery does not show yet."""

from __future__ import annotations

import time
from typing import Any

from pliant_nodes.runtime import call_refusal

SERVICE = "/sim/resume"


class FakeGraph:
    """Discovery as a node sees it: ``clients`` maps a node's name to its clients' service
    names; the clients in ``later`` appear only after ``appear_after`` calls of the node list."""

    def __init__(self, clients: dict[str, list[str]], later: dict[str, list[str]] | None = None,
                 appear_after: int = 0) -> None:
        self.clients, self.later, self.appear_after, self.lookups = dict(clients), later or {}, appear_after, 0

    def get_fully_qualified_name(self) -> str:
        return "/deformable_sim"

    def get_node_names_and_namespaces(self) -> list[tuple[str, str]]:
        self.lookups += 1
        if self.lookups > self.appear_after:
            self.clients.update(self.later)
        return [(n, "/") for n in ["deformable_sim", *self.clients]]

    def get_client_names_and_types_by_node(self, name: str, _ns: str) -> list[tuple[str, Any]]:
        if name == "gone":
            raise RuntimeError("node left the graph")
        return [(c, ["std_srvs/srv/Trigger"]) for c in self.clients.get(name, [])]


def test_no_restriction_serves_any_call_without_asking_discovery() -> None:
    graph = FakeGraph({})
    assert call_refusal(graph, SERVICE, "") is None  # type: ignore[arg-type]
    assert graph.lookups == 0


def test_the_allowed_caller_is_served_and_a_stranger_refused_by_name() -> None:
    allowed = FakeGraph({"pliant_orchestrator": [SERVICE], "gone": [], "viewer": ["/other"]})
    assert call_refusal(allowed, SERVICE, "/pliant_orchestrator") is None  # type: ignore[arg-type]
    both = FakeGraph({"pliant_orchestrator": [SERVICE], "stranger": [SERVICE]})
    why = call_refusal(both, SERVICE, "/pliant_*")  # type: ignore[arg-type]
    assert why == "/stranger also call(s) /sim/resume (allowed: /pliant_*)"


def test_a_caller_not_yet_discovered_is_waited_for_then_judged() -> None:
    """The call can arrive before the graph shows its client (CI saw a stranger served so): the
    check waits for discovery instead of taking "no client seen" for "no stranger"."""
    stranger = FakeGraph({}, later={"test_graph": [SERVICE]}, appear_after=3)
    why = call_refusal(stranger, SERVICE, "/pliant_orchestrator", settle_s=5.0)  # type: ignore[arg-type]
    assert why is not None and why.startswith("/test_graph also call(s)"), why
    assert stranger.lookups == 4
    friend = FakeGraph({}, later={"pliant_orchestrator": [SERVICE]}, appear_after=2)
    assert call_refusal(friend, SERVICE, "/pliant_orchestrator", settle_s=5.0) is None  # type: ignore[arg-type]


def test_a_caller_that_stays_unseen_is_refused_after_the_settle_time() -> None:
    graph = FakeGraph({"viewer": ["/other"]})
    t0 = time.monotonic()
    why = call_refusal(graph, SERVICE, "/pliant_orchestrator", settle_s=0.2)  # type: ignore[arg-type]
    waited = time.monotonic() - t0
    assert why is not None and "not in the graph this node sees after 0.2 s" in why and "/pliant_orchestrator" in why
    assert 0.2 <= waited < 5.0 and graph.lookups >= 2
