"""Bags on disk without ROS: the real rosbag2 bags read, our bags round-trip byte for byte
(rosbags and an independent reader, mcap + mcap-ros2-support), a killed writer's bag is
recovered up to its last complete chunk, export writes the chosen fields."""

from __future__ import annotations

import csv
import signal
import subprocess
import sys
import textwrap
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from pliant_bag.errors import BagError
from pliant_bag.export import export
from pliant_bag.info import info
from pliant_bag.reader import decode, messages
from pliant_bag.reindex import reindex
from pliant_bag.types import typestore
from pliant_bag.writer import BagWriter

STORE = typestore()


def cdr(msgtype: str, **fields: object) -> bytes:
    return bytes(STORE.serialize_cdr(STORE.types[msgtype](**fields), msgtype))


@pytest.mark.parametrize(("name", "storage", "count"), [("sqlite3_talker", "sqlite3", 20), ("mcap_talker", "mcap", 20),
                                                        ("mcap_cdr_test", "mcap", 7), ("mcap_wbag", "mcap", 6074)])
def test_real_rosbag2_bags_are_read(name: str, storage: str, count: int, realbag: Callable[[str], Path]) -> None:
    i = info(realbag(name))
    assert i.storage == storage and i.messages == count
    assert sum(t.count for t in i.topics) == count
    if name.endswith("talker"):
        talk = [decode(c, d).data for c, _, d in messages(realbag(name), ["/topic"])]
        assert talk[0].startswith("Hello, world!") and len(talk) == 10
    if name == "mcap_wbag":
        assert len(i.files) == 5, "a split bag: five files"
    assert "Hz" in i.render()


def test_missing_metadata_and_topics_have_clear_errors(tmp_path: Path, realbag: Callable[[str], Path]) -> None:
    with pytest.raises(BagError, match="no bag"):
        info(tmp_path / "nothing")
    (tmp_path / "half").mkdir()
    with pytest.raises(BagError, match="not a bag"):
        info(tmp_path / "half")
    (tmp_path / "half" / "x_0.mcap").write_bytes(b"\x89MCAP0\r\n")
    with pytest.raises(BagError, match="reindex"):
        info(tmp_path / "half")
    with pytest.raises(BagError, match="no topic"):
        list(messages(realbag("sqlite3_talker"), ["/ghost"]))


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_written_bags_round_trip_byte_for_byte(tmp_path: Path, storage: str) -> None:
    path = tmp_path / "bag"
    w = BagWriter(path, storage=storage, custom={"pliant.scenario": "unit"})
    assert w.add("/point", "geometry_msgs/msg/PointStamped")
    assert w.add("/text", "std_msgs/msg/String")
    assert not w.add("/odd", "nobody_msgs/msg/Nothing"), "unknown types are refused, not written"
    written = []
    for k in range(50):
        data = cdr("geometry_msgs/msg/PointStamped", header=STORE.types["std_msgs/msg/Header"](
            stamp=STORE.types["builtin_interfaces/msg/Time"](sec=k, nanosec=7), frame_id="world"),
            point=STORE.types["geometry_msgs/msg/Point"](x=0.1 * k, y=-1.0, z=2.5))
        w.write("/point", 1_000_000 * k + 5, data)
        written.append(("/point", 1_000_000 * k + 5, data))
        if k % 10 == 0:
            text = cdr("std_msgs/msg/String", data=f"message {k}")
            w.write("/text", 1_000_000 * k + 6, text)
            written.append(("/text", 1_000_000 * k + 6, text))
    w.close()
    with pytest.raises(BagError, match="exists"):
        BagWriter(path)
    got = [(c.topic, t, bytes(d)) for c, t, d in messages(path)]
    assert got == sorted(written, key=lambda m: m[1])
    assert info(path).custom["pliant.scenario"] == "unit"
    assert decode(next(c for c, _, _ in messages(path, ["/point"])), written[0][2]).point.x == 0.0
    if storage == "mcap":  # the independent reader sees the same bytes and values
        from mcap.reader import make_reader
        from mcap_ros2.decoder import DecoderFactory

        with (path / "bag.mcap").open("rb") as fh:
            rows = [(ch.topic, m.log_time, bytes(m.data), dec) for _, ch, m, dec in
                    make_reader(fh, decoder_factories=[DecoderFactory()]).iter_decoded_messages()]
        assert [(t, ts, d) for t, ts, d, _ in rows] == sorted(written, key=lambda m: m[1])
        xs = [dec.point.x for t, _, _, dec in rows if t == "/point"]
        assert np.allclose(xs, 0.1 * np.arange(50))


