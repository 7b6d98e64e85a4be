"""The hostile-input tables' shared parts: a row, the ways a row acts (a command in-process, in a process of
its own, the API), the files rows build, and the check every row gets.

What a careless or hostile user tries, on every command and the Python API: each row names a case, does
it, and says what it must get: the exit code (or, for the API, the exception), the words the one error
line must contain, and that nothing the user had is gone (every file under the test's folder before the
call is there after it, unchanged, unless the row says the command may write it). The rows sit in one
file per command (tests/test_hostile_*.py); docs/reliability.md lists them by theme.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import shutil
import subprocess
import sys
import textwrap
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import torch

from dsvb_pyro import adapt, convert, describe, experiment, export, fit, predict, report, simulate, stream
from dsvb_pyro.data.logs.demo import write_bag
from dsvb_pyro.data.simulator import ensure_simulated

ROOT = Path(__file__).resolve().parents[1]


SMOKE = ["--preset", "smoke", "--no-progress"]


def write_toy_table(root: Path, samples: int, random_phase: bool, test_share: float | None = None) -> pd.DataFrame:
    """A tidy table of another robot, ``root/ok.csv`` with its mapping ``root/ok.toml``: configurations a, b
    and c, measurements u and m, states s1 and s2, `samples` rows each at 20 Hz (seed 0); returned."""
    rng = np.random.default_rng(0)
    frames = []
    for cfg in ("a", "b", "c"):
        t = np.arange(samples) * 0.05
        u = np.sin(t + (rng.normal() if random_phase else 0.0)) + 0.1 * rng.normal(size=t.size)
        frames.append(pd.DataFrame({"cfg": cfg, "t": t, "u": u, "m": u**2, "s1": np.cumsum(u) * 0.01, "s2": 2 * u}))
    table = pd.concat(frames, ignore_index=True)
    table.to_csv(root / "ok.csv", index=False)
    share = f"test_share = {test_share:g}\n" if test_share is not None else ""
    (root / "ok.toml").write_text(
        'measurements = ["u", "m"]\nstates = ["s1", "s2"]\nconfiguration = "cfg"\ntime = "t"\nsplit = ""\n'
        + UNITS_TOML
        + share
    )
    return table


#: The units the toy table declares (and its models are trained in).
UNITS_TOML = 'measurement_units = ["kPa", "V"]\nstate_units = ["cm", "cm"]\n'


def columns_with(t: Path, units: str = UNITS_TOML, extra: str = "", name: str = "cols.toml") -> Path:
    """The toy table's columns file with other unit lines (and `extra` keys), written to ``t/name``."""
    base = 'measurements = ["u", "m"]\nstates = ["s1", "s2"]\nconfiguration = "cfg"\ntime = "t"\nsplit = ""\n'
    return write(t / name, base + units + extra)


def build_context(root: Path) -> dict:
    """Tiny simulated data, a finished DSVB+ and GRU run on a tidy table, a bag, an HDF5 file."""
    data = root / "psf"
    ds = ensure_simulated(data, seed=0, train_len=300, test_len=100, progress=False)
    table = write_toy_table(root, samples=160, random_phase=True)
    run = root / "run"
    base = ["--data", root / "ok.csv", "--columns", root / "ok.toml", "--source", "a", "b", "--target", "c"]
    assert fit.main([str(a) for a in [*SMOKE, *base, "--method", "dsvb+", "gru", "--epochs", "1", "--out", run]]) == 0
    bag = write_bag(ds.get("osc_tip_30", "Train"), ds.measurement_names, root / "bag")
    return {"root": root, "data": data, "table": table, "run": run, "base": base, "bag": bag, "ds": ds}


@dataclass
class Row:
    id: str
    act: object  # (ctx, tmp) -> (rc or exception name, stdout, stderr)
    expect: object  # exit code, or the name of the exception the API raises
    needles: tuple = ()
    may_write: tuple = ()  # paths (relative to tmp) the case may create or change
    theme: str = ""
    check: object = None  # (stdout, stderr) -> None, asserting what an exit-0 case must still say or write


