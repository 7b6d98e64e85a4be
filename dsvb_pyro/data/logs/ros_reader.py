"""ROS 1 and ROS 2 bags and MCAP files as topics (``data.logs.readers``), through ``rosbags``.

A topic is a ROS topic, its time the message header's stamp where it has one (else the log time), its
fields the message's attributes: nested fields by dots, an element of an array of numbers or of messages
by an index (``transforms[0].transform.translation.x``), several numbers by a slice in the last part.
A field that holds text or messages where numbers are asked, and an error of the bag's own while it is
read, give one line naming the file, the topic and the field.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..schema import DataError
from .log_reader import LogReader, TopicInfo, TreeLayout, element_indices
from .sources import FieldPath


def _ros_fields(msg) -> list[str]:
    return [n for n in getattr(msg, "__dataclass_fields__", {}) if n != "__msgtype__"]


def _is_message(value) -> bool:
    return hasattr(value, "__dataclass_fields__")


def _numbers(value, path: FieldPath, where: str) -> np.ndarray:
    """A field's value as float64 numbers [n], or one line naming what it holds instead."""
    if _is_message(value):
        raise DataError(
            f"{where}: field {path.text!r} is a message ({getattr(value, '__msgtype__', 'message')}), not a number; "
            f"its fields are: {', '.join(_ros_fields(value))}"
        )
    if isinstance(value, (str, bytes)):
        raise DataError(f"{where}: field {path.text!r} holds text ({value!r}), not a number")
    items = list(value) if isinstance(value, (list, tuple)) else None
    if items and _is_message(items[0]):
        raise DataError(
            f"{where}: field {path.text!r} holds {len(items)} messages "
            f"({getattr(items[0], '__msgtype__', 'message')}); name a field of one, e.g. "
            f"{path.text}[0].{_ros_fields(items[0])[0]}"
        )
    if items and isinstance(items[0], (str, bytes)):
        raise DataError(f"{where}: field {path.text!r} holds text ({len(items)} strings), not numbers")
    try:
        return np.asarray(value, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise DataError(f"{where}: field {path.text!r} holds {type(value).__name__} values, not numbers") from None


def _ros_value(msg, path: FieldPath, where: str):
    """The value (a scalar or a 1-D array) at `path` in one message; the columns an index selects.

    An index inside the path picks one message of an array of messages
    (``transforms[0].transform.translation.x``); the last part's index picks numbers."""
    cur = msg
    for depth, (name, ix) in enumerate(path.parts):
        if not hasattr(cur, name) or name.startswith("_"):
            shown = ".".join(n for n, _ in path.parts[:depth]) or "the message"
            raise DataError(
                f"{where}: field {path.text!r}: {shown} has no {name!r}; its fields are: "
                f"{', '.join(_ros_fields(cur)) or '(none: a plain value)'}"
            )
        cur = getattr(cur, name)
        if ix is None:
            continue
        if _is_message(cur):
            raise DataError(f"{where}: field {path.text!r}: {name!r} is a message, not an array to index")
        if depth == len(path.parts) - 1:
            arr = _numbers(cur, path, where)
            return arr, element_indices(ix, len(arr), f"{where}: field {path.text!r}")
        items = list(cur)
        chosen = element_indices(ix, len(items), f"{where}: field {path.text!r}")
        if len(chosen) != 1:
            raise DataError(f"{where}: field {path.text!r}: a slice [{ix}] is only possible in the last part")
        cur = items[chosen[0]]
    return _numbers(cur, path, where), None


def message_types(msg_dir: Path) -> dict:
    """The message definitions of every ``.msg`` file under `msg_dir`, for a typestore: a file ``Tip.msg`` in the
    folder ``lab_msgs/msg`` (or ``lab_msgs``) defines the type ``lab_msgs/msg/Tip``. A DataError names a file
    that does not parse."""
    from rosbags.typesys import get_types_from_msg

    msg_dir = Path(msg_dir)
    if not msg_dir.is_dir():
        raise DataError(f"--msg-dir {str(msg_dir)!r} is not a folder of .msg files")
    types = {}
    files = sorted(msg_dir.rglob("*.msg"))
    if not files:
        raise DataError(f"--msg-dir {str(msg_dir)!r} holds no .msg file (looked in its subfolders too)")
    for f in files:
        parts = f.relative_to(msg_dir).with_suffix("").parts
        package = parts[-3] if len(parts) >= 3 and parts[-2] == "msg" else (parts[-2] if len(parts) >= 2 else None)
        if package is None:
            raise DataError(
                f"{f}: a message definition names its package by its folder: put it at PACKAGE/msg/{f.name} "
                "under --msg-dir"
            )
        try:
            types.update(get_types_from_msg(f.read_text(), f"{package}/msg/{f.stem}"))
        except Exception as exc:  # noqa: BLE001 - rosbags' parser raises its own errors
            raise DataError(f"{f}: not a message definition rosbags can read ({type(exc).__name__}: {exc})") from None
    return types


def _service_event(connection) -> bool:
    """A ROS 2 service's introspection topic (``/add/_service_event`` of type ``pkg/srv/Add_Event``)."""
    parts = str(connection.msgtype).split("/")
    return (len(parts) == 3 and parts[1] == "srv") or str(connection.topic).endswith("/_service_event")


class RosReader(LogReader):
    def __init__(self, path: Path, msg_dir: Path | None = None):
        super().__init__(path)
        from rosbags.highlevel import AnyReader
        from rosbags.typesys import Stores, get_typestore

        store = get_typestore(Stores.ROS2_HUMBLE)
        if msg_dir is not None:  # a lab's own messages, where the bag carries no definition of them
            store.register(message_types(msg_dir))
        self._msg_dir = msg_dir
        self.skipped: list = []  # the service-event connections, left out
        try:  # a .bag file is ROS 1; a folder, an .mcap or a .db3 file ROS 2
            self._reader = AnyReader([self.path], default_typestore=store)
            for sub in self._reader.readers:
                sub.open = self._without_service_events(sub)
            self._reader.open()
        except Exception as exc:  # noqa: BLE001 - rosbags raises its own errors for unreadable bags
            self.close()
            raise DataError(
                f"{self.path}: not a readable ROS bag or MCAP file ({type(exc).__name__}: "
                f"{' '.join(str(exc).split())[:160]})"
            ) from None

    def _without_service_events(self, sub):
        """`sub`'s open, then its service-event connections set aside: their types (``pkg/srv/Name_Event``) are no
        messages a typestore reads, and would refuse the whole file, its ordinary topics included."""
        opened = sub.open

        def open_then_skip():
            opened()
            conns = sub.connections  # the reader's own list (a property of some readers): changed in place
            self.skipped += [c for c in conns if _service_event(c)]
            conns[:] = [c for c in conns if not _service_event(c)]

        return open_then_skip

    @property
    def notes(self) -> list[str]:
        if not self.skipped:
            return []
        names = sorted({f"{c.topic} ({c.msgtype})" for c in self.skipped})
        return [f"{self.path.name}: skipped the service events of {', '.join(names)}: convert reads message topics"]

    def topics(self) -> dict[str, TopicInfo]:
        return {name: TopicInfo(t.msgtype or "?", int(t.msgcount)) for name, t in self._reader.topics.items()}

    def read(self, topic, fields, time="auto", layout=None):
        if layout is not None and layout != TreeLayout():
            raise DataError(
                f"{self.path}: --time-column, --transpose and --sample-time lay out HDF5 and MATLAB files; a bag's "
                "messages carry their own stamps"
            )
        events = {c.topic: c.msgtype for c in self.skipped}
        if topic in events:
            raise DataError(
                f"{self.path}, topic {topic!r} ({events[topic]}): a service's events, which convert does not read; "
                "record the values on a message topic"
            )
        info = self._topic(topic)
        where = f"{self.path}, topic {topic!r} ({info.type})"
        conns = [c for c in self._reader.connections if c.topic == topic]
        times, rows, labels = [], [], None
        for conn, stamp, raw in self._messages(conns, where):
            try:
                msg = self._reader.deserialize(raw, conn.msgtype)
            except KeyError as exc:  # a type neither the bag defines nor the typestore knows
                given = f" (--msg-dir {self._msg_dir} defines no such message)" if self._msg_dir else ""
                raise DataError(
                    f"{where}: the bag holds no definition of message type {exc.args[0]!r}, and it is not a standard "
                    f"ROS 2 type{given}; give --msg-dir FOLDER holding {exc.args[0]}.msg (PACKAGE/msg/NAME.msg)"
                ) from None
            except Exception as exc:  # noqa: BLE001
                raise DataError(f"{where}: a message cannot be decoded ({type(exc).__name__}: {exc})") from None
            header = getattr(msg, "header", None)
            t = stamp * 1e-9
            if time in ("auto", "header") and header is not None and hasattr(header, "stamp"):
                ht = header.stamp.sec + header.stamp.nanosec * 1e-9
                if ht > 0 or time == "header":
                    t = ht
            elif time == "header":
                raise DataError(f"{where}: --time header, but its messages have no header stamp; use --time log")
            row, lab = [], []
            for path in fields:
                arr, idx = _ros_value(msg, path, where)
                if idx is None and arr.size != 1:
                    if path.is_slice or arr.size == 0:
                        raise DataError(
                            f"{where}: field {path.text!r} holds {arr.size} values; index it, e.g. "
                            f"{path.text}[0:{arr.size}]"
                        )
                    raise DataError(
                        f"{where}: field {path.text!r} holds {arr.size} values, not one; index it, "
                        f"e.g. {path.text}[0] or {path.text}[0:{arr.size}]"
                    )
                sel = idx if idx is not None else [0]
                row.extend(arr[sel])
                lab.extend([path.text] if idx is None else [f"{path.text.rsplit('[', 1)[0]}[{i}]" for i in sel])
            if labels is None:
                labels = lab
            elif len(lab) != len(labels):
                raise DataError(
                    f"{where}: message {len(rows)} gives {len(lab)} values for {', '.join(p.text for p in fields)}, "
                    f"the first gave {len(labels)}; arrays of changing length need a fixed index"
                )
            times.append(t)
            rows.append(row)
        if not rows:
            qos = {getattr(c.ext, "offered_qos_profiles", "") or "" for c in conns if getattr(c, "ext", None)}
            raise DataError(
                f"{where}: the bag's metadata lists {info.count} messages, but its storage yields none of them "
                "(a storage file missing or cut short, or messages recorded under another topic or type"
                + ("; QoS " + "; ".join(sorted(q for q in qos if q))[:120] if any(qos) else "")
                + ")"
            )
        return (
            np.asarray(times, dtype=np.float64),
            np.asarray(rows, dtype=np.float64).reshape(len(rows), -1),
            labels or [],
        )

    def _messages(self, conns, where: str):
        """The topic's messages; an error of the bag's own (a corrupted chunk, a truncated file) in one line."""
        it = iter(self._reader.messages(connections=conns))
        n = 0
        while True:
            try:
                item = next(it)
            except StopIteration:
                return
            except Exception as exc:  # noqa: BLE001 - rosbags and its storage raise many kinds of error
                raise DataError(
                    f"{where}: the bag cannot be read past message {n} ({type(exc).__name__}: "
                    f"{' '.join(str(exc).split())[:160]})"
                ) from None
            n += 1
            yield item

    def close(self):
        reader = getattr(self, "_reader", None)
        if reader is not None:
            try:
                reader.close()
            except Exception:  # noqa: BLE001 - closing a reader that failed to open
                pass
