"""One scenario over two hosts: two network namespaces joined by a veth pair (addresses from
the benchmarking range 198.18.0.0/15), each running ``scripts/pliant run needle_insertion
--only …`` for its part — the drivers and simulator on host A; EKF, controller, target and
monitor on host B, which ends the run. DDS goes over the veth only (UDP, static peers).
Then the same with the link cut mid-run: host A's actuator stops within its command timeout,
and both hosts exit non-zero naming the nodes they lost. Needs root (``ip netns``)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

from pliant_orchestrator.scenario import project_root
from pliant_orchestrator.testhosts import Host, unavailable
from pliant_orchestrator.testhosts import two_hosts as make_hosts

pytestmark = [pytest.mark.graph, pytest.mark.slow]

HOST_A = ("needle_actuator", "magnetic_tracker")
HOST_B = ("needle_ekf", "needle_controller", "needle_target", "needle_monitor")
SHALLOW = "[0.003, -0.004, 0.05]"  # 50 mm deep, not 80: 8 s less insertion per run


@pytest.fixture
def two_hosts() -> Iterator[tuple[Host, Host]]:
    why = unavailable()
    if why:
        pytest.skip(why)
    with make_hosts() as hosts:
        yield hosts


def start(host: Host, peer: Host, nodes: tuple[str, ...], run_dir: Path, domain: int, *extra: str
          ) -> subprocess.Popen[str]:
    """One host's part; its console goes to ``<run dir>.out``."""
    env = {**os.environ, "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}  # over the veth, not shared memory
    cmd = host.command(sys.executable, "-m", "pliant_orchestrator.cli", "run", "needle_insertion", "--only",
                       ",".join(nodes), "--peers", peer.address, "--domain-id", str(domain), "--run-dir", str(run_dir),
                       "--quiet", "--set", f"needle_target.target={SHALLOW}", *extra)
    out = run_dir.with_suffix(".out").open("w")
    return subprocess.Popen(cmd, cwd=project_root(), env=env, stdout=out, stderr=subprocess.STDOUT, text=True)


def console(run_dir: Path) -> str:
    path = run_dir.with_suffix(".out")
    return path.read_text(errors="replace") if path.exists() else ""


def finish(proc: subprocess.Popen[str], run_dir: Path, timeout: float = 400) -> tuple[int, str]:
    try:
        proc.wait(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
    return proc.returncode, console(run_dir)


def summary(run_dir: Path) -> dict:
    return json.loads((run_dir / "summary.json").read_text())


def test_needle_insertion_over_two_hosts(two_hosts: tuple[Host, Host], tmp_path: Path, ros_domain: int) -> None:
    a, b = two_hosts
    proc_a = start(a, b, HOST_A, tmp_path / "a", ros_domain)
    proc_b = start(b, a, HOST_B, tmp_path / "b", ros_domain, "--ends-run")
    code_b, out_b = finish(proc_b, tmp_path / "b")
    code_a, out_a = finish(proc_a, tmp_path / "a", 60)
    assert code_b == 0, out_b[-4000:]
    assert code_a == 0, out_a[-4000:]
    sa, sb = summary(tmp_path / "a"), summary(tmp_path / "b")
    assert sb["metrics"]["tip_error_m"] < 1e-3 and sb["metrics"]["reached"] == 1.0
    assert sa["reason"].startswith("ended by orchestrator@") and "complete" in sa["reason"]
    assert sa["run_id"] == sb["run_id"] == f"needle_insertion@domain{ros_domain}"
    for n in HOST_B:  # (host A looked once B said the run ended: B's nodes may be stopping by then)
        assert sa["nodes"][n]["external"] is True and sa["nodes"][n]["in_graph_at_end"] is not None
    for n in HOST_A:  # host B looked before it said so
        assert sb["nodes"][n]["external"] is True and sb["nodes"][n]["in_graph_at_end"] is True, sb["nodes"][n]
    assert sb["nodes"]["needle_actuator"]["liveness_topic"] == "/needle/joint_states"
    assert sb["nodes"]["needle_actuator"]["last_message_age_s"] < 1.0
    assert sa["nodes"]["needle_actuator"]["exit_code"] == 0 and "external" not in sa["nodes"]["needle_actuator"]
    assert sa["discovery"] == {"range": "localhost", "peers": [b.address]}


def test_losing_a_host_stops_the_actuator_and_fails_both_sides(two_hosts: tuple[Host, Host], tmp_path: Path,
                                                               ros_domain: int) -> None:
    from pliant_bag.reader import decode, messages

    a, b = two_hosts
    proc_a = start(a, b, HOST_A, tmp_path / "a", ros_domain, "--record")
    proc_b = start(b, a, HOST_B, tmp_path / "b", ros_domain, "--ends-run")
    deadline = time.monotonic() + 120
    while "graph ready" not in console(tmp_path / "b") and time.monotonic() < deadline and proc_b.poll() is None:
        time.sleep(0.2)
    assert "graph ready" in console(tmp_path / "b"), console(tmp_path / "b")[-3000:]
    time.sleep(5.0)  # well into the insertion (about 12 s in all)
    b.unplug()  # host B is gone from host A's network, and A from B's
    code_a, out_a = finish(proc_a, tmp_path / "a", 120)
    code_b, out_b = finish(proc_b, tmp_path / "b", 120)
    assert code_a == 1 and code_b == 1, (out_a[-2000:], out_b[-2000:])
    sa, sb = summary(tmp_path / "a"), summary(tmp_path / "b")
    for s, theirs in ((sa, HOST_B), (sb, HOST_A)):  # each names the other host's nodes it lost
        assert "external node(s) lost" in s["reason"] and any(f"/{n}:" in s["reason"] for n in theirs), s["reason"]

    assert sa["device_status"]["/needle/actuator_status"]["message"] == "timeout", sa["device_status"]
    # The actuator on host A stopped within its command timeout of the last command it got.
    bag = tmp_path / "a" / "bag"
    commands = [t for c, t, _ in messages(bag, ["/needle/command"])]
    states = [(t, decode(c, d)) for c, t, d in messages(bag, ["/needle/joint_states"])]
    assert commands and states
    last_command = max(commands)
    moving_before = [abs(m.velocity[0]) for t, m in states if t < last_command]
    assert max(moving_before) > 1e-4, "the needle was being inserted when the link went down"
    # command_timeout_s 0.3 s, then 5 mm/s braked at max_accel 0.05 m/s²: 0.1 s; 0.2 s of slack.
    # (Host A ends its run at least 1 s after the last command: the silence timeout.)
    by = 0.3 + 0.1 + 0.2
    after = [(t - last_command) * 1e-9 for t, m in states if t > last_command and abs(m.velocity[0]) > 1e-9]
    assert not after or max(after) < by, f"still moving {max(after):.2f} s after the last command"
    stopped = [m for t, m in states if (t - last_command) * 1e-9 > by]
    assert len(stopped) >= 10 and all(abs(m.velocity[0]) < 1e-9 for m in stopped)
    assert np.isfinite(stopped[-1].position[0])



def test_doctor_measures_the_round_trip_to_a_peer(two_hosts: tuple[Host, Host], ros_domain: int) -> None:
    a, b = two_hosts
    env = {**os.environ, "FASTDDS_BUILTIN_TRANSPORTS": "UDPv4"}
    cli = [sys.executable, "-m", "pliant_orchestrator.cli", "doctor", "--domain-id", str(ros_domain)]
    answering = subprocess.Popen(b.command(*cli, "--answer", "--peers", a.address, "--duration", "60"),
                                 cwd=project_root(), env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                                 text=True)
    try:
        res = subprocess.run(a.command(*cli, "--peers", b.address), cwd=project_root(), env=env,
                             capture_output=True, text=True, timeout=120, check=False)
        assert res.returncode == 0, res.stdout + res.stderr
        line = next(x for x in res.stdout.splitlines() if x.strip().startswith(b.address))
        assert "OK — round trip" in line and f"'{b.address}'" in line, line
        ms = float(line.split("round trip ")[1].split(" ms")[0])
        assert 0 < ms < 200, line
        missing = subprocess.run(a.command(*cli, "--peers", f"{b.address[:-1]}9", "--timeout", "3"),
                                 cwd=project_root(), env=env, capture_output=True, text=True, timeout=120, check=False)
        assert missing.returncode == 1 and "FAILED — no answer within 3 s" in missing.stdout, missing.stdout
    finally:
        answering.kill()
        answering.communicate()
