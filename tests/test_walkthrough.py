"""docs/walkthrough.md as a test: every command it shows runs, in order, and prints what the page says it
prints (the lines that do not depend on the CPU's rounding)."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOC = ROOT / "docs" / "walkthrough.md"


def _blocks(kind: str) -> list[str]:
    return re.findall(rf"```{kind}\n(.*?)```", DOC.read_text(), re.S)


def _commands() -> list[str]:
    out = []
    for block in _blocks("bash"):
        for cmd in block.replace("\\\n", " ").splitlines():
            if cmd.strip():
                out.append(cmd.strip())
    return out


def _in_process(cmd: str, cwd: Path, capsys) -> tuple[int, str, str]:
    """`dsvb ...` run as the `dsvb` entry point runs it, in this process (a process each would spend most of
    the page's time importing torch), in `cwd`; its exit code, stdout and stderr."""
    import shlex

    from dsvb_pyro.cli import dispatch

    old = os.getcwd()
    os.chdir(cwd)
    try:
        capsys.readouterr()
        rc = dispatch.main(shlex.split(cmd)[1:])
    finally:
        os.chdir(old)
    out, err = capsys.readouterr()
    return rc, out, err


def test_the_walkthrough_runs_as_written(tmp_path, capsys):
    pytest.importorskip("onnxruntime", reason="the deploy extra (pip install 'dsvb_pyro[deploy]')")
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    # the rows the stream step reads: the first 40 samples of the new configuration, flex and pressure
    commands = _commands()
    assert [c.split()[1] for c in commands] == [
        "simulate",
        "convert",
        "convert",
        "describe",
        "fit",
        "predict",
        "convert",
        "adapt",
        "export",
        "stream",
    ]
    outputs = []
    for cmd in commands:
        if cmd.startswith("dsvb stream"):
            code = (
                "import pandas as pd; f = pd.read_parquet('new_gripper.parquet'); "
                "f[['flex', 'pressure']].head(40).to_csv('rows.csv', header=False, index=False)"
            )
            subprocess.run([sys.executable, "-c", code], cwd=tmp_path, check=True, env=env)
        if "<" in cmd:  # a shell's redirection: the command in a shell, as the page shows it
            argv = cmd.replace("dsvb ", f"{sys.executable} -m dsvb_pyro ", 1)
            r = subprocess.run(argv, shell=True, cwd=tmp_path, capture_output=True, text=True, env=env, timeout=600)
            rc, out, err = r.returncode, r.stdout, r.stderr
        else:
            rc, out, err = _in_process(cmd, tmp_path, capsys)
        assert rc == 0, (cmd, out[-2000:], err[-3000:])
        assert "Traceback" not in err, err
        outputs.append(out)
    by_command = dict(zip(commands, outputs))
    doc = DOC.read_text()
    for cmd, out in by_command.items():  # lines of the page's output that are the same on every CPU
        for line in out.splitlines():
            if line.startswith(
                (
                    "table:",
                    "columns:",
                    "converted ",
                    "states:",
                    "model:",
                    "target:",
                    "adapting:",
                    "exported:",
                    "inputs:",
                    "  /",
                )
            ):
                assert line[:150] in doc, (cmd, line)
    assert len(by_command[commands[-1]].splitlines()) == 41  # the header and one line per row
    (onnx_code,) = _blocks("python")
    r = subprocess.run(
        [sys.executable, "-c", onnx_code], cwd=tmp_path, capture_output=True, text=True, env=env, timeout=300
    )
    assert r.returncode == 0, r.stderr
    assert re.match(r"after 100 steps: force_x = -?\d\.\d{4} \+- \d\.\d{4} N", r.stdout), r.stdout