class Table(list):
    """The rows of one command's table, in order; ``row = ROWS.row`` adds one."""

    def row(self, theme, id, act, expect, *needles, may_write=(), check=None) -> None:
        self.append(Row(id, act, expect, needles, may_write, theme, check))


def cli(main, argv_of):
    """A command's main, called in-process with capsys-like capture."""

    def act(c, t, capsys):
        argv = [str(a) for a in argv_of(c, t)]
        try:
            rc = main(argv)
        except SystemExit as e:
            rc = e.code
        out, err = capsys.readouterr()
        return rc, out, err

    return act


def api(fn):
    def act(c, t, capsys):
        try:
            fn(c, t)
        except Exception as exc:  # noqa: BLE001 - the row names the exception it expects
            return type(exc).__name__, "", f"error: {exc}"
        return "no error", "", ""

    return act


def proc(argv_of, stdin: str = "", timeout: int = 120):
    """A command in a process of its own (a real exit code, stdin, signals)."""

    def act(c, t, capsys):
        r = subprocess.run(
            [sys.executable, *[str(a) for a in argv_of(c, t)]],
            input=stdin,
            capture_output=True,
            text=True,
            timeout=timeout,
            cwd=t,
            env={**os.environ, "OMP_NUM_THREADS": "1"},
        )
        return r.returncode, r.stdout, r.stderr

    return act


def csv_with(c, t, name, edit) -> Path:
    frame = c["table"].copy()
    edited = edit(frame)  # in place, or a new frame returned
    frame = edited if isinstance(edited, pd.DataFrame) else frame
    frame.to_csv(t / name, index=False)
    shutil.copy(c["root"] / "ok.toml", t / "ok.toml")
    return t / name


def table_fit(name, edit, *extra):
    return lambda c, t: [
        *SMOKE,
        "--data",
        csv_with(c, t, name, edit),
        "--columns",
        t / "ok.toml",
        "--source",
        "a",
        "b",
        "--target",
        "c",
        "--method",
        "gru",
        "--epochs",
        "1",
        "--out",
        t / "r",
        *extra,
    ]


def cell(col, i, value):
    def edit(f):
        f.loc[i, col] = value

    return edit


def copy_run(c, t) -> Path:
    shutil.copytree(c["run"], t / "run")
    return t / "run"


def write(path: Path, content) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(content) if isinstance(content, bytes) else path.write_text(content)
    return path


def copy_path(src, dst):
    dst.parent.mkdir(parents=True, exist_ok=True)
    return shutil.copytree(src, dst) if Path(src).is_dir() else shutil.copyfile(src, dst)


def _hold_lock(target: Path, folder: bool) -> subprocess.Popen:
    code = textwrap.dedent(f"""
        import sys, time
        from dsvb_pyro.files.locks import WriterLock
        lock = WriterLock(__import__("pathlib").Path({str(target)!r}), folder={folder}).acquire()  # kept: held
        print("held", flush=True)
        time.sleep(60)
    """)
    p = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True)
    assert p.stdout.readline().strip() == "held"
    return p


def locked(act, target_of, folder=True):
    def wrapped(c, t, capsys):
        holder = _hold_lock(target_of(c, t), folder)
        try:
            return act(c, t, capsys)
        finally:
            holder.kill()
            holder.wait()

    return wrapped


def busy_fit(*extra, prepare=None):
    def argv(c, t):
        if prepare:
            prepare(c, t)
        return [*SMOKE, *c["base"], "--method", "gru", "--epochs", "1", "--out", t / "busy", *extra]

    return locked(cli(fit.main, argv), lambda c, t: t / "busy")


