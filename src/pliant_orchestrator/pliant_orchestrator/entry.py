"""Runs a console-script target ``module:function`` as a node process.

The orchestrator starts nodes as ``python -m pliant_orchestrator.entry module:func --ros-args …``
so that a node is found through Python metadata (editable, pip or colcon install alike).

SIGINT and SIGTERM are blocked before anything is imported: ``pliant_nodes.runtime.run``
takes them in a thread of its own (``sigwait``), so a stop that arrives while the node module
is still importing waits there and ends the node cleanly as soon as it is up — with exit code
0, no ``KeyboardInterrupt`` traceback. (A SIGINT caught by Python's default handler during the
import was otherwise raised later from inside rclpy's C++ executor wait, which then never
returned: 2 of 12 probes stopped 0.1-0.6 s after start hung until SIGKILL.)
"""

from __future__ import annotations

import importlib
import signal
import sys


def main() -> int:
    signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
    target = sys.argv[1]
    module, _, func = target.partition(":")
    sys.argv = [f"{module}", *sys.argv[2:]]
    fn = getattr(importlib.import_module(module), func)
    result = fn()
    return int(result or 0)


if __name__ == "__main__":
    sys.exit(main())
