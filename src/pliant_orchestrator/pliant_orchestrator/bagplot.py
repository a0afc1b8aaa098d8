"""``scripts/pliant bag plot``: the scenario figures from a bag alone.

Each task (:mod:`pliant_orchestrator.tasks`) rebuilds from the recorded topics the traces its
nodes would have left in a run directory (:mod:`pliant_bag.traces` for the built-in ones) and
draws them with its report, so a bag gives the same figures as its run. A bag of several
tasks gives each one's figures.
"""

from __future__ import annotations

from pathlib import Path

from pliant_bag.info import info
from pliant_orchestrator.tasks import all_tasks


def plot_bag(path: Path, out: Path) -> list[Path]:
    """The figures of every task whose run the bag at ``path`` holds, written into ``out``."""
    topics = {t.name for t in info(path).topics if t.count}
    out.mkdir(parents=True, exist_ok=True)
    figures: list[Path] = []
    for task in all_tasks():
        if task.from_bag is not None and task.from_bag(path, topics, out):
            figures += task.report(out)
    return figures
