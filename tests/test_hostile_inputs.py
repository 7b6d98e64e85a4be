"""What a careless or hostile user tries, on every command and the Python API: one table, one test.

Each row names a case, does it, and says what it must get: the exit code (or, for the API, the
exception), the words the one error line must contain, and that nothing the user had is gone (every
file under the test's folder before the call is there after it, unchanged, unless the row says the
command may write it). docs/reliability.md lists the rows by theme.
"""

from __future__ import annotations

import errno
import hashlib
import os
import shutil
import subprocess
import sys
import textwrap
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import torch

from dsvb_pyro import adapt, convert, describe, experiment, export, fit, predict, report, simulate, stream
from dsvb_pyro.cli import dispatch
from dsvb_pyro.data.logs.demo import write_bag
from dsvb_pyro.data.simulator import ensure_simulated

ROOT = Path(__file__).resolve().parents[1]
SMOKE = ["--preset", "smoke", "--no-progress"]


# ---------------------------------------------------------------------------- the shared files
@pytest.fixture(scope="module")
def ctx(tmp_path_factory):
    """Tiny simulated data, a finished DSVB+ and GRU run on a tidy table, a bag, an HDF5 file."""
    root = tmp_path_factory.mktemp("hostile")
    data = root / "psf"
    ds = ensure_simulated(data, seed=0, train_len=300, test_len=100, progress=False)
    rng = np.random.default_rng(0)
    frames = []
    for cfg in ("a", "b", "c"):
        t = np.arange(160) * 0.05
        u = np.sin(t + rng.normal()) + 0.1 * rng.normal(size=t.size)
        frames.append(pd.DataFrame({"cfg": cfg, "t": t, "u": u, "m": u**2, "s1": np.cumsum(u) * 0.01, "s2": 2 * u}))
    table = pd.concat(frames, ignore_index=True)
    table.to_csv(root / "ok.csv", index=False)
    (root / "ok.toml").write_text(
        'measurements = ["u", "m"]\nstates = ["s1", "s2"]\nconfiguration = "cfg"\ntime = "t"\nsplit = ""\n'
    )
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


ROWS: list[Row] = []


def row(theme, id, act, expect, *needles, may_write=(), check=None):
    ROWS.append(Row(id, act, expect, needles, may_write, theme, check))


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


# ---------------------------------------------------------------------------- data loss
row(
    "data loss",
    "fit --overwrite with a bad CSV leaves the finished run as it was",
    cli(
        fit.main,
        lambda c, t: [
            *SMOKE,
            "--data",
            write(t / "bad.csv", "cfg,t,u\na,0,1\n"),
            "--columns",
            c["root"] / "ok.toml",
            "--source",
            "a",
            "--target",
            "c",
            "--out",
            copy_run(c, t),
            "--overwrite",
        ],
    ),
    3,
    "bad.csv",
    "'m' missing",
)
row(
    "data loss",
    "fit --overwrite with an unknown method configuration leaves the run",
    cli(
        fit.main,
        lambda c, t: [*SMOKE, *c["base"], "--out", copy_run(c, t), "--overwrite", "--source", "a", "--target", "z"],
    ),
    3,
    "'z'",
)
row(
    "data loss",
    "fit into a folder where the user keeps a config.json of their own",
    cli(
        fit.main,
        lambda c, t: [
            *SMOKE,
            *c["base"],
            "--method",
            "gru",
            "--epochs",
            "1",
            "--out",
            write(t / "mine" / "config.json", '{"my": "settings"}').parent,
        ],
    ),
    3,
    "config.json",
    "did not write",
)
row(
    "data loss",
    "simulate into a folder that holds simulated data",
    cli(
        simulate.main,
        lambda c, t: ["--out", shutil.copytree(c["data"], t / "d"), "--train-len", "50", "--test-len", "20"],
    ),
    3,
    "holds",
    "--overwrite",
)
row(
    "data loss",
    "simulate --overwrite into a folder that holds a file simulate did not write",
    cli(
        simulate.main,
        lambda c, t: [
            "--out",
            write(t / "d" / "notes.txt", "mine").parent,
            "--overwrite",
            "--train-len",
            "50",
            "--test-len",
            "20",
        ],
    ),
    3,
    "notes.txt",
    "did not write",
)
row(
    "data loss",
    "simulate bags into a folder that is not empty",
    cli(
        simulate.main,
        lambda c, t: [
            "--out",
            write(t / "b" / "x", "mine").parent,
            "--format",
            "ros2",
            "--overwrite",
            "--train-len",
            "50",
            "--test-len",
            "20",
        ],
    ),
    3,
    "not empty",
)
row(
    "data loss",
    "convert over a table that exists",
    cli(
        convert.main,
        lambda c, t: [c["bag"], "--out", write(t / "x.parquet", "mine"), "--measure", "/sensors/flex:data"],
    ),
    3,
    "exists",
    "--overwrite",
)


def _copy(src, dst):
    dst.parent.mkdir(parents=True, exist_ok=True)
    return shutil.copytree(src, dst) if Path(src).is_dir() else shutil.copyfile(src, dst)


row(
    "data loss",
    "predict --out equal to its --data, with --overwrite",
    cli(
        predict.main,
        lambda c, t: [
            "--model",
            c["run"] / "gru",
            "--data",
            _copy(c["root"] / "ok.csv", t / "ok.csv"),
            "--columns",
            c["root"] / "ok.toml",
            "--out",
            t / "ok.csv",
            "--overwrite",
        ],
    ),
    3,
    "ok.csv is the --data file",
    "would destroy its input",
    may_write=("ok.csv",),
)
row(
    "data loss",
    "export --out onto the model.pt it exports, with --overwrite",
    cli(
        export.main,
        lambda c, t: [
            "--model",
            _copy(c["run"] / "gru", t / "m"),
            "--out",
            t / "m" / "model.pt",
            "--overwrite",
        ],
    ),
    3,
    "model.pt is the model being exported",
    may_write=("m",),
)
row(
    "data loss",
    "predict over a file that exists",
    cli(
        predict.main,
        lambda c, t: [
            "--model",
            c["run"] / "gru",
            "--data",
            c["root"] / "ok.csv",
            "--columns",
            c["root"] / "ok.toml",
            "--out",
            write(t / "s.parquet", "mine"),
        ],
    ),
    3,
    "exists",
    "--overwrite",
)
row(
    "data loss",
    "export over a file that exists",
    cli(export.main, lambda c, t: ["--model", c["run"] / "dsvb+-gru", "--out", write(t / "step.pt", "mine")]),
    3,
    "exists",
    "--overwrite",
)
row(
    "data loss",
    "adapt into a folder that holds a run",
    cli(
        adapt.main,
        lambda c, t: [
            "--model",
            c["run"] / "dsvb+-gru",
            "--data",
            c["root"] / "ok.csv",
            "--columns",
            c["root"] / "ok.toml",
            "--target",
            "c",
            "--out",
            copy_run(c, t),
        ],
    ),
    3,
    "holds a run",
)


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


