"""Runs a console-script target ``module:function`` as a node process.

The orchestrator starts nodes as ``python -m pliant_orchestrator.entry module:func --ros-args …``
so that a node is found through Python metadata (editable, pip or colcon install alike).
"""

from __future__ import annotations

import importlib
import sys


def main() -> int:
    target = sys.argv[1]
    module, _, func = target.partition(":")
    sys.argv = [f"{module}", *sys.argv[2:]]
    fn = getattr(importlib.import_module(module), func)
    result = fn()
    return int(result or 0)


if __name__ == "__main__":
    sys.exit(main())
