"""Generated parts of the README (the topics table), so they cannot drift from the contract."""

from __future__ import annotations

from pathlib import Path

from pliant_core.contract import load_contract, topics_markdown
from pliant_orchestrator.scenario import project_root

BEGIN = "<!-- BEGIN topics: generated from msg_definitions/contract.yaml by `scripts/pliant docs` -->"
END = "<!-- END topics -->"


def render_readme(text: str) -> str:
    if BEGIN not in text or END not in text:
        raise ValueError(f"README.md lacks the markers {BEGIN!r} … {END!r}")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return f"{head}{BEGIN}\n{topics_markdown(load_contract())}{END}{tail}"


def update_readme(*, check: bool = False, path: Path | None = None) -> bool:
    """Rewrite the table; returns whether it changed (with ``check``, only reports)."""
    readme = path or project_root() / "README.md"
    text = readme.read_text(encoding="utf-8")
    new = render_readme(text)
    if new != text and not check:
        readme.write_text(new, encoding="utf-8")
    return new != text
