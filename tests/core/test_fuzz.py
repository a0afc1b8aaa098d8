"""The fuzzer's variants: each a genuine message with exactly one thing wrong, seeded."""

from __future__ import annotations

import copy
import math
import random
from typing import Any

import pytest

from pliant_core.errors import ConfigError
from pliant_core.fuzz import UNKNOWN_NAME, WRONG_FRAME, parse_targets, shift_stamp, variants

JOINTS = {"header": {"stamp": {"sec": 12, "nanosec": 500}, "frame_id": "world"},
          "name": ["insertion", "rotation"], "position": [0.01, 0.2], "velocity": [0.005, 0.0], "effort": []}
_Q = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}
POSES = {"header": {"stamp": {"sec": 3, "nanosec": 0}, "frame_id": "world"},
         "poses": [{"position": {"x": 0.1, "y": 0.0, "z": 0.0}, "orientation": dict(_Q)},
                   {"position": {"x": 0.0, "y": 0.1, "z": 0.0}, "orientation": dict(_Q)}]}


def _differences(a: Any, b: Any, path: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Paths where a and b differ (NaN differs from everything, itself included)."""
    if isinstance(a, dict) and isinstance(b, dict) and a.keys() == b.keys():
        return [d for k in a for d in _differences(a[k], b[k], (*path, k))]
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b) and not all(isinstance(v, float) for v in a):
        return [d for i, (x, y) in enumerate(zip(a, b, strict=True)) for d in _differences(x, y, (*path, i))]
    same = a == b and not (isinstance(b, float) and math.isnan(b)) and not (
        isinstance(b, list) and any(isinstance(v, float) and math.isnan(v) for v in b))
    return [] if same else [path]


def test_every_variant_is_the_sample_with_one_field_wrong() -> None:
    before = copy.deepcopy(JOINTS)
    vs = variants(JOINTS, random.Random(0))
    assert JOINTS == before, "the sample itself is never changed"
    assert len({v.what for v in vs}) == len(vs), "each variant named once"
    for v in vs:
        diff = _differences(JOINTS, v.data)
        assert diff and all(d[:len(v.path)] == v.path for d in diff), f"{v.what}: differs at {diff}, says {v.path}"
    what = {v.what for v in vs}
    for expected in ("position[0]=nan", "position[0]=+inf", "position[0]=-1e300", "velocity empty",
                     "position one longer", "position one shorter", "name empty", "name first name twice",
                     "name unknown name", "header.stamp negative", "header.stamp zero", "header.stamp far future",
                     "header.stamp 10 s backwards", "header.stamp nanosec out of range", "header.frame_id=wrong frame"):
        assert expected in what, expected
    assert not any(v.what.startswith("effort") and "[" in v.what for v in vs), "an empty list has no element to spoil"
    by = {v.what: v.data for v in vs}
    assert by["name unknown name"]["name"] == [UNKNOWN_NAME, "rotation"]
    assert by["header.frame_id=wrong frame"]["header"]["frame_id"] == WRONG_FRAME
    assert by["header.stamp far future"]["header"]["stamp"]["sec"] == 12 + 1_000_000
    assert [v.stamp for v in vs if v.what.startswith("header.stamp")] == [True] * 5


def test_lists_of_messages_are_emptied_repeated_and_their_first_element_spoiled() -> None:
    vs = {v.what: v for v in variants(POSES, random.Random(1))}
    assert vs["poses empty"].data["poses"] == []
    assert len(vs["poses last repeated"].data["poses"]) == 3
    assert math.isnan(vs["poses[0].position.x=nan"].data["poses"][0]["position"]["x"])
    assert "poses[0].orientation.w=+1e300" in vs
    assert not any(w.startswith("poses[1]") for w in vs), "only the first element is walked"


def test_variants_are_seeded_and_limited() -> None:
    long = {"data": [float(i) for i in range(50)]}
    a = [v.what for v in variants(long, random.Random(5))]
    assert a == [v.what for v in variants(long, random.Random(5))]
    assert any(w.startswith("data[0]=") for w in a) and len({w.split("]")[0] for w in a if "]" in w}) == 2
    limited = variants(JOINTS, random.Random(3), limit=7)
    assert len(limited) == 7 and [v.what for v in limited] == [v.what for v in variants(JOINTS, random.Random(3), 7)]


def test_a_sample_without_floats_lists_or_stamps_gives_nothing() -> None:
    assert variants({"level": 0, "name": "x", "values": []}, random.Random(0)) == []


def test_shift_stamp_moves_only_the_header_stamp() -> None:
    out = shift_stamp(JOINTS, 2.5)
    assert out["header"]["stamp"] == {"sec": 14, "nanosec": 500_000_500}
    assert JOINTS["header"]["stamp"] == {"sec": 12, "nanosec": 500}
    assert shift_stamp({"clock": {"sec": 1, "nanosec": 0}}, 5.0) == {"clock": {"sec": 1, "nanosec": 0}}


def test_parse_targets_names_a_malformed_entry() -> None:
    assert parse_targets(" /a/b=x_y, /c=z ,") == [("/a/b", "x_y"), ("/c", "z")]
    for bad in ("a/b=x", "/a/b", "/a/b="):
        with pytest.raises(ConfigError, match=r"topics: .* is not NAME=TOPIC_ID"):
            parse_targets(bad)