row(
    "one writer",
    "a second fit into a folder another fit is writing",
    locked(
        cli(fit.main, lambda c, t: [*SMOKE, *c["base"], "--method", "gru", "--epochs", "1", "--out", t / "busy"]),
        lambda c, t: t / "busy",
    ),
    3,
    "busy",
    "is being written by process",
    "wait for it",
)
row(
    "one writer",
    "an experiment on a runs CSV another experiment is writing",
    locked(
        cli(
            experiment.main,
            lambda c, t: [
                "--data",
                c["data"],
                "--preset",
                "smoke",
                "--scenarios",
                "1",
                "--methods",
                "gru",
                "--seeds",
                "0",
                "--out",
                t / "grid",
                "--no-figures",
                "--no-progress",
            ],
        ),
        lambda c, t: t / "grid" / "runs.csv",
        folder=False,
    ),
    3,
    "runs.csv",
    "is being written by process",
)
row(
    "one writer",
    "convert onto a table another convert is writing",
    locked(
        cli(convert.main, lambda c, t: [c["bag"], "--out", t / "x.parquet", "--measure", "/sensors/flex:data"]),
        lambda c, t: t / "x.parquet",
        folder=False,
    ),
    3,
    "x.parquet",
    "is being written by process",
)


# the lock comes before every check: the holder is named, not whatever the check would have found
def busy_fit(*extra, prepare=None):
    def argv(c, t):
        if prepare:
            prepare(c, t)
        return [*SMOKE, *c["base"], "--method", "gru", "--epochs", "1", "--out", t / "busy", *extra]

    return locked(cli(fit.main, argv), lambda c, t: t / "busy")


row(
    "one writer",
    "a fit into a busy folder, with data that would not load",
    busy_fit("--data", "/no/such/table.csv"),
    3,
    "busy",
    "is being written by process",
)
row(
    "one writer",
    "fit --resume into a busy folder that holds no checkpoint yet",
    busy_fit("--resume"),
    3,
    "is being written by process",
)
row(
    "one writer",
    "a fit into a busy folder that already holds a run",
    busy_fit(prepare=lambda c, t: shutil.copytree(c["run"], t / "busy", dirs_exist_ok=True)),
    3,
    "is being written by process",
    may_write=("busy",),
)
row(
    "one writer",
    "an adapt into a busy folder",
    locked(
        cli(
            adapt.main,
            lambda c, t: [
                "--model",
                c["run"] / "dsvb+-gru",
                "--data",
                t / "none.csv",
                "--out",
                t / "new",
                "--no-progress",
            ],
        ),
        lambda c, t: t / "new",
    ),
    3,
    "is being written by process",
)
row(
    "one writer",
    "a simulate into a busy folder that holds a file of the user's",
    locked(
        cli(simulate.main, lambda c, t: ["--out", write(t / "sim" / "mine.txt", "notes").parent, "--train-len", "200"]),
        lambda c, t: t / "sim",
    ),
    3,
    "is being written by process",
)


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


row(
    "one writer",
    "fit --overwrite of a run written with a relative --out",
    relative_out_twice("--method", "gru", "--epochs", "1", "--out", "runs/robot", "--overwrite"),
    0,
    may_write=("runs",),
)

# ---------------------------------------------------------------------------- values a robot cannot produce
row(
    "absurd values",
    "a state label of 1e39",
    cli(fit.main, table_fit("big.csv", cell("s1", 7, 1e39))),
    3,
    "state 's1'",
    "1e+39",
    "configuration 'a'",
    "sample 7",
    "not a value a robot produces",
)
row(
    "absurd values",
    "a measurement of 1e12",
    cli(fit.main, table_fit("big.csv", cell("u", 170, 1e12))),
    3,
    "measurement 'u'",
    "configuration 'b'",
    "sample 10",
)
row(
    "absurd values",
    "a value beyond --max-abs",
    cli(fit.main, table_fit("ok.csv", lambda f: None, "--max-abs", "0.5")),
    3,
    "beyond --max-abs 0.5",
)
row(
    "absurd values",
    "inf in a state column",
    cli(fit.main, table_fit("inf.csv", cell("s2", 3, np.inf))),
    3,
    "state column 's2'",
    "inf",
    "configuration 'a'",
    "row 3",
)
row(
    "absurd values",
    "-inf in a measurement column",
    cli(fit.main, table_fit("inf.csv", cell("m", 200, -np.inf))),
    3,
    "'m'",
    "-inf",
    "configuration 'b'",
)
row(
    "absurd values",
    "a source measurement constant to 1e-9",
    cli(fit.main, table_fit("flat.csv", lambda f: f.__setitem__("m", 5.0 + 1e-9 * np.arange(len(f)) % 3))),
    3,
    "measurement 'm'",
    "constant but for a jitter",
    "--drop-constant",
)
row(
    "absurd values",
    "a source state constant to 1e-9",
    cli(fit.main, table_fit("flat.csv", lambda f: f.__setitem__("s2", 5.0 + 1e-9 * (np.arange(len(f)) % 3)))),
    3,
    "state 's2'",
    "constant but for a jitter",
)
row(
    "absurd values",
    "--drop-constant drops it and trains",
    cli(
        fit.main,
        table_fit("flat.csv", lambda f: f.__setitem__("m", 5.0 + 1e-9 * (np.arange(len(f)) % 3)), "--drop-constant"),
    ),
    0,
    may_write=("r",),
)
row(
    "absurd values",
    "Estimator.predict on rows with NaN",
    api(
        lambda c, t: (
            __import__("dsvb_pyro")
            .Estimator.load(c["run"] / "dsvb+-gru")
            .predict(np.array([[0.1, 0.2], [np.nan, 0.1]] * 20))
        )
    ),
    "DataError",
    "NaN",
    "index [1, 0]",
    "nan='ffill'",
)
row(
    "absurd values",
    "Estimator.predict on rows with inf",
    api(lambda c, t: __import__("dsvb_pyro").Estimator.load(c["run"] / "gru").predict(np.array([[0.1, np.inf]] * 30))),
    "DataError",
    "inf",
)
row(
    "absurd values",
    "StateEstimator.step with a NaN",
    api(lambda c, t: __import__("dsvb_pyro").StateEstimator(c["run"] / "dsvb+-gru").step([np.nan, 1.0])),
    "DataError",
    "NaN",
)
row(
    "absurd values",
    "predict on a recording with a NaN measurement",
    cli(
        predict.main,
        lambda c, t: [
            "--model",
            c["run"] / "gru",
            "--data",
            csv_with(c, t, "nan.csv", cell("u", 11, np.nan)),
            "--columns",
            t / "ok.toml",
            "--out",
            t / "s.parquet",
        ],
    ),
    3,
    "'u'",
    "NaN",
    "row 11",
)


