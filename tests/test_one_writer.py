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
