"""Message types for bags: the installed ones (Jazzy's standard set and ``msg_definitions/``)
plus, per bag, the definitions the bag carries itself (MCAP schemas, the sqlite3
``message_definitions`` table), so that a bag of types not installed here still decodes.

rosbag2 stores a definition as ``ros2msg`` text: the type's own ``.msg`` text, then each
dependency after a line of ``=`` and ``MSG: pkg/msg/Name``. A service-event topic
(``pkg/srv/Name_Event``) carries the service's ``.srv`` text (request ``---`` response); its
event type is built from it as rosidl builds it: ``service_msgs/msg/ServiceEventInfo info``,
``Name_Request[<=1] request``, ``Name_Response[<=1] response``.
"""

from __future__ import annotations

import re
from collections.abc import Mapping
from functools import lru_cache
from pathlib import Path
from typing import Any

from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore

from pliant_bag.errors import BagError

MSG_ROOT = Path(__file__).resolve().parents[3] / "msg_definitions"


def normalize_type(name: str) -> str:
    """``std_msgs/String`` → ``std_msgs/msg/String`` (ROS 1 style and old rosbag2 names);
    three-part names are returned unchanged."""
    parts = name.strip().split("/")
    if len(parts) == 2 and all(parts):
        return f"{parts[0]}/msg/{parts[1]}"
    return name.strip()


def installed_store() -> Typestore:
    """A new typestore of the installed types (callers may register more into it)."""
    store = get_typestore(Stores.ROS2_JAZZY)
    for msg in sorted(MSG_ROOT.glob("*.msg")) if MSG_ROOT.is_dir() else []:
        store.register(get_types_from_msg(msg.read_text(encoding="utf-8"), f"pliant_msgs/msg/{msg.stem}"))
    return store


@lru_cache(maxsize=1)
def typestore() -> Typestore:
    """The installed types, shared (never register bag types into it: see :func:`bag_store`)."""
    return installed_store()


_SECTION = re.compile(r"^=+\s*$", re.MULTILINE)


def split_definition(msgtype: str, text: str) -> dict[str, str]:
    """``ros2msg`` text → {type name: its own .msg text} (the type first, then dependencies)."""
    sections = _SECTION.split(text)
    out = {msgtype: sections[0]}
    for sec in sections[1:]:
        body = sec.lstrip("\n")
        head, _, rest = body.partition("\n")
        m = re.fullmatch(r"MSG:\s*(\S+)\s*", head)
        if not m:
            continue
        out[normalize_type(m.group(1))] = rest
    return out


def _event_types(event: str, srv_text: str) -> dict[str, str]:
    """The _Request, _Response and _Event .msg texts of a service-event type from its .srv."""
    base = event[: -len("_Event")]
    halves = re.split(r"^---\s*$", srv_text, maxsplit=1, flags=re.MULTILINE)
    if len(halves) != 2:
        raise BagError(f"{event}: the stored definition is not a service (.srv needs request --- response)")
    short = base.rsplit("/", 1)[1]
    return {f"{base}_Request": halves[0], f"{base}_Response": halves[1],
            event: (f"service_msgs/msg/ServiceEventInfo info\n{short}_Request[<=1] request\n"
                    f"{short}_Response[<=1] response\n")}


def _rename(node: Any, names: dict[str, str]) -> Any:
    if isinstance(node, str):
        return names.get(node, node)
    if isinstance(node, tuple):
        return tuple(_rename(x, names) for x in node)
    if isinstance(node, list):
        return [_rename(x, names) for x in node]
    return node


def _parse(body: str, name: str) -> dict[str, Any]:
    """rosbags' .msg parser places every type under ``pkg/msg/``; a service's types
    (``pkg/srv/Name_Request`` …) are parsed there and moved back to ``pkg/srv/``."""
    pkg, kind, short = name.split("/")
    if kind == "msg":
        return dict(get_types_from_msg(body, name))
    parsed = get_types_from_msg(body, f"{pkg}/msg/{short}")
    base = short.rsplit("_", 1)[0]
    names = {f"{pkg}/msg/{base}_{part}": f"{pkg}/{kind}/{base}_{part}" for part in ("Request", "Response", "Event")}
    return {names.get(k, k): _rename(v, names) for k, v in parsed.items()}


def register_definitions(store: Typestore, definitions: Mapping[str, tuple[str, str]]) -> dict[str, str]:
    """Register every type in ``definitions`` ({type: (format, text)}) that ``store`` lacks.
    Returns {type: why} for the types it could not build (no or unreadable definition)."""
    failed: dict[str, str] = {}
    for msgtype, (fmt, text) in definitions.items():
        msgtype = normalize_type(msgtype)
        if msgtype in store.fielddefs:
            continue
        if fmt not in ("ros2msg", "msg", "MSG") or not text.strip():
            failed[msgtype] = f"the bag stores no usable definition (format {fmt or 'none'!r})"
            continue
        try:
            parts = split_definition(msgtype, text)
            if msgtype.endswith("_Event") and "/srv/" in msgtype and re.search(r"^---\s*$", parts[msgtype],
                                                                              re.MULTILINE):
                parts.update(_event_types(msgtype, parts.pop(msgtype)))
            for name, body in parts.items():
                if name not in store.fielddefs:
                    store.register(_parse(body, name))
            if msgtype not in store.fielddefs:
                failed[msgtype] = "its definition does not define it"
        except Exception as exc:  # the msg parser raises its own errors for bad text
            failed[msgtype] = f"its stored definition does not parse: {str(exc).splitlines()[0][:120]}"
    return failed


def bag_store(definitions: Mapping[str, tuple[str, str]]) -> tuple[Typestore, dict[str, str]]:
    """The installed types plus the bag's own definitions; and the types still unknown (why)."""
    store = installed_store()
    return store, register_definitions(store, definitions)