def relative_out_twice(*second):
    """A fit into a relative --out (as the README's runs/robot), then a fit with `second` from the same folder."""

    def act(c, t, capsys):
        env = {**os.environ, "OMP_NUM_THREADS": "1"}
        base = [sys.executable, "-m", "dsvb_pyro.fit", *map(str, SMOKE), *map(str, c["base"])]
        first = subprocess.run([*base, "--method", "gru", "--epochs", "1", "--out", "runs/robot"], cwd=t, env=env)
        assert first.returncode == 0
        r = subprocess.run([*base, *second], cwd=t, env=env, capture_output=True, text=True, timeout=300)
        return r.returncode, r.stdout, r.stderr

    return act


def oserror_during(target: str, code: int, act):
    """`act` with `target` (a dotted callable) raising OSError(code) on the file being written."""

    def wrapped(c, t, capsys):
        import importlib

        # the longest importable prefix, then attributes: "dsvb_pyro.files.atomic.os.replace" patches os.replace
        parts = target.split(".")
        for k in range(len(parts) - 1, 0, -1):
            try:
                module = importlib.import_module(".".join(parts[:k]))
                break
            except ImportError:
                continue
        for attr in parts[k:-1]:
            module = getattr(module, attr)
        name = parts[-1]
        original = getattr(module, name)

        def failing(*a, **k):
            path = next((str(x) for x in a if isinstance(x, (str, Path))), "?")
            raise OSError(code, os.strerror(code), path)

        setattr(module, name, failing)
        try:
            return act(c, t, capsys)
        finally:
            setattr(module, name, original)

    return wrapped


def disk_full_in_torch_save(act):
    def wrapped(c, t, capsys):
        original = torch.save

        def full(obj, f, *a, **k):
            raise RuntimeError("[enforce fail at inline_container.cc:672] . unexpected pos 8192 vs 8080")

        torch.save = full
        shutil_usage = shutil.disk_usage
        shutil.disk_usage = lambda p: shutil_usage(p)._replace(free=0)
        try:
            return act(c, t, capsys)
        finally:
            torch.save, shutil.disk_usage = original, shutil_usage

    return wrapped


FIT_GRU = lambda c, t: [*SMOKE, *c["base"], "--method", "gru", "--epochs", "1", "--out", t / "r"]  # noqa: E731


def sigterm_during_fit(c, t, capsys):
    p = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "dsvb_pyro.fit",
            *map(
                str,
                [
                    *c["base"],
                    "--preset",
                    "smoke",
                    "--no-progress",
                    "--method",
                    "gru",
                    "--epochs",
                    "400",
                    "--out",
                    t / "r",
                ],
            ),
        ],
        cwd=t,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    ck = t / "r" / "gru" / "checkpoint.pt"
    import time

    deadline = time.time() + 90
    while not ck.exists() and time.time() < deadline:
        time.sleep(0.2)
    p.terminate()
    out, err = p.communicate(timeout=60)
    left = list((t / "r").rglob("*.tmp"))
    assert not left, left
    return p.returncode, out, err


def bag_convert(*extra):
    return cli(convert.main, lambda c, t: [c["bag"], "--out", t / "x.parquet", *extra])


