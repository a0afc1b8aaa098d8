"""The offline bag tools on every real rosbag2 bag and on damaged ones: info, export of each
topic, reindex (nothing lost, originals never deleted), convert (byte for byte, read back by
rosbags and by the independent mcap reader), bare files, and property tests of recovery."""

from __future__ import annotations

import os
import random
import shutil
import sqlite3
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
import yaml

from pliant_bag.convert import convert
from pliant_bag.errors import BagError
from pliant_bag.export import export, leaves
from pliant_bag.info import info
from pliant_bag.reader import Bag
from pliant_bag.reindex import reindex
from pliant_bag.types import typestore
from pliant_bag.writer import BagWriter

# Message counts as rosbag2 reports them (metadata.yaml; per file for the bag without one).
ROSBAG2_COUNTS = {"sqlite3_talker": 20, "mcap_talker": 20, "mcap_cdr_test": 7, "mcap_wbag": 6074,
                  "mcap_service_events": 10, "sqlite3_service_events": 10, "sqlite3_empty": 0,
                  "mcap_reindex_no_metadata": 1324 + 1324 + 529}
STORE = typestore()


def copy_bag(root: Path, name: str, dst: Path) -> Path:
    src = root / name
    out = dst / name
    shutil.copytree(src, out)
    for f in out.iterdir():
        os.chmod(f, 0o644)
    return out


def raw(path: Path) -> list[tuple[str, int, bytes]]:
    with Bag(path) as bag:
        return [(c.topic, ts, bytes(d)) for c, ts, d in bag.messages()]


def test_the_real_bags_are_all_here(realbags: Path) -> None:
    assert sorted(p.name for p in realbags.iterdir() if p.is_dir()) == sorted(ROSBAG2_COUNTS)


@pytest.mark.parametrize("name", sorted(ROSBAG2_COUNTS))
def test_every_real_bag_goes_through_info_export_reindex_and_convert(realbags: Path, name: str, tmp_path: Path) -> None:
    bag = copy_bag(realbags, name, tmp_path)
    files_before = {p.name: p.read_bytes() for p in bag.iterdir()}
    r = reindex(bag)
    want = ROSBAG2_COUNTS[name]
    assert sum(n for _, n in r.topics.values()) == want and not r.lost
    if name == "mcap_reindex_no_metadata":
        assert r.action == "metadata", "complete files without metadata.yaml: the metadata is rebuilt"
    else:
        assert r.action == "healthy" and {p.name: p.read_bytes() for p in bag.iterdir()} == files_before
    assert reindex(bag).action == "healthy"

    i = info(bag)
    assert i.messages == want and sum(t.count for t in i.topics) == want
    assert all(t.decodable for t in i.topics), "every type decodes (installed or from the bag's definitions)"
    messages = raw(bag)
    assert len(messages) == want

    with Bag(bag) as b:  # export one field of each topic (the first leaf: a string, number or array element)
        for c in b.connections:
            n = sum(1 for t, _, _ in messages if t == c.topic)
            if not n:
                continue
            first = next(d for t, _, d in messages if t == c.topic)
            field = leaves(b.decode(c, first), "")[0][0]
            for suffix in (".csv", ".npz"):
                out = tmp_path / f"export{c.topic.replace('/', '_')}{suffix}"
                assert export(bag, c.topic, [field], out) == n

    for storage in ("mcap", "sqlite3"):
        out = tmp_path / f"as-{storage}"
        counts = convert(bag, out, storage=storage)
        assert sum(counts.values()) == want
        assert raw(out) == messages, "converted byte for byte, in order"
        back = tmp_path / f"back-from-{storage}"
        convert(out, back, storage=info(bag).storage, compression="zstd")
        assert raw(back) == messages
        if storage == "mcap" and want:
            from mcap.reader import make_reader

            with next(out.glob("*.mcap")).open("rb") as fh:
                independent = [(ch.topic, m.log_time, bytes(m.data)) for _, ch, m in make_reader(fh).iter_messages()]
            assert sorted(independent, key=lambda m: m[1]) == sorted(messages, key=lambda m: m[1])


