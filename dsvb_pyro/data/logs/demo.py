"""Robot logs made from a data set, as a lab records them: for the walkthrough, the tests and ``simulate --format``.

:func:`write_bag` writes one recording as a ROS 2 bag (sqlite3 or MCAP storage) or a ROS 1 bag, with
``rosbags``' writers: each measurement on a topic of its own at the recording's rate, the sensors a
little out of phase (a ``sensor_msgs/FluidPressure`` with a header stamp for a pressure, ``std_msgs/Float64``
without one for the others), and the states on one ``std_msgs/Float64MultiArray`` topic at half that
rate, with stretches where the motion capture lost the markers (dropouts). :data:`DEMO_SPECS` is the
source mapping that converts such a bag back.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from ..schema import DataError, Recording

STATE_TOPIC = "/mocap/state"


def measurement_topic(name: str) -> str:
    return "/sensors/" + re.sub(r"[^A-Za-z0-9_]+", "_", name)


def demo_specs(
    measurement_names, measurement_units, state_names, state_units, state_groups=None
) -> list[tuple[str, str]]:
    """(role, spec) of each topic :func:`write_bag` writes: the mapping that converts it back, one state spec
    per state group (its unit, its name)."""
    out = []
    for name, unit in zip(measurement_names, measurement_units):
        field = "fluid_pressure" if "pressure" in name else "data"
        out.append(("measure", f"{measurement_topic(name)}:{field}={name}" + (f"@{unit}" if unit else "")))
    for group, idx in (state_groups or {"states": range(len(state_names))}).items():
        idx = list(idx)
        units = {state_units[i] for i in idx}
        unit = units.pop() if len(units) == 1 else ""
        contiguous = idx == list(range(idx[0], idx[-1] + 1))
        fields = f"data[{idx[0]}:{idx[-1] + 1}]" if contiguous and len(idx) > 1 else ",".join(f"data[{i}]" for i in idx)
        out.append(
            (
                "state",
                f"{STATE_TOPIC}:{fields}={','.join(state_names[i] for i in idx)}"
                + (f"@{unit}" if unit else "")
                + f"#{group}",
            )
        )
    return out


def _stamp(store, t: float):
    sec = int(np.floor(t))
    return store.types["builtin_interfaces/msg/Time"](sec=sec, nanosec=int(round((t - sec) * 1e9)) % 1_000_000_000)


def write_bag(
    rec: Recording,
    measurement_names,
    out: Path,
    storage: str = "sqlite3",
    t0: float = 1_700_000_000.0,
    state_every: int = 2,
    dropout_share: float = 0.1,
    seed: int = 0,
    phase: float = 0.3,
) -> Path:
    """`rec` as a bag at `out`: ``storage`` "sqlite3" or "mcap" (a ROS 2 bag folder) or "ros1" (a .bag file).

    Measurement k is stamped ``phase * k / n_y`` of an interval late (sensors are never in step); states
    are written every `state_every`-th sample, less about `dropout_share` of them in stretches of 1-3 s."""
    from rosbags.typesys import Stores, get_typestore

    out = Path(out)
    if out.exists():
        raise DataError(f"{out} exists: the bag writer makes new bags only")
    rng = np.random.default_rng(seed)
    dt = float(np.median(np.diff(rec.time))) if rec.length > 1 else 0.1
    ros1 = storage == "ros1"
    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.ROS2_HUMBLE)
    ftype, ptype, atype = "std_msgs/msg/Float64", "sensor_msgs/msg/FluidPressure", "std_msgs/msg/Float64MultiArray"
    Float64, FluidPressure, Float64MultiArray = (store.types[n] for n in (ftype, ptype, atype))
    Header, MultiArrayLayout = store.types["std_msgs/msg/Header"], store.types["std_msgs/msg/MultiArrayLayout"]
    header = (
        (lambda t: Header(seq=0, stamp=_stamp(store, t), frame_id="finger"))
        if ros1
        else (lambda t: Header(stamp=_stamp(store, t), frame_id="finger"))
    )
    if ros1:
        from rosbags.rosbag1 import Writer as Writer1

        writer = Writer1(out)
    else:
        from rosbags.rosbag2 import StoragePlugin, Writer

        writer = Writer(
            out, version=8, storage_plugin=StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        )
    keep = np.ones(rec.length, dtype=bool)
    keep[np.arange(rec.length) % state_every != 0] = False
    n_drop = int(dropout_share * rec.length / max(1.0, 2.0 / dt))
    for _ in range(n_drop):
        start = int(rng.integers(0, rec.length))
        keep[start : start + int(rng.uniform(1.0, 3.0) / dt)] = False
    with writer:

        def add(topic, msgtype):
            return writer.add_connection(topic, msgtype, typestore=store)

        conns = {}
        for name in measurement_names:
            conns[name] = add(measurement_topic(name), ptype if "pressure" in name else ftype)
        state_conn = add(STATE_TOPIC, atype)
        layout = MultiArrayLayout(dim=[], data_offset=0)
        events = []
        for i in range(rec.length):
            t = t0 + float(rec.time[i] - rec.time[0])
            for k, name in enumerate(measurement_names):
                tk = t + phase * dt * k / len(measurement_names)
                if "pressure" in name:
                    msg = FluidPressure(header=header(tk), fluid_pressure=float(rec.y[i, k]), variance=0.0)
                    events.append((tk, conns[name], msg, ptype))
                else:
                    events.append((tk, conns[name], Float64(data=float(rec.y[i, k])), ftype))
            if keep[i] and rec.mask[i].all():
                events.append(
                    (
                        t + 0.5 * dt,
                        state_conn,
                        Float64MultiArray(layout=layout, data=rec.x[i].astype(np.float64)),
                        atype,
                    )
                )
        events.sort(key=lambda e: e[0])
        for t, conn, msg, msgtype in events:
            data = store.serialize_ros1(msg, msgtype) if ros1 else store.serialize_cdr(msg, msgtype)
            writer.write(conn, int(round(t * 1e9)), data)
    return out