def tf_bag(path: Path, n: int = 40) -> Path:
    """A ROS 2 bag as a motion-capture rig writes one: `/tf` messages of two transforms each (the tip, then the
    base), and a text topic beside them."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    T = store.types
    tf_type, text_type = "tf2_msgs/msg/TFMessage", "std_msgs/msg/String"
    with Writer(path, version=8) as w:
        tf, text = (
            w.add_connection("/tf", tf_type, typestore=store),
            w.add_connection("/note", text_type, typestore=store),
        )
        for i in range(n):
            t = 1_700_000_000 + 0.05 * i
            stamp = T["builtin_interfaces/msg/Time"](sec=int(t), nanosec=int(round((t % 1) * 1e9)))
            transforms = [
                T["geometry_msgs/msg/TransformStamped"](
                    header=T["std_msgs/msg/Header"](stamp=stamp, frame_id="world"),
                    child_frame_id=child,
                    transform=T["geometry_msgs/msg/Transform"](
                        translation=T["geometry_msgs/msg/Vector3"](x=float(k + 1) * i, y=0.5 * k, z=-1.0),
                        rotation=T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
                    ),
                )
                for k, child in enumerate(("tip", "base"))
            ]
            w.write(tf, int(t * 1e9), store.serialize_cdr(T[tf_type](transforms=transforms), tf_type))
            w.write(text, int(t * 1e9), store.serialize_cdr(T[text_type](data=f"trial {i}"), text_type))
    return path


TIP_MSG = "# a tip position from the lab's capture\nstd_msgs/Header header\nfloat64 x\nfloat64 y\n"


def custom_message_bag(t: Path, n: int = 20) -> tuple[Path, Path]:
    """(a ROS 2 bag of the lab's own message type lab_msgs/msg/Tip on /tip, the folder of its .msg file): a
    bag as ROS 2 before Iron records one, without the definitions of its messages."""
    import sqlite3

    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    msgs = t / "msgs"
    (msgs / "lab_msgs" / "msg").mkdir(parents=True, exist_ok=True)
    (msgs / "lab_msgs" / "msg" / "Tip.msg").write_text(TIP_MSG)
    store = get_typestore(Stores.ROS2_HUMBLE)
    store.register(get_types_from_msg(TIP_MSG, "lab_msgs/msg/Tip"))
    T, out = store.types, t / "lab_bag"
    with Writer(out, version=8) as w:
        conn = w.add_connection("/tip", "lab_msgs/msg/Tip", typestore=store)
        for i in range(n):
            sec, nsec = 1000 + i // 10, (i % 10) * 100_000_000
            header = T["std_msgs/msg/Header"](
                stamp=T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nsec), frame_id="a"
            )
            msg = T["lab_msgs/msg/Tip"](header=header, x=float(i), y=2.0 * i)
            w.write(conn, sec * 10**9 + nsec, store.serialize_cdr(msg, "lab_msgs/msg/Tip"))
    for db in out.glob("*.db3"):  # the definitions the writer kept, gone
        with sqlite3.connect(db) as con:
            con.execute("DELETE FROM message_definitions")
    return out, msgs


_ADD_EVENT = """service_msgs/ServiceEventInfo info
example_interfaces/AddTwoInts_Request[<=1] request
example_interfaces/AddTwoInts_Response[<=1] response
================================================================================
MSG: service_msgs/ServiceEventInfo
uint8 event_type
builtin_interfaces/Time stamp
char[16] client_gid
int64 sequence_number
================================================================================
MSG: example_interfaces/AddTwoInts_Request
int64 a
int64 b
================================================================================
MSG: example_interfaces/AddTwoInts_Response
int64 sum
"""


def service_event_mcap(t: Path, n: int = 10) -> Path:
    """A ROS 2 MCAP bag as Jazzy records one with service introspection on: a topic /flex of n Float64 values
    0..n-1 at 10 Hz, and the events of a service /add_two_ints beside it."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    out, kind = t / "svc_bag", "std_msgs/msg/Float64"
    with Writer(out, version=8, storage_plugin=StoragePlugin.MCAP) as w:
        flex = w.add_connection("/flex", kind, typestore=store)
        for i in range(n):
            w.write(flex, 10**9 + i * 10**8, store.serialize_cdr(store.types[kind](data=float(i)), kind))
        event = w.add_connection(
            "/add_two_ints/_service_event",
            "example_interfaces/srv/AddTwoInts_Event",
            msgdef=_ADD_EVENT,
            rihs01="RIHS01_" + "0" * 64,
        )
        w.write(event, 10**9, b"\x00\x01\x00\x00" + b"\x00" * 60)
    return out


def bag_promising_messages(t: Path) -> Path:
    """A ROS 2 bag whose metadata lists 7 messages on /a that its storage does not hold (/b holds 5)."""
    from rosbags.rosbag2 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS2_HUMBLE)
    out, kind = t / "promise", "std_msgs/msg/Float64"
    with Writer(out, version=8) as w:
        w.add_connection("/a", kind, typestore=store)
        b = w.add_connection("/b", kind, typestore=store)
        for i in range(5):
            w.write(b, 10**9 + i, store.serialize_cdr(store.types[kind](data=float(i)), kind))
    meta = out / "metadata.yaml"
    meta.write_text(meta.read_text().replace("  - message_count: 0\n", "  - message_count: 7\n"))
    return out