# ---------------------------------------------------------------------------- file system errors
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
row(
    "file system",
    "a full disk while torch writes a checkpoint",
    disk_full_in_torch_save(cli(fit.main, FIT_GRU)),
    3,
    "no space left on the device holding",
    "checkpoint.pt",
    may_write=("r",),
)
row(
    "file system",
    "a read-only file system",
    oserror_during("dsvb_pyro.files.atomic.os.replace", errno.EROFS, cli(fit.main, FIT_GRU)),
    3,
    "read-only file system at",
    may_write=("r",),
)
row(
    "file system",
    "too many open files",
    oserror_during("dsvb_pyro.files.atomic.os.replace", errno.EMFILE, cli(fit.main, FIT_GRU)),
    3,
    "too many open files",
    may_write=("r",),
)
row(
    "file system",
    "permission denied on the run folder",
    oserror_during("dsvb_pyro.files.atomic.os.replace", errno.EACCES, cli(fit.main, FIT_GRU)),
    3,
    "permission denied for",
    may_write=("r",),
)
row(
    "file system",
    "--out under a regular file",
    cli(fit.main, lambda c, t: [*SMOKE, *c["base"], "--out", write(t / "afile", "x") / "run"]),
    3,
    "a part of this path is a file",
    "afile",
)
row(
    "file system",
    "export into a folder under a regular file",
    cli(export.main, lambda c, t: ["--model", c["run"] / "dsvb+-gru", "--out", write(t / "afile", "x") / "step.pt"]),
    3,
    "a part of this path is a file",
)
row(
    "file system",
    "export without write permission",
    oserror_during(
        "dsvb_pyro.files.atomic.os.replace",
        errno.EACCES,
        cli(export.main, lambda c, t: ["--model", c["run"] / "dsvb+-gru", "--out", t / "step.pt"]),
    ),
    3,
    "permission denied",
)
row(
    "file system",
    "predict onto a full disk",
    oserror_during(
        "dsvb_pyro.files.atomic.os.replace",
        errno.ENOSPC,
        cli(
            predict.main,
            lambda c, t: [
                "--model",
                c["run"] / "gru",
                "--data",
                c["root"] / "ok.csv",
                "--columns",
                c["root"] / "ok.toml",
                "--out",
                t / "s.parquet",
            ],
        ),
    ),
    3,
    "no space left",
)
row(
    "file system",
    "data given as a symlink loop",
    cli(fit.main, lambda c, t: [*SMOKE, "--data", (os.symlink(t / "loop", t / "loop"), t / "loop")[1]]),
    3,
    "symbolic link that leads nowhere",
    may_write=("loop",),
)
row(
    "file system",
    "a log given as a symlink loop",
    cli(
        convert.main,
        lambda c, t: [
            (os.symlink(t / "l.bag", t / "l.bag"), t / "l.bag")[1],
            "--out",
            t / "x.parquet",
            "--measure",
            "/a:b",
        ],
    ),
    3,
    "symbolic link",
    may_write=("l.bag",),
)


# ---------------------------------------------------------------------------- exit codes of flags and files
row("flags", "--window 0", cli(fit.main, lambda c, t: [*SMOKE, "--window", "0"]), 2, "--window", "positive")
row("flags", "--stride -3", cli(fit.main, lambda c, t: [*SMOKE, "--stride", "-3"]), 2, "--stride")
row(
    "flags",
    "--eval-stride abc",
    cli(fit.main, lambda c, t: [*SMOKE, "--eval-stride", "abc"]),
    2,
    "--eval-stride",
    "abc",
)
row("flags", "--window 2.5 samples", cli(fit.main, lambda c, t: [*SMOKE, "--window", "2.5"]), 2, "whole number")
row("flags", "--window 0s", cli(experiment.main, lambda c, t: ["--window", "0s", "--out", t / "g"]), 2, "--window")
row(
    "data loss",
    "describe --plot over an existing figure",
    cli(
        describe.main,
        lambda c, t: [c["root"] / "ok.csv", "--columns", c["root"] / "ok.toml", "--plot", write(t / "f.png", "mine")],
    ),
    3,
    "f.png exists",
    "--overwrite",
)
row(
    "flags",
    "describe --plot with an unknown suffix",
    cli(describe.main, lambda c, t: ["--plot", t / "x.bmp"]),
    2,
    "x.bmp",
    ".png",
)
row(
    "flags",
    "a TOML value of the wrong type",
    cli(
        fit.main,
        lambda c, t: [
            *SMOKE,
            "--data",
            c["root"] / "ok.csv",
            "--columns",
            write(
                t / "bad.toml",
                'measurements = ["u", "m"]\nstates = ["s1"]\nconfiguration = "cfg"\ntest_share = "abc"\n',
            ),
            "--source",
            "a",
            "--target",
            "c",
        ],
    ),
    3,
    "bad.toml",
    "'test_share'",
    "expected a number",
)
row(
    "flags",
    "a TOML list given as a number",
    cli(
        fit.main,
        lambda c, t: [
            *SMOKE,
            "--data",
            c["root"] / "ok.csv",
            "--columns",
            write(t / "bad.toml", 'measurements = 5\nstates = ["s1"]\nconfiguration = "cfg"\n'),
            "--source",
            "a",
            "--target",
            "c",
        ],
    ),
    3,
    "'measurements'",
    "list of column names",
)
row(
    "flags",
    "a corrupt runs CSV given to experiment",
    cli(
        experiment.main,
        lambda c, t: [
            "--csv",
            write(t / "runs.csv", b"\xff\xfe\x00garbage,\n\x00\x00"),
            "--summary-only",
            "--out",
            t / "g",
            "--no-figures",
        ],
    ),
    3,
    "runs.csv",
    "not a",
)
row(
    "flags",
    "a CSV of something else given to experiment",
    cli(
        experiment.main,
        lambda c, t: ["--csv", write(t / "runs.csv", "a,b\n1,2\n"), "--summary-only", "--out", t / "g", "--no-figures"],
    ),
    3,
    "runs.csv",
    "not a runs CSV",
    "scenario",
)
row(
    "flags",
    "two methods that are one model",
    cli(
        fit.main,
        lambda c, t: [*SMOKE, "--method", "dsvb+", "dsvb", "--set", "posterior_label_weight=0", "--out", t / "r"],
    ),
    3,
    "names one model twice",
)
row(
    "flags",
    "patience without val_share",
    cli(fit.main, lambda c, t: [*SMOKE, "--set", "patience=2", "--out", t / "r"]),
    3,
    "patience needs val_share > 0 (--set val_share=SHARE)",
)
row(
    "flags",
    "average_last above 1",
    cli(fit.main, lambda c, t: [*SMOKE, "--set", "average_last=1.5", "--out", t / "r"]),
    3,
    "average_last must be a share of the epochs in [0, 1], got 1.5",
)
row(
    "flags",
    "calibration_s without --target-labels",
    cli(fit.main, lambda c, t: [*SMOKE, "--set", "calibration_s=10", "--out", t / "r"]),
    3,
    "--set calibration_s needs --target-labels",
)
row(
    "flags",
    "calibration_s as long as the labelled seconds",
    cli(fit.main, lambda c, t: [*SMOKE, "--target-labels", "10", "--set", "calibration_s=10", "--out", t / "r"]),
    3,
    "calibration_s (10 s) must be below target_label_s (10 s)",
)
row(
    "flags",
    "a setting fit has an option for",
    cli(fit.main, lambda c, t: [*SMOKE, "--set", "scaling=paper", "--out", t / "r"]),
    3,
    "--set scaling: fit has an option of its own for it: give --scaling",
)
row(
    "flags",
    "an unknown setting",
    cli(fit.main, lambda c, t: [*SMOKE, "--set", "advweight=1", "--out", t / "r"]),
    2,
    "argument --set: advweight: not a training or model setting (did you mean 'adv_weight'?)",
)
row(
    "flags",
    "an unknown command",
    cli(dispatch.main, lambda c, t: ["fitt"]),
    2,
    "unknown command 'fitt'",
    "did you mean 'fit'",
)


