"""Bad variants of a message, for the fuzzer: each one genuine message with one thing wrong.

A message is handled as plain data (:func:`pliant_nodes.conversions.to_plain`): dicts of
fields, lists, floats, ints and strings. :func:`variants` walks a genuine sample and derives,
field by field, what a faulty or hostile publisher could send that the type still allows:

- a float: NaN, +inf, -inf, +1e300, -1e300;
- a list of floats: the same in its first and in one random element, the list empty, one
  element longer and one shorter;
- a list of messages (poses, points): empty, the last one repeated, and the variants of the
  first element's fields;
- a time (``sec``/``nanosec``): zero, negative, far in the future (+1e6 s), 10 s backwards,
  nanoseconds out of range;
- ``frame_id``: a frame no contract names; a list of strings (joint names): empty, the first
  name twice, an unknown name in place of the first.

Integers other than a time's are left alone (a value out of the type's range cannot be sent).
Pure Python, deterministic for a given ``rng``.
"""

from __future__ import annotations

import copy
import math
import random
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

from pliant_core.errors import ConfigError
from pliant_core.params import Param

BAD_FLOATS: tuple[tuple[str, float], ...] = (
    ("nan", math.nan), ("+inf", math.inf), ("-inf", -math.inf), ("+1e300", 1e300), ("-1e300", -1e300),
)
WRONG_FRAME = "pliant_fuzz_wrong_frame"
UNKNOWN_NAME = "pliant_fuzz_unknown"
FUTURE_S = 1_000_000
BACKWARDS_S = 10

Path = tuple[str | int, ...]

FUZZ_PARAMS: dict[str, Param] = {
    "topics": Param("", "what to fuzz: comma-separated NAME=TOPIC_ID pairs (a resolved topic name and its "
                    "contract id, which gives type and QoS); the orchestrator fills it in"),
    "seed": Param(0, "seed of the random choices (which element of a list goes bad)", 0, 2**31 - 1),
    "gap_s": Param(0.02, "wall time between two bad messages, s", 0.001, 10.0),
    "start_after_s": Param(1.0, "wall time after a genuine sample of every topic arrived (or wait_s ran out) "
                           "before the first bad message, s", 0.0, 600.0),
    "wait_s": Param(20.0, "longest wait for genuine samples, s; a topic without one is fuzzed from its "
                    "default message", 0.0, 600.0),
    "match_s": Param(3.0, "longest wait for a subscriber to match each topic's publisher, s", 0.0, 60.0),
    "per_topic": Param(0, "at most this many variants per topic, a seeded choice (0 = every one)", 0, 100000),
}


@dataclass(frozen=True)
class Variant:
    """``what`` says which field is wrong and how (``position[0]=nan``); ``data`` is the message."""

    what: str
    data: Any
    path: Path = ()

    @property
    def stamp(self) -> bool:
        """Whether the variant's fault is its time (so it must not be restamped)."""
        return "stamp" in self.path or "clock" in self.path


def _where(path: Path) -> str:
    out = ""
    for p in path:
        out += f"[{p}]" if isinstance(p, int) else (f".{p}" if out else p)
    return out or "(message)"


def _set(root: Any, path: Path, value: Any) -> Any:
    out = copy.deepcopy(root)
    if not path:
        return value
    node = out
    for p in path[:-1]:
        node = node[p]
    node[path[-1]] = value
    return out


def _is_time(value: Any) -> bool:
    return isinstance(value, dict) and set(value) == {"sec", "nanosec"}


def _is_float_list(value: Any) -> bool:
    return isinstance(value, list) and bool(value) and all(isinstance(v, float) for v in value)


def _mutations(value: Any, key: str | int | None, rng: random.Random) -> Iterator[tuple[str, Any]]:
    """(how, replacement) for one value of the sample; ``how`` follows the field's name."""
    if _is_time(value):
        sec = int(value["sec"])
        yield " zero", {"sec": 0, "nanosec": 0}
        yield " negative", {"sec": -5, "nanosec": 0}
        yield " far future", {"sec": sec + FUTURE_S, "nanosec": int(value["nanosec"])}
        yield f" {BACKWARDS_S} s backwards", {"sec": max(sec - BACKWARDS_S, 0), "nanosec": int(value["nanosec"])}
        yield " nanosec out of range", {"sec": sec, "nanosec": 1_500_000_000}
        return
    if isinstance(value, bool) or isinstance(value, int):
        return
    if isinstance(value, float):
        for how, bad in BAD_FLOATS:
            yield f"={how}", bad
        return
    if isinstance(value, str):
        if key == "frame_id":
            yield "=wrong frame", WRONG_FRAME
        return
    if isinstance(value, list):
        if _is_float_list(value):
            picks = sorted({0, rng.randrange(len(value))})
            for i in picks:
                for how, bad in BAD_FLOATS:
                    v = list(value)
                    v[i] = bad
                    yield f"[{i}]={how}", v
            yield " empty", []
            yield " one longer", [*value, value[-1]]
            yield " one shorter", value[:-1]
            return
        if value and all(isinstance(v, str) for v in value):
            yield " empty", []
            yield " first name twice", [value[0], *value]
            yield " unknown name", [UNKNOWN_NAME, *value[1:]]
            return
        if value and all(isinstance(v, dict) for v in value):
            yield " empty", []
            yield " last repeated", [*value, copy.deepcopy(value[-1])]
            return
        return


def variants(sample: Any, rng: random.Random, limit: int | None = None) -> list[Variant]:
    """Every bad variant of ``sample`` (see the module text).

    With ``limit``, a seeded choice of that many of them, in their order of discovery.
    """
    out: list[Variant] = []

    def walk(value: Any, path: Path) -> None:
        for how, bad in _mutations(value, path[-1] if path else None, rng):
            out.append(Variant(f"{_where(path)}{how}", _set(sample, path, bad), path))
        if _is_time(value):
            return
        if isinstance(value, dict):
            for k, v in value.items():
                walk(v, (*path, k))
        elif isinstance(value, list) and value and all(isinstance(v, dict) for v in value):
            walk(value[0], (*path, 0))

    walk(sample, ())
    if limit is not None and len(out) > limit:
        keep = sorted(rng.sample(range(len(out)), limit))
        out = [out[i] for i in keep]
    return out


def shift_stamp(data: Any, dt: float) -> Any:
    """``data`` with its header's stamp ``dt`` seconds later.

    A sample kept for a while is sent as if fresh, so that only the variant's own fault is
    wrong with it.
    """
    stamp = data.get("header", {}).get("stamp") if isinstance(data, dict) else None
    if stamp is None or not _is_time(stamp) or dt <= 0:
        return data
    ns = int(stamp["sec"]) * 1_000_000_000 + int(stamp["nanosec"]) + int(dt * 1e9)
    out = copy.deepcopy(data)
    out["header"]["stamp"] = {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}
    return out


def parse_targets(text: str) -> list[tuple[str, str]]:
    """``NAME=TOPIC_ID,…`` → [(name, topic id)]; ConfigError naming a malformed entry."""
    out = []
    for item in (t.strip() for t in text.split(",")):
        if not item:
            continue
        name, sep, topic_id = item.partition("=")
        if not sep or not name.startswith("/") or not topic_id:
            raise ConfigError(f"topics: {item!r} is not NAME=TOPIC_ID with an absolute NAME (e.g. "
                             "/needle/command=needle_command)")
        out.append((name, topic_id))
    return out