def corrupted_ros1_bag(c, t: Path) -> Path:
    """A ROS 1 bag of the context's data with 64 bytes zeroed at 30 % of the file (inside a chunk)."""
    bag = write_bag(c["ds"].get("osc_tip_30", "Train"), c["ds"].measurement_names, t / "cut.bag", storage="ros1")
    data = bytearray(bag.read_bytes())
    k = int(0.3 * len(data))
    data[k : k + 64] = bytes(64)
    bag.write_bytes(bytes(data))
    return bag


def mat_with_text_and_scalar(t):
    import scipy.io

    tt = np.arange(20) * 0.1
    scipy.io.savemat(t / "lab.mat", {"run": {"t": tt, "u": np.sin(tt), "note": "first try"}, "Ts": 0.1})
    return t / "lab.mat"


def h5_log(t, name, time, **fields):
    import h5py

    with h5py.File(t / name, "w") as f:
        g = f.create_group("valve")
        g["time"] = time
        for k, v in fields.items():
            g[k] = v
    return t / name


def h5_convert(*extra):
    """convert of a small HDF5 log (group /valve: time and p) with `extra` options."""
    return cli(
        convert.main,
        lambda c, t: [
            h5_log(t, "v.h5", np.arange(10) * 0.1, p=np.zeros(10)),
            "--out",
            t / "x.parquet",
            "--measure",
            "/valve:p",
            *extra,
        ],
    )


def pred(*extra, model=lambda c: c["run"] / "dsvb+-gru"):
    return cli(
        predict.main,
        lambda c, t: [
            "--model",
            model(c),
            "--data",
            c["root"] / "ok.csv",
            "--columns",
            c["root"] / "ok.toml",
            "--out",
            t / "s.parquet",
            *extra,
        ],
    )


def model_copy(c, t, edit) -> Path:
    d = t / "m"
    shutil.copytree(c["run"] / "dsvb+-gru", d)
    edit(d / "model.pt")
    return d


def swapped_run(c, t, edit=None) -> Path:
    """A copy of the run whose dsvb+-gru folder holds the GRU's model (`edit` None), or whose fingerprint
    `edit` changes (a model of another run's seed or data, as a copy between runs leaves it)."""
    run = copy_run(c, t)
    if edit is None:
        shutil.rmtree(run / "dsvb+-gru")
        shutil.copytree(run / "gru", run / "dsvb+-gru")
    else:
        fp = json.loads((run / "fingerprint.json").read_text())
        edit(fp)
        (run / "fingerprint.json").write_text(json.dumps(fp))
    return run / "dsvb+-gru"


def killed_replacement(c, t) -> Path:
    """A copy of the run as a `fit --overwrite` killed (SIGKILL) before its first checkpoint leaves it: the old
    run's files set aside in .previous-run/, the new run's fingerprint in their place."""
    from dsvb_pyro.runs.folder import Writing

    run = copy_run(c, t)
    w = Writing(run, overwrite=True).__enter__()  # never left: the process died
    (run / "fingerprint.json").write_text(json.dumps({"format": "dsvb_pyro.fingerprint/1", "seed": 3}))
    w.record("fingerprint.json")
    w.lock.release()  # the OS releases a killed process's lock
    return run


def after_killed_replacement(main, *extra):
    """`main` into a run whose replacement was killed before its first checkpoint; the old run must be back,
    byte for byte, whatever the command then answers."""

    def act(c, t, capsys):
        old = (c["run"] / "dsvb+-gru" / "model.pt").read_bytes()
        run = killed_replacement(c, t)
        rc, out, err = cli(main, lambda c, t: [*c["base"], *SMOKE, "--method", "dsvb+", "gru", "--out", run, *extra])(
            c, t, capsys
        )
        assert (run / "dsvb+-gru" / "model.pt").read_bytes() == old
        assert not (run / ".previous-run").exists()
        assert "the old run is back as it was" in err, err
        return rc, out, err

    return act