def test_reindex_never_deletes_an_original(realbags: Path, tmp_path: Path) -> None:
    bag = copy_bag(realbags, "mcap_cdr_test", tmp_path)
    mcap = bag / "cdr_test_0.mcap"
    full = mcap.read_bytes()
    mcap.write_bytes(full[: len(full) * 2 // 3])  # cut in its summary section
    with pytest.raises(BagError, match="reindex"):
        info(bag)
    r = reindex(bag)
    assert r.action == "recovered" and r.moved_aside == tmp_path / "mcap_cdr_test.damaged"
    assert (r.moved_aside / "cdr_test_0.mcap").read_bytes() == full[: len(full) * 2 // 3]
    assert sum(n for _, n in r.topics.values()) == 7, "types not installed here are kept with their definitions"
    assert info(bag).messages == 7 and all(t.decodable for t in info(bag).topics)
    # damage the new bag too: the first .damaged stays, the second gets a fresh name
    (bag / "metadata.yaml").unlink()
    new = next(bag.glob("*.mcap"))
    new.write_bytes(new.read_bytes()[:-40])
    r2 = reindex(bag)
    assert r2.moved_aside == tmp_path / "mcap_cdr_test.damaged.2" and (tmp_path / "mcap_cdr_test.damaged").is_dir()
    assert sum(n for _, n in r2.topics.values()) == 7


def test_bare_files_are_bags(realbags: Path, tmp_path: Path) -> None:
    for name, count in (("mcap_talker", 20), ("sqlite3_talker", 20), ("mcap_service_events", 10)):
        f = next(p for p in (realbags / name).iterdir() if p.suffix in (".mcap", ".db3"))
        i = info(f)
        assert i.messages == count and i.files == [f.name]
        assert reindex(f).action == "healthy", "a whole bare file is read directly"
        with Bag(f) as b:
            assert len(list(b.messages())) == count
    cut = tmp_path / "talker.mcap"
    data = (realbags / "mcap_talker" / "talker.mcap").read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(BagError, match="reindex"):
        info(cut)
    r = reindex(cut)
    assert r.path == tmp_path / "talker.recovered" and cut.read_bytes() == data[: len(data) // 2]
    assert r.action == "recovered" and not r.lost and "no message lost" in r.notes[0], "the cut is in the summary"
    assert info(r.path).messages == 20


def test_info_shows_metadata_of_a_bag_it_cannot_read(realbags: Path, tmp_path: Path) -> None:
    bag = copy_bag(realbags, "mcap_talker", tmp_path)
    meta = (bag / "metadata.yaml").read_text()
    (bag / "metadata.yaml").write_text(meta.replace("serialization_format: cdr", "serialization_format: json"))
    i = info(bag)
    assert i.messages == 20 and "metadata.yaml only" in i.note and "json" in i.render()


def test_two_part_type_names_are_understood(realbags: Path, tmp_path: Path) -> None:
    bag = copy_bag(realbags, "sqlite3_talker", tmp_path)
    meta = (bag / "metadata.yaml").read_text()
    (bag / "metadata.yaml").write_text(meta.replace("std_msgs/msg/String", "std_msgs/String"))
    with Bag(bag) as b:
        c = next(c for c in b.connections if c.topic == "/topic")
        assert b.decode(c, next(d for _, _, d in b.messages(["/topic"]))).data.startswith("Hello")


@pytest.mark.parametrize("cli", ["pliant_orchestrator.cli bag", "pliant_bag"])
def test_info_json_into_a_closed_pipe_ends_quietly(realbags: Path, cli: str) -> None:
    root = Path(__file__).resolve().parents[2]
    cmd = f"{sys.executable} -m {cli} info --json {realbags / 'mcap_wbag'} | head -1"
    p = subprocess.run(cmd, shell=True, capture_output=True, text=True, cwd=root, timeout=120, check=False)
    assert p.stdout.strip() == "{" and "Traceback" not in p.stderr


def test_the_bag_package_runs_its_commands_alone(realbags: Path, tmp_path: Path) -> None:
    """`python -m pliant_bag` (the bag package without the orchestrator) gives what
    `scripts/pliant bag` gives; plot, which needs the tasks' reports, is only there."""
    def run(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True, timeout=120,
                              check=False)

    alone = run("pliant_bag", "info", "--json", str(realbags / "sqlite3_talker"))
    full = run("pliant_orchestrator.cli", "bag", "info", "--json", str(realbags / "sqlite3_talker"))
    assert alone.returncode == 0 and alone.stdout == full.stdout, alone.stderr
    out = tmp_path / "talker.csv"
    assert run("pliant_bag", "export", str(realbags / "mcap_talker"), "/topic", "--out", str(out)).returncode == 0
    assert out.read_text().count("Hello, world!") == 10
    missing = run("pliant_bag", "info", str(tmp_path / "nothing"))
    assert missing.returncode == 2 and "no bag at" in missing.stderr and "Traceback" not in missing.stderr
    plot = run("pliant_bag", "plot", str(realbags / "mcap_talker"))
    assert plot.returncode == 2 and "invalid choice: 'plot'" in plot.stderr
    assert "scripts/pliant bag" in run("pliant_bag", "--help").stdout
    assert "plot" in run("pliant_orchestrator.cli", "bag", "--help").stdout


def test_scripts_pliant_takes_paths_relative_to_where_it_runs(realbags: Path, tmp_path: Path) -> None:
    """`scripts/pliant bag info mybag` from the user's own folder reads ./mybag (the script
    used to cd to the project first, so every relative path missed)."""
    venv = Path(sys.prefix)
    if not (venv / ".pliant-setup").is_file():
        pytest.skip("runs only inside the environment scripts/pliant set up (its hash stamp is missing)")
    copy_bag(realbags, "mcap_talker", tmp_path)
    root = Path(__file__).resolve().parents[2]
    p = subprocess.run([str(root / "scripts" / "pliant"), "bag", "info", "mcap_talker"], cwd=tmp_path,
                       env=dict(os.environ, PLIANT_VENV=str(venv)), capture_output=True, text=True,
                       timeout=120, check=False)
    assert p.returncode == 0, p.stdout + p.stderr
    assert "messages:  20" in p.stdout
    p = subprocess.run([str(root / "scripts" / "pliant"), "bag", "export", "mcap_talker", "/topic",
                        "--out", "topic.csv"], cwd=tmp_path, env=dict(os.environ, PLIANT_VENV=str(venv)),
                       capture_output=True, text=True, timeout=120, check=False)
    assert p.returncode == 0, p.stdout + p.stderr
    assert (tmp_path / "topic.csv").read_text().count("Hello, world!") == 10


def point(k: int, pad: int) -> bytes:
    t = STORE.types
    return bytes(STORE.serialize_cdr(t["geometry_msgs/msg/PointStamped"](
        header=t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=k, nanosec=0), frame_id="x" * pad),
        point=t["geometry_msgs/msg/Point"](x=float(k), y=0.0, z=0.0)), "geometry_msgs/msg/PointStamped"))


def write_sample(realbags: Path, path: Path, storage: str, n: int, pad: int) -> list[tuple[str, int, bytes]]:
    """``n`` messages on two topics, one of a type not installed here (from mcap_cdr_test)."""
    with Bag(realbags / "mcap_cdr_test") as src:
        conn = next(c for c in src.connections if c.topic == "/test_topic")
        foreign = [bytes(d) for _, _, d in src.messages(["/test_topic"])]
        defs = src.definitions()
    w = BagWriter(path, storage=storage, custom={"pliant.scenario": "property"})
    w.add("/p", "geometry_msgs/msg/PointStamped")
    assert w.add("/basic", conn.msgtype, msgdef=defs[conn.msgtype][1], rihs01=conn.digest)
    out = []
    for k in range(n):
        topic, data = ("/basic", foreign[k % len(foreign)]) if k % 7 == 3 else ("/p", point(k, pad))
        w.write(topic, 1_000 + k, data)
        out.append((topic, 1_000 + k, data))
    w.close()
    return out


def test_recovery_of_a_truncated_mcap_keeps_a_prefix_and_invents_nothing(realbags: Path, tmp_path: Path) -> None:
    original = write_sample(realbags, tmp_path / "orig", "mcap", 6000, 900)  # about 6 MB: 5 to 6 chunks of 1 MiB
    data = (tmp_path / "orig" / "orig.mcap").read_bytes()
    rng = random.Random(14)
    offsets = sorted(rng.randrange(len(data) // 20, len(data)) for _ in range(20))
    recovered = []
    for k, off in enumerate(offsets):
        bag = tmp_path / f"cut{k}"
        bag.mkdir()
        (bag / "orig.mcap").write_bytes(data[:off])
        shutil.copy(tmp_path / "orig" / "metadata.yaml", bag)  # a truncated file whose metadata survived
        try:
            r = reindex(bag)
        except BagError as exc:  # not one complete chunk: nothing to recover, the file is left alone
            assert "nothing could be read" in str(exc) and (bag / "orig.mcap").read_bytes() == data[:off]
            recovered.append(0)
            continue
        got = raw(bag)
        assert got == original[: len(got)], f"cut at {off}: the recovered messages are the first {len(got)}"
        assert r.topics.get("/basic", ("", 0))[1] == sum(1 for t, _, _ in got if t == "/basic")
        recovered.append(len(got))
        assert info(bag).custom["pliant.scenario"] == "property"
    assert recovered == sorted(recovered), "a longer file never recovers fewer messages"
    assert recovered[-1] > 0 and recovered[0] < len(original)


@pytest.mark.parametrize("seed", range(3))
def test_recovery_of_a_corrupted_sqlite_page_keeps_every_readable_row(realbags: Path, tmp_path: Path,
                                                                       seed: int) -> None:
    original = write_sample(realbags, tmp_path / "orig", "sqlite3", 4000, 150)
    db = tmp_path / "orig" / "orig.db3"
    page = sqlite3.connect(db).execute("PRAGMA page_size").fetchone()[0]
    data = bytearray(db.read_bytes())
    pages = len(data) // page
    rng = random.Random(seed)
    bad = rng.randrange(pages // 3, pages * 9 // 10)
    data[bad * page:(bad + 1) * page] = bytes(rng.randrange(256) for _ in range(page))
    bag = tmp_path / "bad"
    bag.mkdir()
    (bag / "bad.db3").write_bytes(bytes(data))
    meta = yaml.safe_load((tmp_path / "orig" / "metadata.yaml").read_text())
    meta["rosbag2_bagfile_information"]["relative_file_paths"] = ["bad.db3"]
    (bag / "metadata.yaml").write_text(yaml.safe_dump(meta))
    r = reindex(bag)
    got = raw(bag)
    it = iter(original)
    assert all(m in it for m in got), "every recovered row equals an original one, in order"
    assert len(got) >= 0.8 * len(original), f"one bad page loses only its rows: {len(got)} of {len(original)}"
    if len(got) < len(original):
        assert r.lost and "unreadable" in " ".join(r.lost)
    assert (tmp_path / "bad.damaged" / "bad.db3").read_bytes() == bytes(data)


def test_convert_refuses_an_existing_output_and_filters_topics(tmp_path: Path, realbag: Callable[[str], Path]) -> None:
    out = tmp_path / "out"
    counts = convert(realbag("mcap_talker"), out, storage="sqlite3", topics=["/topic"])
    assert counts == {"/topic": 10}
    with pytest.raises(BagError, match="exists"):
        convert(realbag("mcap_talker"), out)
    with pytest.raises(BagError, match="ghost"):
        convert(realbag("mcap_talker"), tmp_path / "o2", topics=["/ghost"])


def test_reindex_of_an_unreadable_database_leaves_it_alone(tmp_path: Path) -> None:
    bag = tmp_path / "junk"
    bag.mkdir()
    (bag / "junk_0.db3").write_bytes(b"this is no database" * 300)
    with pytest.raises(BagError, match=r"nothing could be read.*left as it was"):
        reindex(bag)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["junk"] and (bag / "junk_0.db3").stat().st_size == 5700


def test_commands_with_junk_after_their_last_field_are_read_and_exported(tmp_path: Path) -> None:
    """Bags recorded before the finger controllers cut their commands to length (8 junk bytes
    after the last field, which every ROS 2 reader ignores) export; a message whose fields end
    short still fails with rosbags' own error."""
    t = STORE.types
    msg = t["sensor_msgs/msg/JointState"](
        header=t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](sec=4, nanosec=0), frame_id="world"),
        name=["finger_3/x", "finger_3/y"], position=np.array([0.25, -0.5]), velocity=np.zeros(0), effort=np.zeros(0))
    exact = bytes(STORE.serialize_cdr(msg, "sensor_msgs/msg/JointState"))
    path = tmp_path / "old_commands"
    w = BagWriter(path, storage="mcap")
    w.add("/fingers/command", "sensor_msgs/msg/JointState")
    for k in range(3):
        w.write("/fingers/command", 1_000 + k, exact + b"\xa6\x01\x00\x00\xab\x01\x00\x00")
    w.close()
    with pytest.raises(Exception, match="size mismatch"):  # rosbags alone refuses them
        STORE.deserialize_cdr(raw(path)[0][2], "sensor_msgs/msg/JointState")
    with Bag(path) as bag:
        conn = bag.connections[0]
        got = [bag.decode(conn, d) for _, _, d in bag.messages()]
    assert [list(m.position) for m in got] == [[0.25, -0.5]] * 3 and got[0].name == ["finger_3/x", "finger_3/y"]
    assert raw(path)[0][2].endswith(b"\xab\x01\x00\x00"), "the bag itself is left as recorded"
    out = tmp_path / "cmd.csv"
    assert export(path, "/fingers/command", ["position"], out) == 3
    from pliant_bag.reader import deserialize
    with pytest.raises(Exception, match="Could not deserialize"):
        deserialize(STORE, exact[:-12], "sensor_msgs/msg/JointState")