def _sigterm(c, t, capsys):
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


row(
    "signals",
    "SIGTERM while fit trains: a line, no temporary file, --resume continues",
    _sigterm,
    143,
    "terminated (SIGTERM)",
    "--resume",
    may_write=("r",),
)


# ---------------------------------------------------------------------------- convert
def bag_convert(*extra):
    return cli(convert.main, lambda c, t: [c["bag"], "--out", t / "x.parquet", *extra])


def _mat_with_text_and_scalar(t):
    import scipy.io

    tt = np.arange(20) * 0.1
    scipy.io.savemat(t / "lab.mat", {"run": {"t": tt, "u": np.sin(tt), "note": "first try"}, "Ts": 0.1})
    return t / "lab.mat"


def _h5_log(t, name, time, **fields):
    import h5py

    with h5py.File(t / name, "w") as f:
        g = f.create_group("valve")
        g["time"] = time
        for k, v in fields.items():
            g[k] = v
    return t / name


row(
    "convert",
    "a MATLAB text field asked for as a column",
    cli(convert.main, lambda c, t: [_mat_with_text_and_scalar(t), "--out", t / "x.parquet", "--measure", "run:note"]),
    3,
    "lab.mat",
    "field 'note' holds text, not numbers",
)
row(
    "convert",
    "an HDF5 compound dataset asked for as a column",
    cli(
        convert.main,
        lambda c, t: [
            _h5_log(t, "c.h5", np.arange(10) * 0.1, s=np.array([(1, 2.0)] * 10, dtype=[("a", "i4"), ("b", "f8")])),
            "--out",
            t / "x.parquet",
            "--measure",
            "/valve:s",
        ],
    ),
    3,
    "c.h5",
    "holds records (a compound type), not numbers",
)
row(
    "convert",
    "an HDF5 clock in milliseconds read as seconds",
    cli(
        convert.main,
        lambda c, t: [
            _h5_log(t, "ms.h5", np.arange(50) * 10.0, p=np.zeros(50)),
            "--out",
            t / "x.parquet",
            "--measure",
            "/valve:p",
        ],
    ),
    3,
    "ms.h5",
    "steps by 10 in the median",
    "--time-unit ms",
)
row(
    "convert",
    "--out beside another table's columns file",
    cli(
        convert.main,
        lambda c, t: [
            c["bag"],
            "--out",
            write(t / "o" / "x.toml", "# mine").with_suffix(".csv"),
            "--measure",
            "/sensors/flex:data",
        ],
    ),
    3,
    "x.toml exists",
    "--overwrite",
    may_write=("o",),
)
row(
    "convert",
    "--out whose TOML is the --columns file it reads",
    cli(
        convert.main,
        lambda c, t: [
            c["bag"],
            "--columns",
            write(t / "robot.toml", '[sources]\nmeasure = ["/sensors/flex:data"]\n'),
            "--out",
            t / "robot.parquet",
            "--overwrite",
        ],
    ),
    3,
    "robot.toml is the --columns file this conversion reads",
    may_write=("robot.toml",),
)
row(
    "convert",
    "--out that is the log being converted",
    cli(
        convert.main,
        lambda c, t: [_mat_with_text_and_scalar(t), "--out", t / "lab.mat", "--measure", "run:u", "--overwrite"],
    ),
    3,
    "is one of the logs being converted",
    may_write=("lab.mat",),
)
row("convert", "no log given", cli(convert.main, lambda c, t: ["--out", t / "x.parquet"]), 2, "logs")
row("convert", "no --out", cli(convert.main, lambda c, t: [c["bag"], "--measure", "/sensors/flex:data"]), 2, "--out")
row("convert", "no --measure", bag_convert(), 3, "at least one --measure")
row(
    "convert",
    "a log that does not exist",
    cli(convert.main, lambda c, t: [t / "no.bag", "--out", t / "x.parquet", "--measure", "/a:b"]),
    3,
    "no.bag",
    "does not exist",
)
row(
    "convert",
    "an empty file",
    cli(convert.main, lambda c, t: [write(t / "e.mcap", b""), "--out", t / "x.parquet", "--measure", "/a:b"]),
    3,
    "e.mcap",
    "empty",
)
row(
    "convert",
    "a log of an unknown format",
    cli(convert.main, lambda c, t: [write(t / "log.txt", "x"), "--out", t / "x.parquet", "--measure", "/a:b"]),
    3,
    "unknown log format",
)
row(
    "convert",
    "a folder that is not a bag",
    cli(
        convert.main, lambda c, t: [write(t / "f" / "a.txt", "x").parent, "--out", t / "x.parquet", "--measure", "/a:b"]
    ),
    3,
    "not a ROS 2 bag",
)
row(
    "convert",
    "an unknown topic",
    bag_convert("--measure", "/valve:data"),
    3,
    "no topic '/valve'",
    "/sensors/flex (std_msgs/msg/Float64, 300 messages)",
)
row(
    "convert",
    "an unknown field",
    bag_convert("--measure", "/sensors/pressure:presure"),
    3,
    "no 'presure'",
    "fluid_pressure",
)
row(
    "convert",
    "an array field without an index",
    bag_convert("--measure", "/sensors/flex:data", "--state", "/mocap/state:data"),
    3,
    "holds 22 values",
    "data[0:22]",
)
row(
    "convert",
    "an index past the array's end",
    bag_convert("--measure", "/sensors/flex:data", "--state", "/mocap/state:data[30]"),
    3,
    "index [30]",
    "22 elements",
)
row("convert", "a text field", bag_convert("--measure", "/sensors/pressure:header.frame_id"), 3, "holds text")
row(
    "convert",
    "a message field that is not a number",
    bag_convert("--measure", "/sensors/pressure:header"),
    3,
    "is a message",
    "stamp",
)
row("convert", "a spec without a field", bag_convert("--measure", "/sensors/flex"), 3, "expected TOPIC:FIELD")
row("convert", "a spec with a bad field", bag_convert("--measure", "/sensors/flex:data[x]"), 3, "not a name")
row(
    "convert",
    "names that do not match the columns",
    bag_convert("--measure", "/sensors/flex:data=a,b"),
    3,
    "2 names for 1 columns",
)
row(
    "convert",
    "one column name twice",
    bag_convert("--measure", "/sensors/flex:data=p", "--measure", "/sensors/pressure:fluid_pressure=p"),
    3,
    "'p' is named twice",
)
row(
    "convert",
    "a bag with no messages on a topic",
    cli(convert.main, lambda c, t: [c["h5_empty"](t), "--out", t / "x.parquet", "--measure", "/e:v"]),
    3,
    "no samples",
)
row(
    "convert",
    "a garbage ROS 1 bag",
    cli(
        convert.main,
        lambda c, t: [
            write(t / "g.bag", b"#ROSBAG V2.0\n" + b"\x01" * 64),
            "--out",
            t / "x.parquet",
            "--measure",
            "/a:b",
        ],
    ),
    3,
    "g.bag",
    "not a readable ROS bag",
)
row(
    "convert",
    "a garbage MCAP file",
    cli(
        convert.main,
        lambda c, t: [
            write(t / "g.mcap", b"\x89MCAP0\r\n" + b"\x00" * 64),
            "--out",
            t / "x.parquet",
            "--measure",
            "/a:b",
        ],
    ),
    3,
    "g.mcap",
)
row(
    "convert",
    "a garbage HDF5 file",
    cli(
        convert.main, lambda c, t: [write(t / "g.h5", b"not hdf5" * 20), "--out", t / "x.parquet", "--measure", "/a:b"]
    ),
    3,
    "g.h5",
    "not a readable HDF5",
)
row(
    "convert",
    "a garbage MATLAB file",
    cli(
        convert.main,
        lambda c, t: [write(t / "g.mat", b"not matlab" * 20), "--out", t / "x.parquet", "--measure", "a:b"],
    ),
    3,
    "g.mat",
    "not a readable MATLAB",
)
row(
    "convert",
    "a clock that runs backwards",
    cli(convert.main, lambda c, t: [c["h5_back"](t), "--out", t / "x.parquet", "--measure", "/a:v"]),
    3,
    "runs backwards",
    "message 3",
)
row(
    "convert",
    "a repeated time stamp",
    cli(convert.main, lambda c, t: [c["h5_repeat"](t), "--out", t / "x.parquet", "--measure", "/a:v"]),
    3,
    "repeats a time stamp",
)
row(
    "convert",
    "a group without a time field",
    cli(convert.main, lambda c, t: [c["h5_notime"](t), "--out", t / "x.parquet", "--measure", "/a:v"]),
    3,
    "no time field",
    "its fields are: v",
)
row(
    "convert",
    "a measurement gap",
    bag_convert("--measure", "/sensors/flex:data", "--rate", "20", "--max-gap", "0.05"),
    3,
    "measurement gap longer than 0.05 s",
    "--gaps flag",
)
row("convert", "--rate 0", bag_convert("--measure", "/sensors/flex:data", "--rate", "0"), 2, "--rate")
row(
    "convert",
    "--rate and --clock",
    bag_convert("--measure", "/sensors/flex:data", "--rate", "5", "--clock", "/sensors/flex"),
    3,
    "--rate HZ or --clock TOPIC, not both",
)
row(
    "convert",
    "a --clock topic the log lacks",
    bag_convert("--measure", "/sensors/flex:data", "--clock", "/nope"),
    3,
    "'/nope'",
)
row(
    "convert",
    "two ways of naming the configuration",
    bag_convert("--measure", "/sensors/flex:data", "--configuration", "a", "--configuration-pattern", "(b)"),
    3,
    "name the configuration one way",
)
row(
    "convert",
    "a configuration pattern that is not a regular expression",
    bag_convert("--measure", "/sensors/flex:data", "--configuration-pattern", "(["),
    3,
    "not a regular expression",
)
row(
    "convert",
    "a configuration pattern that does not match",
    bag_convert("--measure", "/sensors/flex:data", "--configuration-pattern", "gripper_(\\w)"),
    3,
    "does not match",
)
row(
    "convert",
    "two logs of the same trial name",
    cli(
        convert.main,
        lambda c, t: [
            c["bag"],
            shutil.copytree(c["bag"], t / "x" / c["bag"].name),
            "--out",
            t / "x.parquet",
            "--measure",
            "/sensors/flex:data",
        ],
    ),
    3,
    "same trial name",
)
row(
    "convert",
    "a columns TOML without [sources]",
    cli(convert.main, lambda c, t: [c["bag"], "--out", t / "x.parquet", "--columns", c["root"] / "ok.toml"]),
    3,
    "no [sources]",
)
row(
    "convert",
    "a [sources] rate of the wrong type",
    cli(
        convert.main,
        lambda c, t: [
            c["bag"],
            "--out",
            t / "x.parquet",
            "--columns",
            write(t / "s.toml", '[sources]\nmeasure = ["/sensors/flex:data"]\nrate = "fast"\n'),
        ],
    ),
    3,
    "rate must be a number",
)
row(
    "convert",
    "--out is a folder",
    cli(
        convert.main,
        lambda c, t: [
            c["bag"],
            "--out",
            (t / "dir").mkdir() or t / "dir",
            "--measure",
            "/sensors/flex:data",
            "--overwrite",
        ],
    ),
    3,
    "is a folder",
)
row(
    "convert",
    "--out without a table suffix",
    cli(convert.main, lambda c, t: [c["bag"], "--out", t / "x.txt", "--measure", "/sensors/flex:data"]),
    3,
    ".parquet",
)


