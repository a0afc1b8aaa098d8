"""Parameter tables resolve to read-only values of each parameter's own type."""

from __future__ import annotations

import pytest

from pliant_core.errors import ConfigError
from pliant_core.params import Param, Values, resolve_table

TABLE = {
    "rate_hz": Param(40.0, "sampling rate, Hz", 0.1, 1000.0),
    "count": Param(3, "how many", 1, 10),
    "mode": Param("fast", "how", choices=("fast", "slow")),
    "goal": Param([0.0, 1.0], "where, m"),
}


def test_values_are_typed_and_read_by_attribute_or_name() -> None:
    p = resolve_table(TABLE, {"rate_hz": 50, "mode": "slow"}, "thing")
    assert isinstance(p, Values)
    assert p.rate_hz == 50.0 and type(p.rate_hz) is float  # an integer given for a float parameter
    assert p["count"] == p.count == 3 and p.mode == "slow" and p.goal == [0.0, 1.0]
    assert dict(p) == {"rate_hz": 50.0, "count": 3, "mode": "slow", "goal": [0.0, 1.0]}
    assert p == dict(p) and {**p, "count": 4}["count"] == 4
    assert p.with_values({"count": 5}).count == 5 and p.count == 3


def test_values_are_read_only_and_name_what_is_known() -> None:
    p = resolve_table(TABLE, {}, "thing")
    with pytest.raises(AttributeError, match="read-only"):
        p.rate_hz = 1.0
    with pytest.raises(TypeError, match="does not support item assignment"):
        p["rate_hz"] = 1.0
    with pytest.raises(AttributeError, match="no parameter 'rate'; known: rate_hz, count, mode, goal"):
        _ = p.rate
    # A list value is the run's own: changing it leaves the table's default alone.
    p.goal.append(2.0)
    assert TABLE["goal"].default == [0.0, 1.0] and resolve_table(TABLE, {}, "thing").goal == [0.0, 1.0]


def test_bad_values_are_refused_naming_the_parameter() -> None:
    with pytest.raises(ConfigError, match=r"rate_hz = 0.0 is outside its range \[0.1, 1000\]"):
        resolve_table(TABLE, {"rate_hz": 0.0}, "thing")
    with pytest.raises(ConfigError, match="unknown thing parameter"):
        resolve_table(TABLE, {"rte_hz": 1.0}, "thing")