def flip_bytes(path: Path) -> None:
    """Flip a few bytes in the middle of a file (weights, not the zip's directory at its end)."""
    raw = bytearray(path.read_bytes())
    mid = len(raw) // 2
    raw[mid : mid + 8] = bytes(b ^ 0xFF for b in raw[mid : mid + 8])
    path.write_bytes(bytes(raw))


def predicted_with(model_of):
    return cli(
        predict.main,
        lambda c, t: ["--model", model_of(c, t), "--data", c["root"] / "ok.csv", "--out", t / "s.parquet"],
    )


def streamed(stdin, *extra, model=lambda c: c["run"] / "dsvb+-gru"):
    """`stream` on the rows `stdin`, in this process, its standard input those rows (a process each would
    spend its time importing torch; the cases of a closed output or a signal take a process: `proc`)."""

    def act(c, t, capsys):
        from dsvb_pyro import stream

        old = sys.stdin
        sys.stdin = io.TextIOWrapper(io.BytesIO(stdin.encode()))
        try:
            rc = stream.main([str(a) for a in ["--model", model(c), *extra]])
        except SystemExit as e:
            rc = e.code
        finally:
            sys.stdin = old
        out, err = capsys.readouterr()
        return rc, out, err

    return act


def out_lines(n, *err_has):
    """An exit-0 stream case writes `n` estimate lines and says each of `err_has` on stderr."""

    def check(out, err):
        assert len(out.splitlines()) == n, out
        for text in err_has:
            assert text in err, err

    return check


def stream_closed_stdout(c, t, capsys):
    r = subprocess.run(
        ["sh", "-c", f'"{sys.executable}" -m dsvb_pyro.stream --model "{c["run"] / "dsvb+-gru"}" >&-'],
        input="0.1,0.2\n",
        capture_output=True,
        text=True,
        timeout=120,
        cwd=t,
        env={**os.environ, "OMP_NUM_THREADS": "1"},
    )
    return r.returncode, "", r.stderr


def predicted_on(edit):
    def argv(c, t):
        return [
            "--model",
            c["run"] / "dsvb+-gru",
            "--data",
            csv_with(c, t, "new.csv", edit),
            "--columns",
            t / "ok.toml",
            "--out",
            t / "s.parquet",
        ]

    return cli(predict.main, argv)


def adapting(*extra, data=lambda c, t: c["root"] / "ok.csv", columns=lambda c, t: c["root"] / "ok.toml"):
    return cli(
        adapt.main,
        lambda c, t: [
            "--model",
            c["run"] / "dsvb+-gru",
            "--data",
            data(c, t),
            "--columns",
            columns(c, t),
            "--out",
            t / "new",
            "--no-progress",
            *extra,
        ],
    )


def new_configuration(c, t, name: str) -> tuple[Path, Path]:
    """A table of one configuration `name` the run never saw (its cfg a's rows, renamed), and its columns file."""
    frame = c["table"][c["table"]["cfg"] == "a"].assign(cfg=name)
    frame.to_csv(t / f"{name}.csv", index=False)
    shutil.copy(c["root"] / "ok.toml", t / "ok.toml")
    return t / f"{name}.csv", t / "ok.toml"


def adapted(model, table, columns, out, *extra):
    return [
        "--model",
        model,
        "--data",
        table,
        "--columns",
        columns,
        "--out",
        out,
        "--epochs",
        "1",
        "--no-progress",
        *extra,
    ]


def adapt_twice(c, t, capsys):
    """Adapt the run to configuration d, then the adapted model to configuration e."""
    d, cols = new_configuration(c, t, "d")
    assert adapt.main([str(a) for a in adapted(c["run"] / "dsvb+-gru", d, cols, t / "once")]) == 0
    e, _ = new_configuration(c, t, "e")
    return cli(adapt.main, lambda c, t: adapted(t / "once" / "dsvb+-gru", e, cols, t / "twice"))(c, t, capsys)