# ---------------------------------------------------------------------------- predict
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


row("predict", "--model that does not exist", pred(model=lambda c: c["root"] / "nowhere"), 3, "no such file or folder")
row(
    "predict",
    "--model a run folder of several models",
    pred(model=lambda c: c["run"]),
    3,
    "holds 2 models",
    "dsvb+-gru",
)
row("predict", "--model a folder with no model", pred(model=lambda c: c["root"]), 3, "holds no model.pt")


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


row(
    "model files",
    "predict with flipped weight bytes in model.pt",
    predicted_with(lambda c, t: model_copy(c, t, flip_bytes)),
    3,
    "model.pt",
    "differ from the checksum saved with it",
)
row(
    "model files",
    "adapt from a model.pt whose bytes were changed",
    cli(
        adapt.main,
        lambda c, t: [
            "--model",
            model_copy(c, t, flip_bytes),
            "--data",
            c["root"] / "ok.csv",
            "--columns",
            c["root"] / "ok.toml",
            "--out",
            t / "new",
            "--no-progress",
        ],
    ),
    3,
    "differ from the checksum saved with it",
)
row(
    "model files",
    "export a model.pt whose bytes were changed",
    cli(export.main, lambda c, t: ["--model", model_copy(c, t, flip_bytes), "--out", t / "step.pt"]),
    3,
    "differ from the checksum saved with it",
)
row(
    "model files",
    "Estimator.load of a model.pt whose bytes were changed",
    api(lambda c, t: __import__("dsvb_pyro").Estimator.load(model_copy(c, t, flip_bytes))),
    "ChecksumError",
    "differ from the checksum saved with it",
)
row(
    "model files",
    "--model naming a checkpoint.pt beside the model",
    predicted_with(lambda c, t: _copy(c["run"] / "dsvb+-gru", t / "m") / "checkpoint.pt"),
    3,
    "checkpoint.pt: not a saved model",
)
row(
    "model files",
    "a damaged checksum file",
    predicted_with(lambda c, t: model_copy(c, t, lambda p: (p.parent / "model.pt.sha256").write_text(""))),
    3,
    "not a checksum file",
)
row(
    "predict",
    "a truncated model.pt",
    cli(
        predict.main,
        lambda c, t: [
            "--model",
            model_copy(c, t, lambda p: p.write_bytes(p.read_bytes()[:999])),
            "--data",
            c["root"] / "ok.csv",
            "--out",
            t / "s.parquet",
        ],
    ),
    3,
    "model.pt",
    "truncated",
)
row(
    "predict",
    "a model.pt of a newer version",
    cli(
        predict.main,
        lambda c, t: [
            "--model",
            model_copy(
                c,
                t,
                lambda p: torch.save(
                    {**torch.load(p, weights_only=True), "format": "dsvb_pyro.model/2", "version": "9.0.0"}, p
                ),
            ),
            "--data",
            c["root"] / "ok.csv",
            "--out",
            t / "s.parquet",
        ],
    ),
    3,
    "dsvb_pyro.model/2",
    "9.0.0",
    "the version that wrote it",
)
row(
    "predict",
    "a file that is not a model",
    cli(
        predict.main,
        lambda c, t: [
            "--model",
            write(t / "x" / "model.pt", "hello").parent,
            "--data",
            c["root"] / "ok.csv",
            "--out",
            t / "s.parquet",
        ],
    ),
    3,
    "not a readable dsvb_pyro model file",
)
row(
    "predict",
    "a recording without the model's measurements",
    cli(
        predict.main,
        lambda c, t: [
            "--model",
            c["run"] / "gru",
            "--data",
            csv_with(c, t, "x.csv", lambda f: f.pop("m")),
            "--columns",
            t / "ok.toml",
            "--out",
            t / "s.parquet",
        ],
    ),
    3,
    "'m' missing",
)
row(
    "predict",
    "a columns TOML with other measurements",
    cli(
        predict.main,
        lambda c, t: [
            "--model",
            c["run"] / "gru",
            "--data",
            c["root"] / "ok.csv",
            "--columns",
            write(t / "o.toml", 'measurements = ["m", "u"]\nstates = ["s1", "s2"]\nconfiguration = "cfg"\n'),
            "--out",
            t / "s.parquet",
        ],
    ),
    3,
    "the model reads ['u', 'm']",
)
row(
    "predict",
    "--out without a table suffix",
    cli(
        predict.main, lambda c, t: ["--model", c["run"] / "gru", "--data", c["root"] / "ok.csv", "--out", t / "s.json"]
    ),
    3,
    ".parquet or .csv",
)
row("predict", "--level 0", pred("--level", "0"), 2, "--level")
row("predict", "--level 100", pred("--level", "100"), 2, "--level")
row(
    "predict",
    "--data that does not exist",
    cli(predict.main, lambda c, t: ["--model", c["run"] / "gru", "--data", t / "no.csv", "--out", t / "s.parquet"]),
    3,
    "does not exist",
)
row("predict", "a --columns file that does not exist", pred("--columns", "/no/such.toml"), 3, "does not exist")


