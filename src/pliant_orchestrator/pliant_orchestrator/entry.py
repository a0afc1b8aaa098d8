"""Runs a console-script target ``module:function`` as a node process.

The orchestrator starts nodes as ``python -m pliant_orchestrator.entry module:func --ros-args …``
so that a node is found through Python metadata (editable, pip or colcon install alike).

A stop that arrives while the node module is still importing (the orchestrator stopping a run
during start-up: SIGINT, then SIGTERM) ends the process quietly with exit code 0, as a stop
after start-up does — not with a ``KeyboardInterrupt`` traceback in the node's log. Once the
node has called ``rclpy.init`` its own handlers take over (see ``pliant_nodes.runtime``).
"""

from __future__ import annotations

import importlib
import signal
import sys
from types import FrameType


def _interrupt(_signum: int, _frame: FrameType | None) -> None:
    raise KeyboardInterrupt


def main() -> int:
    target = sys.argv[1]
    module, _, func = target.partition(":")
    sys.argv = [f"{module}", *sys.argv[2:]]
    previous = signal.signal(signal.SIGTERM, _interrupt)
    try:
        fn = getattr(importlib.import_module(module), func)
    except KeyboardInterrupt:
        return 0
    finally:
        signal.signal(signal.SIGTERM, previous)
    try:
        result = fn()
    except KeyboardInterrupt:  # before rclpy.init installed its handlers
        return 0
    return int(result or 0)


if __name__ == "__main__":
    sys.exit(main())