@pytest.mark.parametrize("split", [{"split_size_bytes": 5_000}, {"split_duration_s": 0.01}])
def test_split_bags_hold_every_message_in_order(tmp_path: Path, split: dict[str, float]) -> None:
    path = tmp_path / "bag"
    w = BagWriter(path, **split)  # type: ignore[arg-type]
    w.add("/n", "std_msgs/msg/UInt32")
    sent = []
    for k in range(3000):
        data = cdr("std_msgs/msg/UInt32", data=k)
        w.write("/n", 10**9 + k * 20_000, data)
        sent.append(data)
    w.close()
    i = info(path)
    assert len(i.files) >= 3 and i.files[0] == "bag_0.mcap" and i.messages == 3000
    assert not (path / ".staging").exists()
    assert [bytes(d) for _, _, d in messages(path)] == sent
    assert i.duration_s == pytest.approx(2999 * 20e-6)


def test_zstd_message_compression_round_trips(tmp_path: Path) -> None:
    path = tmp_path / "bag"
    w = BagWriter(path, compression="zstd", storage="sqlite3")
    w.add("/text", "std_msgs/msg/String")
    sent = [cdr("std_msgs/msg/String", data="x" * 1000 + str(k)) for k in range(20)]
    for k, d in enumerate(sent):
        w.write("/text", k, d)
    w.close()
    assert [bytes(d) for _, _, d in messages(path)] == sent
    import sqlite3

    con = sqlite3.connect(path / "bag.db3")
    stored = con.execute("SELECT sum(length(data)) FROM messages").fetchone()[0]
    con.close()
    assert stored < 0.2 * sum(len(d) for d in sent), "stored compressed"


WRITER = textwrap.dedent("""
    import sys
    from pathlib import Path
    from pliant_bag.types import typestore
    from pliant_bag.writer import BagWriter
    s = typestore()
    w = BagWriter(Path(sys.argv[1]), storage=sys.argv[2], custom={"pliant.scenario": "killed"})
    w.add("/n", "std_msgs/msg/UInt32")
    for k in range(60000):
        w.write("/n", 1000 * k, bytes(s.serialize_cdr(s.types["std_msgs/msg/UInt32"](data=k), "std_msgs/msg/UInt32")))
    print("written", flush=True)
    sys.stdin.read()
""")


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_a_killed_writer_leaves_a_bag_that_reindex_recovers(tmp_path: Path, storage: str) -> None:
    path = tmp_path / "bag"
    p = subprocess.Popen([sys.executable, "-c", WRITER, str(path), storage], stdout=subprocess.PIPE,
                         stdin=subprocess.PIPE, text=True)
    assert p.stdout is not None and p.stdout.readline().strip() == "written"
    p.send_signal(signal.SIGKILL)
    p.wait(timeout=10)
    with pytest.raises(BagError, match="reindex"):
        info(path)
    r = reindex(path)
    n = r.topics["/n"][1]
    assert n > 0
    values = [decode(c, d).data for c, _, d in messages(path)]
    assert values == list(range(n)), "every recovered message, in order, none invented"
    if storage == "mcap":
        assert r.action == "recovered" and r.lost and n < 60000, "the chunk being written is lost, not the others"
        assert r.moved_aside == tmp_path / "bag.damaged" and (tmp_path / "bag.damaged" / "bag.mcap").is_file()
    else:  # every 1,000 messages were committed: the files are whole, only metadata.yaml was missing
        assert r.action == "metadata" and n == 60000 and not r.lost
    assert reindex(path).action == "healthy", "a second reindex changes nothing"
    assert info(path).custom["pliant.scenario"] == "killed", "the custom metadata survives the crash"


def test_export_csv_and_npz(tmp_path: Path, realbag: Callable[[str], Path]) -> None:
    n = export(realbag("sqlite3_talker"), "/rosout", ["level", "stamp.sec"], tmp_path / "log.csv")
    assert n == 10
    rows = list(csv.reader((tmp_path / "log.csv").open()))
    assert rows[0] == ["t_s", "t_ns", "level", "stamp.sec"] and len(rows) == 11
    path = tmp_path / "bag"
    w = BagWriter(path)
    w.add("/a", "std_msgs/msg/Float64MultiArray")
    for k in range(5):
        w.write("/a", k, cdr("std_msgs/msg/Float64MultiArray", layout=STORE.types["std_msgs/msg/MultiArrayLayout"](
            dim=[], data_offset=0), data=np.array([k, 2.0 * k])))
    w.close()
    export(path, "/a", ["data"], tmp_path / "a.npz")
    with np.load(tmp_path / "a.npz") as d:
        assert np.array_equal(d["data[1]"], 2.0 * np.arange(5))
    with pytest.raises(BagError, match="has no"):
        export(path, "/a", ["nothing"], tmp_path / "b.csv")