# ---------------------------------------------------------------------------- export
row(
    "export",
    "an unknown format",
    cli(export.main, lambda c, t: ["--model", c["run"] / "dsvb+-gru", "--format", "tflite", "--out", t / "x"]),
    2,
    "--format",
)
row(
    "export",
    "a point-estimate model",
    cli(export.main, lambda c, t: ["--model", c["run"] / "gru", "--out", t / "s.pt"]),
    3,
    "export needs a DSVB model",
)
row(
    "export",
    "--out is a folder",
    cli(
        export.main,
        lambda c, t: ["--model", c["run"] / "dsvb+-gru", "--out", (t / "d").mkdir() or t / "d", "--overwrite"],
    ),
    3,
    "is a folder",
)
row(
    "export",
    "a truncated model.pt",
    cli(
        export.main,
        lambda c, t: ["--model", model_copy(c, t, lambda p: p.write_bytes(p.read_bytes()[:500])), "--out", t / "s.pt"],
    ),
    3,
    "truncated",
)


# ---------------------------------------------------------------------------- stream
def streamed(stdin, *extra, model=lambda c: c["run"] / "dsvb+-gru"):
    return proc(lambda c, t: ["-m", "dsvb_pyro.stream", "--model", model(c), *extra], stdin=stdin)


row("stream", "text in the rows", streamed("0.1,0.2\nhello\n0.3,0.1\n"), 0, may_write=())
row("stream", "a row of the wrong width", streamed("0.1,0.2\n1,2,3\n0.3,0.1\n"), 0)
row("stream", "a row with NaN", streamed("0.1,0.2\nnan,1\n"), 0)
row("stream", "a line of 2 MiB (a 2 GB line takes the same path)", streamed("1," * (1 << 20) + "\n0.1,0.2\n"), 0)
row("stream", "a header naming no measurement of the model", streamed("x,y\n1,2\n"), 3, "header x, y", "no column u, m")
row(
    "stream",
    "a point-estimate model",
    streamed("1,2\n", model=lambda c: c["run"] / "gru"),
    3,
    "needs a DSVB checkpoint",
)
row("stream", "--input that does not exist", streamed("", "--input", "/no/rows.csv"), 3, "no such file or folder")
row("stream", "empty input", streamed(""), 0)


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


