"""Replay regression: recorded runs replayed into fresh nodes reproduce what those nodes did —
the needle's tracker and actuator topics (and the recorded /clock) into a needle_ekf, the
object state into a shape_planner."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from geometry_msgs.msg import PoseArray, PoseWithCovarianceStamped
from std_msgs.msg import Float64

from pliant_bag.info import info
from pliant_bag.reader import decode, messages
from pliant_core.contract import load_contract
from pliant_nodes import conversions as cv
from pliant_nodes.interfaces import qos_profile
from pliant_orchestrator.bagplot import plot_bag
from pliant_orchestrator.scenario import NodeSpec
from pliant_orchestrator.testing import Graph, contract_qos, run_cli, run_pliant, wait_until

pytestmark = [pytest.mark.graph, pytest.mark.slow]
ROOT = Path(__file__).resolve().parents[2]


def test_replayed_tracker_and_actuator_data_reproduce_the_ekf(graph: Graph, tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    # The recording run's own goal (tip < 1 mm) is test_needle_graph's to judge, not this
    # replay's: on a slow 2-core VM the recorder's load took a recorded run to 1.19 mm.
    res = run_pliant(["run", "needle_insertion", "--record", "--no-expect", "--quiet", "--domain-id",
                      str(graph.domain_id), "--run-dir", str(run_dir)], timeout=600)
    assert res.returncode == 0, (res.stdout + res.stderr)[-3000:]
    bag = run_dir / "bag"
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["metrics"]["bag_messages"] == info(bag).messages, "the summary counts what the bag holds"
    figures = plot_bag(bag, tmp_path / "figures")
    assert {f.name for f in figures} == {"needle_path.png", "needle_error.png"}, "the figures from the bag alone"
    recorded = {}
    for conn, _, data in messages(bag, ["/needle/estimate"]):
        m = decode(conn, data)
        t = m.header.stamp.sec + m.header.stamp.nanosec * 1e-9
        recorded[round(t, 6)] = np.array([m.pose.pose.position.x, m.pose.pose.position.y, m.pose.pose.position.z])
    assert len(recorded) > 300

    got: dict[float, np.ndarray] = {}

    def on_estimate(msg: PoseWithCovarianceStamped) -> None:
        p = msg.pose.pose.position
        got[round(cv.seconds_from_stamp(msg.header.stamp), 6)] = np.array([p.x, p.y, p.z])

    graph.node.create_subscription(PoseWithCovarianceStamped, "/needle/estimate", on_estimate,
                                   qos_profile(load_contract().topic("needle_estimate").qos))
    params = json.loads(json.dumps({"use_sim_time": True, "curvature": 8.0}))
    graph.start(NodeSpec(name="needle_ekf", package="pliant_nodes", executable="needle_ekf",
                         params_files=(ROOT / "config" / "params" / "needle.yaml",), parameters=params))
    graph.wait_for_nodes(["/needle_ekf"], timeout_s=20)
    # The player waits for a subscriber on every topic, but that is the writer's side of
    # discovery: 2 s first, so the EKF's readers also know the new writer (else the first
    # second of the bag can be lost: 1107 of 1250 estimates once).
    player = graph.start(NodeSpec(name="player", package="pliant_bag", executable="player", parameters={
        "bag": str(bag), "topics": "/needle/joint_states,/tracker/pose,/clock", "delay_s": 2.0,
        "wait_for_subscribers": 1}))
    assert wait_until(lambda: player.poll() is not None or player.last_exit_code is not None, 300), "player ended"
    assert player.last_exit_code == 0
    # Estimates before the bag holds every input of the EKF (tracker poses, joint states, clock)
    # cannot be reproduced: the recorder joins each publisher's stream once DDS discovery has
    # matched them, up to seconds on a loaded machine (a loaded suite's bag began its joint states
    # and clock 2.85 s after its first pose, and 64 of 451 estimates counted from that pose were
    # missing — those before 3.1 s).
    poses = {round(cv.seconds_from_stamp(decode(c, d).header.stamp), 6) for c, _, d in messages(bag, ["/tracker/pose"])}
    first_joints = min(cv.seconds_from_stamp(decode(c, d).header.stamp)
                       for c, _, d in messages(bag, ["/needle/joint_states"]))
    first_clock = min(cv.seconds_from_stamp(decode(c, d).clock) for c, _, d in messages(bag, ["/clock"]))
    inputs_from = max(min(poses), first_joints, first_clock)
    # The player is done when it has published; a loaded EKF may still be working through its
    # queue (seconds behind, with two busy loops beside it): wait for the last pose's estimate.
    assert wait_until(lambda: max(list(got), default=0.0) >= max(poses) - 0.5, 120), \
        f"estimates up to {max(list(got), default=0.0):.3f} s of the bag's {max(poses):.3f} s"
    # Only the estimates of a measurement update are reproducible: during a drop-out the EKF
    # publishes predictions stamped with the newest joint state at its timer's tick (wall timing).
    replayable = {t for t in recorded if t >= inputs_from + 0.1 and t in poses}
    common = sorted(replayable & set(got))
    assert len(common) > 0.9 * len(replayable), f"{len(common)} of {len(replayable)} estimates reproduced"
    diff = np.array([np.linalg.norm(recorded[t] - got[t]) for t in common])
    # The recorder joins each stream once DDS discovery matched it, so the original filter may
    # have used a few tracker poses the bag lacks; with little process noise that start is
    # forgotten over the whole insertion. Stated tolerances: median 0.3 mm, p99 1 mm (the
    # tracker's noise is 0.5 mm); a broken input path (e.g. no joint states) is 5–12 mm off.
    assert np.median(diff) < 3e-4, f"median {np.median(diff):.2e} m"
    assert np.percentile(diff, 99) < 1e-3, f"p99 {np.percentile(diff, 99):.2e} m"
    assert diff.max() < 3e-3


def test_replayed_object_state_reproduces_the_shape_planner(graph: Graph, tmp_path: Path) -> None:
    run_dir = tmp_path / "run"
    # 8 s: the shape has settled, so the plan no longer depends on which boundary sample a tick
    # saw. 1 s at rest first: the optimization planner's plan depends on the first contacts it
    # saw, which the bag must hold (the recorder joins each stream once discovery matched it).
    code, _, out = run_cli("run", "shape_ellipse", "--record", "--quiet", "--domain-id", str(graph.domain_id),
                           "--run-dir", str(run_dir), "--set", "shape_planner.task_duration_s=8.0",
                           "--set", "shape_planner.start_delay_s=1.0",
                           "--set", "deformable_sim.real_time_factor=0.5")
    assert code == 0, out[-3000:]
    bag = run_dir / "bag"
    assert {f.name for f in plot_bag(bag, tmp_path / "figures")} == {"shapes.png", "rms_error.png"}
    recorded = [decode(c, d) for c, _, d in messages(bag, ["/shape/desired_contacts"])]
    recorded_rms = [decode(c, d).data for c, _, d in messages(bag, ["/shape/rms_error"])]
    got: list[PoseArray] = []
    rms: list[float] = []
    graph.node.create_subscription(PoseArray, "/shape/desired_contacts", got.append,
                                   contract_qos("shape_desired_contacts"))
    graph.node.create_subscription(Float64, "/shape/rms_error", lambda m: rms.append(m.data), 100)
    params = ROOT / "config" / "params"
    graph.start(NodeSpec(name="shape_planner", package="pliant_nodes", executable="shape_planner",
                         params_files=(params / "shape_object.yaml", params / "shape_control.yaml"),
                         parameters={"metric_prefix": "", "task_duration_s": 100.0}))
    graph.wait_for_nodes(["/shape_planner"], timeout_s=20)
    player = graph.start(NodeSpec(name="player", package="pliant_bag", executable="player", parameters={
        "bag": str(bag), "topics": "/object/boundary,/fingers/state,/clock", "delay_s": 2.0,
        "wait_for_subscribers": 1}))
    assert wait_until(lambda: player.poll() is not None or player.last_exit_code is not None, 300), "player ended"
    assert player.last_exit_code == 0
    assert len(got) > 0.6 * len(recorded), "the planner re-planned through the replay"
    # The planner ticks on its own sim-time timer, so the replayed ticks fall at other instants
    # than the recorded ones, and the bag goes on after the recorded planner finished (the shape
    # still settles): compare the replayed plan nearest in sim time to the recorded last one.
    t_rec = cv.seconds_from_stamp(recorded[-1].header.stamp)
    nearest = min(got, key=lambda m: abs(cv.seconds_from_stamp(m.header.stamp) - t_rec))
    assert abs(cv.seconds_from_stamp(nearest.header.stamp) - t_rec) < 0.05, "the replay covered that instant"
    final_rec = np.array([[p.position.x, p.position.y] for p in recorded[-1].poses])
    final_got = np.array([[p.position.x, p.position.y] for p in nearest.poses])
    assert np.abs(final_got - final_rec).max() < 1e-4
    assert abs(rms[-1] - recorded_rms[-1]) < 1e-4, "the same (settled) shape error at the end"
