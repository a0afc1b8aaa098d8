from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import pytest
import yaml

from pliant_core.contract import ContractError, load_contract, parse_contract

ROOT = Path(__file__).resolve().parents[2]
CONTRACT = ROOT / "msg_definitions" / "contract.yaml"


@pytest.fixture
def data() -> dict[str, Any]:
    return yaml.safe_load(CONTRACT.read_text())


def test_real_contract_loads_and_every_entry_is_complete() -> None:
    c = load_contract(CONTRACT)
    assert c.topics, "contract has no topics"
    for t in c.topics.values():
        assert t.units, f"{t.id} has no units"
        assert t.publishers, f"{t.id} has no publishers"
        assert t.qos.depth >= 1


def test_default_contract_is_the_source_tree_one() -> None:
    assert load_contract().path == CONTRACT


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda d: d["topics"][0].update(extra=1), r"unknown field\(s\) \['extra'\]"),
        (lambda d: d["topics"][0]["qos"].update(depth=0), r"run_metrics.*qos.depth must be an integer >= 1"),
        (lambda d: d["topics"][0]["qos"].update(reliability="sometimes"), r"qos.reliability 'sometimes'"),
        (lambda d: d["topics"][0].update(type="geometry_msgs/Pose"), r"must look like pkg/msg/Name"),
        (lambda d: d["topics"][0].update(name="bad name"), r"not a valid ROS name"),
        (lambda d: d["topics"][0].update(publishers=["ghost"]), r"unknown node 'ghost'"),
        (lambda d: d["topics"][0].update(rate_hz=-1), r"rate_hz must be a finite number >= 0"),
        (lambda d: d["topics"][0].pop("units"), r"missing required field 'units'"),
        (lambda d: d["topics"].append(copy.deepcopy(d["topics"][0])), r"duplicate topic id"),
        (lambda d: d.update(version=2), r"version must be 1"),
    ],
)
def test_malformed_contract_names_the_bad_entry(data: dict[str, Any], mutate: Any, message: str) -> None:
    mutate(data)
    with pytest.raises(ContractError, match=message):
        parse_contract(data)


def test_unknown_topic_id_lists_the_known_ones() -> None:
    c = load_contract(CONTRACT)
    with pytest.raises(ContractError, match=r"known ids: .*run_metrics"):
        c.topic("nope")


def test_malformed_yaml_file(tmp_path: Path) -> None:
    bad = tmp_path / "c.yaml"
    bad.write_text("version: [1\n")
    with pytest.raises(ContractError, match="malformed YAML"):
        load_contract(bad)



def _uses(source: Path) -> tuple[str | None, set[tuple[str, str]]]:
    """The node name a module's class passes to ``super().__init__`` and the contract ids it
    opens through :mod:`pliant_nodes.interfaces` (publisher / subscription / service)."""
    import ast

    name, used = None, set()
    for n in ast.walk(ast.parse(source.read_text())):
        if not isinstance(n, ast.Call):
            continue
        f = n.func
        if isinstance(f, ast.Attribute) and f.attr == "__init__" and n.args and isinstance(n.args[0], ast.Constant):
            name = str(n.args[0].value)
        if isinstance(f, ast.Name) and f.id in ("publisher", "subscription", "service") and len(n.args) >= 2 \
                and isinstance(n.args[1], ast.Constant):
            used.add((f.id, str(n.args[1].value)))
    return name, used


def test_contract_lists_what_each_node_publishes_subscribes_and_serves() -> None:
    """The contract's publishers / subscribers / servers are the topics each node's code opens
    (the orchestrator, the recorder and the Foxglove bridge open topics by other means; '*' entries are the shared
    PliantNode base — run metrics and status — and rclpy's /clock)."""
    c = load_contract(CONTRACT)
    code: dict[str, set[tuple[str, str]]] = {}
    for source in sorted((ROOT / "src").glob("pliant_*/pliant_*/*.py")):
        name, used = _uses(source)
        if source.stem == "runtime":
            name = "*"
        if name is not None and used:
            code.setdefault(name, set()).update(used)
    for node in [*sorted(set(c.nodes) - {"orchestrator", "recorder", "foxglove_bridge"}), "*"]:
        listed = {("publisher", t.id) for t in c.topics.values() if node in t.publishers}
        if node != "*":
            listed |= {("subscription", t.id) for t in c.topics.values() if node in t.subscribers}
        listed |= {("service", s.id) for s in c.services.values() if node in s.servers}
        assert code.get(node, set()) == listed, (
            f"{node}: the code opens {sorted(code.get(node, set()) - listed)} beyond the contract, "
            f"and the contract lists {sorted(listed - code.get(node, set()))} that the code does not open")