row(
    "stream",
    "a comment and a blank line before a reordered header",
    streamed("# log of run 3\n\nm,u\n0.2,0.1\n"),
    0,
    check=out_lines(1),
)
row(
    "stream",
    "a row with one value more than the reordered header",
    streamed("m,u\n0.2,0.1,9\n0.2,0.1\n"),
    0,
    check=out_lines(1, "row 2: 3 fields, expected 2"),
)
row(
    "stream",
    "a header with more names than a row has values",
    streamed("t,u,m\n0.2,0.1\n"),
    0,
    check=out_lines(0, "row 2: 2 fields, expected 3"),
)
row("stream", "a value written 2_5", streamed("0.2,0.1\n2_5,0.1\n"), 0, check=out_lines(1, "not a number: '2_5'"))
row("stream", "--particles 1000000000", streamed("0.1,0.2\n", "--particles", "1000000000"), 2, "must be in [1, 10000]")
row("stream", "a closed standard output", stream_closed_stdout, 3, "standard output is closed")
row("stream", "--labels without a header", streamed("0.1,0.2\n", "--labels"), 3, "--labels needs a header")
row("stream", "a header naming a column twice", streamed("u,m,u\n0.1,0.2,0.3\n"), 3, "column 'u' is named twice")
row(
    "stream",
    "--labels with a header naming no state",
    streamed("u,m\n0.1,0.2\n", "--labels"),
    3,
    "names none of the model's states",
)


# values a trained model cannot take: the rule training applies to its data, on every path into a model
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


row("absurd values", "predict on a measurement of 1e12", predicted_on(cell("u", 5, 1e12)), 3, "times the model's scale")
row(
    "absurd values",
    "predict on a measurement of -1e39",
    predicted_on(cell("m", 9, -1e39)),
    3,
    "times the model's scale",
)
row(
    "absurd values",
    "stream a measurement of 1e39",
    streamed("0.1,0.2\n1e39,0.2\n0.3,0.1\n"),
    0,
    check=out_lines(2, "row 2: measurement u = 1e+39", "times the model's scale"),
)
row(
    "absurd values",
    "StateEstimator.step of a measurement of 1e12",
    api(lambda c, t: __import__("dsvb_pyro").StateEstimator(c["run"] / "dsvb+-gru").step([1e12, 0.1])),
    "DataError",
    "times the model's scale",
)
row(
    "absurd values",
    "Estimator.predict of a measurement of 1e30",
    api(lambda c, t: __import__("dsvb_pyro").Estimator.load(c["run"] / "gru").predict(np.array([[0.1, 1e30]] * 30))),
    "DataError",
    "measurement m = 1e+30",
)


