"""Helpers the benchmarks share (not a benchmark: ``bench`` lists no name starting with ``_``)."""

from __future__ import annotations

import subprocess


def stop_processes(procs: list[subprocess.Popen[bytes]], timeout_s: float = 10.0) -> list[int]:
    """SIGTERM every helper process, then wait for each; one still running after ``timeout_s``
    is killed (its work is done: a hung exit must not end the benchmark, nor go on spinning
    beside the next rows). Returns the pids that had to be killed."""
    for p in procs:
        p.terminate()
    killed = []
    for p in procs:
        try:
            p.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()
            killed.append(p.pid)
    return killed
