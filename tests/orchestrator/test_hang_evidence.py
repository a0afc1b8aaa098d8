"""A ``pliant`` command that hangs leaves its evidence: SIGUSR1 writes every thread's stack and
the command goes on; the test harness asks for them before it kills one that overran."""

from __future__ import annotations

import signal
import subprocess
import sys
import time

from pliant_orchestrator.testing import hung

# The command line with its command replaced by one that never ends (a stand-in for a hang).
STUCK = ("import time, pliant_bag.cli as b, pliant_orchestrator.cli as c\n"
         "def stuck_in_teardown(args, name):\n"
         "    print('started', flush=True)\n"
         "    while True: time.sleep(0.05)\n"
         "b.run_command = stuck_in_teardown\n"
         "c.main(['doctor'])\n")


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