# ---------------------------------------------------------------------------- adapt
def adapting(*extra, data=lambda c, t: c["root"] / "ok.csv"):
    return cli(
        adapt.main,
        lambda c, t: [
            "--model",
            c["run"] / "dsvb+-gru",
            "--data",
            data(c, t),
            "--columns",
            c["root"] / "ok.toml",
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


row("adapt", "adapt a model that was itself adapted", adapt_twice, 0, may_write=("once", "twice", "d.csv", "e.csv"))
row(
    "adapt",
    "adapt after the source table moved",
    source_moved(),
    3,
    "src.csv",
    "pass --source-data PATH where they are now",
    may_write=("src.csv", "r", "d.csv"),
)
row(
    "adapt",
    "adapt with --source-data where the source table moved to",
    source_moved("--source-data", lambda c, t: t / "moved.csv"),
    0,
    may_write=("src.csv", "r", "d.csv", "new"),
)
row(
    "adapt",
    "adapt with --source-data of other data",
    source_moved("--source-data", lambda c, t: csv_with(c, t, "other.csv", cell("u", 3, 0.5))),
    3,
    "their hash differs",
    may_write=("src.csv", "r", "d.csv"),
)

row("adapt", "a target that the data lack", adapting("--target", "zz"), 3, "'zz'", "not a configuration")
row(
    "adapt",
    "a target that is a source configuration of the run",
    adapting("--target", "a"),
    3,
    "'a' is a source configuration",
)
row(
    "adapt",
    "new data with other measurements",
    adapting(
        "--target",
        "c",
        data=lambda c, t: csv_with(c, t, "o.csv", lambda f: f.rename(columns={"m": "mm"})),
    ),
    3,
    "'m' missing",
)
row("adapt", "--target-labels 0", adapting("--target", "c", "--target-labels", "0"), 2, "--target-labels")
row(
    "adapt",
    "--model that does not exist",
    cli(adapt.main, lambda c, t: ["--model", t / "none", "--data", c["root"] / "ok.csv", "--out", t / "new"]),
    3,
    "no such file or folder",
)
row(
    "adapt",
    "a point-estimate model without labels",
    cli(
        adapt.main,
        lambda c, t: [
            "--model",
            c["run"] / "gru",
            "--data",
            c["root"] / "ok.csv",
            "--columns",
            c["root"] / "ok.toml",
            "--target",
            "c",
            "--out",
            t / "new",
            "--no-progress",
        ],
    ),
    3,
    "adapts on labelled target seconds",
    may_write=("new",),
)


# ---------------------------------------------------------------------------- the Python API
def _est():
    from dsvb_pyro import Estimator

    return Estimator


row("API", "an unknown method", api(lambda c, t: _est()("nope")), "ConfigError", "unknown method 'nope'", "dsvb+-gru")
row(
    "API",
    "predict before fit",
    api(lambda c, t: _est()("gru").predict(np.zeros((30, 2)))),
    "NotFittedError",
    "not fitted",
)
row(
    "API",
    "predict on measurements of the wrong width",
    api(lambda c, t: _est().load(c["run"] / "gru").predict(np.zeros((30, 3)))),
    "DataError",
    "[30, 3]",
    "expected [T, 2]",
)
row(
    "API",
    "an unknown NaN policy",
    api(lambda c, t: _est().load(c["run"] / "gru").predict(np.zeros((30, 2)), nan="zero")),
    "DataError",
    "nan must be one of error, ffill",
)
row(
    "API",
    "sample_posterior of a point-estimate model",
    api(lambda c, t: _est().load(c["run"] / "gru").sample_posterior(np.zeros((30, 2)), 3)),
    "DataError",
    "point estimate",
)
row(
    "API",
    "calibrate a point-estimate model",
    api(lambda c, t: _est().load(c["run"] / "gru").calibrate(c["ds"], {"osc_rand_30": [(0.0, 10.0)]})),
    "DataError",
    "point estimate",
    "no std to calibrate",
)
row(
    "API",
    "calibrate on seconds without a label",
    api(
        lambda c, t: (
            _est()
            .load(c["run"] / "dsvb+-gru")
            .calibrate(
                __import__("dsvb_pyro").read_table(c["root"] / "ok.csv", c["root"] / "ok.toml"), {"c": [(-5, -1)]}
            )
        )
    ),
    "DataError",
    "no labelled state in the held-out seconds",
)
row(
    "API",
    "calibrate on data of other states",
    api(lambda c, t: _est().load(c["run"] / "dsvb+-gru").calibrate(c["ds"], {"osc_rand_30": [(0.0, 10.0)]})),
    "DataError",
    "the data's measurements",
    "are not the model's",
)
row(
    "API",
    "read_table of a file that does not exist",
    api(lambda c, t: __import__("dsvb_pyro").read_table(t / "no.csv")),
    "DataError",
    "does not exist",
)
row(
    "API",
    "read_table with a columns file that does not exist",
    api(lambda c, t: __import__("dsvb_pyro").read_table(c["root"] / "ok.csv", t / "no.toml")),
    "DataError",
    "does not exist",
)
row(
    "API",
    "convert_logs without measurements",
    api(lambda c, t: __import__("dsvb_pyro").convert_logs(c["bag"], [])),
    "DataError",
    "at least one --measure",
)
row(
    "API",
    "export_estimator in an unknown format",
    api(lambda c, t: __import__("dsvb_pyro").export_estimator(_est().load(c["run"] / "dsvb+-gru"), t / "x", "tflite")),
    "DataError",
    "--format must be one of",
)
row(
    "API",
    "predict_states on data of other measurements",
    api(lambda c, t: __import__("dsvb_pyro").predict_states(_est().load(c["run"] / "gru"), c["ds"])),
    "DataError",
    "are not the model's (u, m)",
)
row(
    "API",
    "a StateEstimator of a point-estimate model",
    api(lambda c, t: __import__("dsvb_pyro").StateEstimator(c["run"] / "gru")),
    "DataError",
    "needs a DSVB checkpoint",
)
row(
    "API",
    "StateEstimator.step of the wrong width",
    api(lambda c, t: __import__("dsvb_pyro").StateEstimator(c["run"] / "dsvb+-gru").step([1.0, 2.0, 3.0])),
    "DataError",
    "expects 2 measurements",
)
row(
    "API",
    "get_scenario of an unknown scenario",
    api(lambda c, t: __import__("dsvb_pyro").get_scenario(9)),
    "DataError",
    "unknown scenario",
)


# ---------------------------------------------------------------------------- report, experiment, simulate
row(
    "report",
    "--check of a report that differs",
    cli(
        report.main,
        lambda c, t: ["--spec", ROOT / "docs/results/report.toml", "--out", write(t / "r.md", "old"), "--check"],
    ),
    3,
    "r.md",
    "is not what",
)
row(
    "report",
    "a spec that does not exist",
    cli(report.main, lambda c, t: ["--spec", t / "none.toml", "--out", t / "r.md"]),
    3,
    "does not exist",
)
row(
    "experiment",
    "experiment with no --out writes under runs/, never into docs/",
    cli(experiment.main, lambda c, t: ["--summary-only", "--no-figures"]),
    3,
    "runs/experiment/runs.csv",
    "run the grid first",
)
row(
    "simulate",
    "simulate --train-len 0",
    cli(simulate.main, lambda c, t: ["--out", t / "d", "--train-len", "0"]),
    2,
    "--train-len",
)
row(
    "simulate",
    "simulate an unknown parameter",
    cli(simulate.main, lambda c, t: ["--out", t / "d", "--set", "stiffnes=3"]),
    2,
    "stiffnes",
    "did you mean",
)


# ---------------------------------------------------------------------------- the test
def _snapshot(folder: Path) -> dict[str, str]:
    out = {}
    for p in folder.rglob("*"):
        if p.is_file() and not p.is_symlink() and not p.name.startswith(".dsvb"):
            out[str(p.relative_to(folder))] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


@pytest.fixture(scope="module")
def files(ctx, tmp_path_factory):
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


@pytest.mark.parametrize("case", ROWS, ids=[r.id for r in ROWS])
def test_a_hostile_input_gets_its_answer_and_loses_nothing(case, files, tmp_path, capsys, monkeypatch):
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


def test_the_table_has_at_least_a_hundred_rows_over_every_command_and_the_api():
    themes = {r.theme for r in ROWS}
    assert len(ROWS) >= 100, len(ROWS)
    assert {"convert", "predict", "export", "stream", "adapt", "API", "report", "simulate", "experiment"} <= themes


def test_files_keep_the_users_umask(tmp_path):
    from dsvb_pyro.files.atomic import write_json

    old = os.umask(0o027)
    try:
        write_json(tmp_path / "a.json", {"x": 1})
    finally:
        os.umask(old)
    assert (tmp_path / "a.json").stat().st_mode & 0o777 == 0o640


def test_docs_reliability_lists_every_row():
    doc = (ROOT / "docs" / "reliability.md").read_text()
    missing = [r.id for r in ROWS if f"| {r.id} |" not in doc]
    assert not missing, missing
