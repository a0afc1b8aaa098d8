"""Who may call a restricted service (the simulator's reset/pause/resume): verdicts from what
discovery shows, with a stand-in node (no DDS), including a caller discovery does not show yet,
and the caller's side: calling again while unseen, and sending a request again that got no
answer."""

from __future__ import annotations

from typing import Any

from pliant_nodes.runtime import UNSEEN_CALLER, call_refusal
from pliant_orchestrator.monitor import call_while_unseen, first_answer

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


def test_a_caller_not_yet_discovered_is_refused_at_once_then_judged_once_seen() -> None:
    """The call can arrive before the graph shows its client (CI saw a stranger served so): "no
    client seen" is not taken for "no stranger" — the call is refused without waiting (one look
    at discovery), saying to call again, and judged when it is."""
    stranger = FakeGraph({}, later={"test_graph": [SERVICE]}, appear_after=1)
    why = call_refusal(stranger, SERVICE, "/pliant_orchestrator")  # type: ignore[arg-type]
    assert why is not None and why.startswith(UNSEEN_CALLER) and "/pliant_orchestrator" in why, why
    assert stranger.lookups == 1
    why = call_refusal(stranger, SERVICE, "/pliant_orchestrator")  # type: ignore[arg-type]
    assert why is not None and why.startswith("/test_graph also call(s)"), why
    friend = FakeGraph({}, later={"pliant_orchestrator": [SERVICE]}, appear_after=1)
    assert call_refusal(friend, SERVICE, "/pliant_orchestrator") is not None  # type: ignore[arg-type]
    assert call_refusal(friend, SERVICE, "/pliant_orchestrator") is None  # type: ignore[arg-type]


class Server:
    """A restricted service as its callers see it: refused as unseen for the first ``unseen``
    calls, then ``answer``; time passes only by the caller's sleeps."""

    def __init__(self, unseen: int, answer: tuple[bool, str]) -> None:
        self.unseen, self.answer, self.calls, self.now = unseen, answer, 0, 0.0

    def call(self) -> tuple[bool, str]:
        self.calls += 1
        if self.calls <= self.unseen:
            return False, f"refused: {UNSEEN_CALLER}: no client of {SERVICE} is in the graph; nothing changed"
        return self.answer

    def sleep(self, dt: float) -> None:
        self.now += dt


def call(server: Server, timeout_s: float = 10.0) -> tuple[bool, str]:
    return call_while_unseen(server.call, timeout_s, 0.1, clock=lambda: server.now, sleep=server.sleep)


def test_the_caller_calls_again_while_unseen_and_says_so() -> None:
    server = Server(3, (True, "running"))
    assert call(server) == (True, "running (after 4 calls: the server did not see this client at first)")
    assert server.calls == 4 and abs(server.now - 0.3) < 1e-9
    first = Server(0, (True, "running"))
    assert call(first) == (True, "running") and first.calls == 1


def test_other_refusals_are_not_called_again_and_an_unseen_caller_gives_up_at_the_timeout() -> None:
    stranger = Server(0, (False, "refused: /x also call(s) /sim/resume; nothing changed"))
    assert call(stranger) == stranger.answer and stranger.calls == 1
    never = Server(10**6, (True, "running"))
    ok, message = call(never, timeout_s=2.0)
    assert not ok and UNSEEN_CALLER in message and "after 20 calls" in message
    assert never.now <= 2.0 and never.calls == 20


class Answers:
    """A service whose answers to the first ``dropped`` requests are lost (its response writer
    had not matched the caller yet); each other request is answered ``delay_s`` after it was
    sent. Time passes only by the caller's waits."""

    def __init__(self, dropped: int, delay_s: float = 0.05) -> None:
        self.dropped, self.delay_s, self.now = dropped, delay_s, 0.0
        self.sent: list[float] = []

    def send(self) -> Any:
        self.sent.append(self.now)
        k, at = len(self.sent), self.now + self.delay_s
        server = self

        class Future:
            def done(self) -> bool:
                return k > server.dropped and server.now >= at

            def result(self) -> str:
                return f"answer to request {k}"
        return Future()

    def wait(self, dt: float) -> None:
        self.now += dt


def test_a_request_with_no_answer_is_sent_again_and_the_first_answer_taken() -> None:
    lost = Answers(dropped=1)
    assert first_answer(lost.send, lost.wait, 10.0, 2.0, clock=lambda: lost.now) == ("answer to request 2", 2)
    assert abs(lost.sent[1] - 2.0) < 0.02, "sent again 2 s after the first"
    late = Answers(dropped=0, delay_s=3.0)  # the first answer comes after the second request
    assert first_answer(late.send, late.wait, 10.0, 2.0, clock=lambda: late.now) == ("answer to request 1", 2)
    quick = Answers(dropped=0)
    assert first_answer(quick.send, quick.wait, 10.0, 2.0, clock=lambda: quick.now) == ("answer to request 1", 1)
    never = Answers(dropped=10**6)
    assert first_answer(never.send, never.wait, 5.0, 2.0, clock=lambda: never.now) == (None, 3)
    assert 5.0 <= never.now < 5.05, "gives up at the timeout"