def source_moved(*extra):
    """A run trained on a copy of the table, the copy then moved away, then an adapt of that run."""

    def act(c, t, capsys):
        shutil.copy(c["root"] / "ok.csv", t / "src.csv")
        base = ["--data", t / "src.csv", "--columns", c["root"] / "ok.toml", "--source", "a", "b", "--target", "c"]
        assert fit.main([str(a) for a in [*SMOKE, *base, "--method", "gru", "--epochs", "1", "--out", t / "r"]]) == 0
        (t / "src.csv").rename(t / "moved.csv")
        d, cols = new_configuration(c, t, "d")
        extra_args = [a(c, t) if callable(a) else a for a in extra]
        argv = adapted(t / "r" / "gru", d, cols, t / "new", "--target-labels", "2", *extra_args)
        return cli(adapt.main, lambda c, t: argv)(c, t, capsys)

    return act


def estimator_class():
    from dsvb_pyro import Estimator

    return Estimator


def _snapshot(folder: Path) -> dict[str, str]:
    out = {}
    for p in folder.rglob("*"):
        if p.is_file() and not p.is_symlink() and not p.name.startswith(".dsvb"):
            out[str(p.relative_to(folder))] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def add_log_files(ctx: dict) -> dict:
    """HDF5 files made on demand: an empty topic, a clock running backwards, a repeated stamp, no time."""
    import h5py

    def make(name, t, with_time=True):
        def build(folder):
            path = folder / f"{name}.h5"
            with h5py.File(path, "w") as f:
                g = f.create_group("a")
                if with_time:
                    g["time"] = t
                g["v"] = np.arange(len(t), dtype=float)
                e = f.create_group("e")
                e["time"], e["v"] = np.zeros(0), np.zeros(0)
            return path

        return build

    ctx["h5_empty"] = make("empty", np.arange(5) * 0.1)
    ctx["h5_back"] = make("back", np.array([0.0, 0.1, 0.2, 0.15, 0.3]))
    ctx["h5_repeat"] = make("repeat", np.array([0.0, 0.1, 0.1, 0.3]))
    ctx["h5_notime"] = make("notime", np.arange(5) * 0.1, with_time=False)
    return ctx


COMMAND_MODULES = (fit, predict, adapt, export, stream, convert, describe, simulate, experiment, report)


def check_row(case: Row, files: dict, tmp_path: Path, capsys, monkeypatch) -> None:
    """The row's exit code (or exception), the row's words in its one error line, no traceback, and every
    file the user had (once the case made its files, before the command ran) still there and unchanged."""
    monkeypatch.chdir(tmp_path)
    state = {"before": _snapshot(tmp_path)}
    for mod in COMMAND_MODULES:  # a command's guarded() starts after its arguments (and the user's files) exist
        real = mod.guarded
        monkeypatch.setattr(
            mod,
            "guarded",
            lambda body, *a, _real=real, **k: (state.update(before=_snapshot(tmp_path)), _real(body, *a, **k))[1],
        )
    rc, out, err = case.act(files, tmp_path, capsys)
    assert rc == case.expect, (
        f"{case.id}: expected {case.expect}, got {rc}\nstdout: {out[-2000:]}\nstderr: {err[-3000:]}"
    )
    assert "Traceback" not in err, err
    if case.needles:
        lines = [ln for ln in err.strip().splitlines() if ln.startswith(("error:", "terminated")) or ": error:" in ln]
        assert len(lines) == 1, err
        for n in case.needles:
            assert n in lines[0], (case.id, n, lines[0])
    if case.check is not None:
        case.check(out, err)
    after = _snapshot(tmp_path)
    lost = [
        p
        for p, h in state["before"].items()
        if after.get(p) != h and not p.startswith(tuple(case.may_write) or ("\0",))
    ]
    assert not lost, f"{case.id}: files the user had are changed or gone: {lost[:5]}"
