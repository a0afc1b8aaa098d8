"""A ``pliant`` command that hangs leaves its evidence: SIGUSR1 writes every thread's stack and
the command goes on; the test harness asks for them before it kills one that overran."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

from pliant_orchestrator.testing import hung

# The command line with its command replaced by one that never ends (a stand-in for a hang).
STUCK = ("import runpy, sys, time, pliant_bag.cli as b\n"
         "def stuck_in_teardown(args, name):\n"
         "    print('started', flush=True)\n"
         "    while True: time.sleep(0.05)\n"
         "b.run_command = stuck_in_teardown\n"
         "sys.argv = ['pliant', 'doctor']\n"
         "runpy.run_module('pliant_orchestrator.cli', run_name='__main__')\n")


def test_sigusr1_dumps_the_stacks_of_a_running_command_and_it_goes_on() -> None:
    proc = subprocess.Popen([sys.executable, "-c", STUCK], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        assert proc.stdout is not None and proc.stdout.readline() == "started\n"
        proc.send_signal(signal.SIGUSR1)
        time.sleep(1.0)
        assert proc.poll() is None, "the stack dump does not stop the command"
        text = hung(proc, "pliant doctor", 1.0)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.poll() is not None, "killed once its stacks were taken"
    assert text.startswith("pliant doctor still ran after 1 s")
    # Two dumps (this test's and the harness's), each naming the function it hangs in.
    assert text.count("in stuck_in_teardown") == 2, text
    assert "Current thread" in text


# A stand-in monitor whose close never returns while holding the GIL, as a Fast DDS deadlock
# inside an rclpy call would (a catastrophic regular expression holds it for good): no bound
# written in Python, GraphMonitor.close's 10 s included, can end that.
CLOSE = ("import re, time\n"
         "from pliant_orchestrator import run\n"
         "run.MONITOR_CLOSE_HARD_S = 1.0\n"
         "class Monitor:\n"
         "    def __init__(self, stuck): self.stuck = stuck\n"
         "    def close(self, timeout_s):\n"
         "        if self.stuck: re.match(r'(a+)+$', 'a' * 64 + 'b')\n"
         "        return True\n"
         "r = run._Run.__new__(run._Run)\n"
         "r.monitor, r.clean_teardown, r.say = Monitor({stuck}), True, print\n"
         "r._close_monitor()\n"
         "time.sleep(1.5)\n"
         "print('went on', flush=True)\n")


def test_a_monitor_teardown_that_holds_the_gil_ends_the_process_with_its_stacks() -> None:
    t0 = time.monotonic()
    res = subprocess.run([sys.executable, "-c", CLOSE.format(stuck=True)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 1 and "went on" not in res.stdout
    assert time.monotonic() - t0 < 20, "ended by the hard bound, about 1 s in"
    assert "Timeout" in res.stderr and "in close" in res.stderr, res.stderr
    # A teardown that returns cancels the bound: the process goes on past it.
    res = subprocess.run([sys.executable, "-c", CLOSE.format(stuck=False)], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0 and "went on" in res.stdout, res.stdout + res.stderr
