"""Two writers into one run folder: the lock comes before the check, so the second is refused at once."""

import json
import os
import subprocess
import sys
import textwrap
import time

from dsvb_pyro import Estimator
from dsvb_pyro.runs.folder import MANIFEST


def test_a_second_fit_during_the_firsts_slow_data_load_is_refused_and_the_run_is_intact(smoke_data_dir, tmp_path):
    out = tmp_path / "X"
    slow = textwrap.dedent(f"""
        import sys, time
        import dsvb_pyro.workflows.fit as f
        real = f.load_data
        def slow_load(*a, **k):
            print("loading", flush=True)
            time.sleep(6)  # a large table
            return real(*a, **k)
        f.load_data = slow_load
        from dsvb_pyro import fit
        sys.exit(fit.main(["--preset", "smoke", "--data", {str(smoke_data_dir)!r}, "--method", "gru",
                           "--epochs", "2", "--out", {str(out)!r}, "--no-progress"]))
    """)
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    first = subprocess.Popen(
        [sys.executable, "-c", slow], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env
    )
    assert first.stdout.readline().strip() == "loading"
    time.sleep(0.3)
    second = subprocess.run(
        [
            sys.executable,
            "-m",
            "dsvb_pyro.fit",
            "--preset",
            "smoke",
            "--data",
            str(smoke_data_dir),
            "--method",
            "gru",
            "--epochs",
            "1",
            "--out",
            str(out),
            "--no-progress",
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert second.returncode == 3, second.stderr
    assert "is being written by process" in second.stderr and str(first.pid) in second.stderr
    rest, err = first.communicate(timeout=300)
    assert first.returncode == 0, err
    # the finished run is the first writer's, whole: every file of its manifest there, its model of 2 epochs
    listed = json.loads((out / MANIFEST).read_text())["files"]
    assert {"config.json", "metrics.json", "gru/model.pt"} <= set(listed)
    assert all((out / name).is_file() for name in listed)
    assert Estimator.load(out / "gru").meta["epochs_completed"] == 2
    assert "gru" in json.loads((out / "metrics.json").read_text())["results"]


def _run_files(out, names, text="old"):
    from dsvb_pyro.runs.folder import Writing

    with Writing(out) as w:
        for n in names:
            (out / n).parent.mkdir(parents=True, exist_ok=True)
            (out / n).write_text(text)
        w.record(*names)


def _stopped(out, **kw):
    """A Writing of `out` that writes a new fingerprint and is interrupted before its first checkpoint."""
    from dsvb_pyro.runs.folder import Writing

    w = Writing(out, **kw)
    try:
        with w:
            (out / "fingerprint.json").write_text("new")
            w.record("fingerprint.json")
            raise KeyboardInterrupt
    except KeyboardInterrupt:
        pass
    return w


def test_a_run_stopped_before_its_first_checkpoint_leaves_what_the_folder_held_and_says_what_to_do(tmp_path):
    fresh = _stopped(tmp_path / "fresh")
    assert not (tmp_path / "fresh" / "fingerprint.json").exists()  # nothing that --resume would trip over
    assert "nothing to resume" in fresh.interrupted_line()

    names = ["fingerprint.json", "gru/checkpoint.pt", "gru/model.pt"]
    _run_files(tmp_path / "old", names)
    replaced = _stopped(tmp_path / "old", overwrite=True)
    assert all((tmp_path / "old" / n).read_text() == "old" for n in names)  # the old run, byte for byte
    assert not (tmp_path / "old" / ".previous-run").exists()
    assert "rerun with --overwrite" in replaced.interrupted_line()

    _run_files(tmp_path / "resumed", names)
    resumed = _stopped(tmp_path / "resumed")
    assert (tmp_path / "resumed" / "gru" / "checkpoint.pt").read_text() == "old"
    assert resumed.interrupted_line() is None  # its checkpoint is there: the command's --resume line holds


def test_a_killed_replacement_is_put_back_by_the_next_writer(tmp_path, capsys):
    from dsvb_pyro.runs.folder import Writing, check

    names = ["fingerprint.json", "gru/checkpoint.pt", "gru/model.pt"]
    _run_files(tmp_path, names)
    w = Writing(tmp_path, overwrite=True).__enter__()  # killed: never left
    (tmp_path / "fingerprint.json").write_text("new")
    (tmp_path / "dsvb-gru").mkdir()
    (tmp_path / "dsvb-gru" / "history.json").write_text("[]")
    w.record("fingerprint.json", "dsvb-gru/history.json")
    w.lock.release()
    assert not (tmp_path / "gru" / "model.pt").exists()
    check(tmp_path, names, resume=True, overwrite=False, checkpoints=["gru/checkpoint.pt"])  # resumable again
    assert all((tmp_path / n).read_text() == "old" for n in names)
    assert not (tmp_path / "dsvb-gru" / "history.json").exists() and not (tmp_path / ".previous-run").exists()
    assert "the old run is back as it was" in capsys.readouterr().err


def test_an_interruption_line_set_by_the_run_replaces_the_commands_advice(capsys):
    from dsvb_pyro.cli.exits import INTERRUPTED, TERMINATED, Terminated, guarded

    def stop(exc):
        def body():
            raise exc

        return body

    advice = "interrupted: the last finished epoch is in the checkpoint; rerun with --resume"
    assert guarded(stop(KeyboardInterrupt()), interrupted=advice) == INTERRUPTED
    assert capsys.readouterr().err.strip() == advice
    assert guarded(stop(KeyboardInterrupt("rerun with --overwrite")), interrupted=advice) == INTERRUPTED
    assert capsys.readouterr().err.strip() == "interrupted: rerun with --overwrite"
    assert guarded(stop(Terminated("nothing to resume")), interrupted=advice) == TERMINATED
    assert capsys.readouterr().err.strip() == "terminated (SIGTERM): nothing to resume"
