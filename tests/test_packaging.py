"""A plain (not editable) install holds every subpackage, and the command lines run from any folder."""

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_a_built_wheel_installs_and_its_commands_run_from_another_folder(tmp_path):
    wheels, site, elsewhere = tmp_path / "wheels", tmp_path / "site", tmp_path / "elsewhere"
    elsewhere.mkdir()
    pip = [sys.executable, "-m", "pip", "--disable-pip-version-check", "-q"]
    subprocess.run(
        [*pip, "wheel", "--no-deps", "--no-build-isolation", "-w", str(wheels), str(ROOT)],
        check=True,
        capture_output=True,
        cwd=tmp_path,
    )
    (wheel,) = wheels.glob("dsvb_pyro-*.whl")
    subprocess.run([*pip, "install", "--no-deps", "--target", str(site), str(wheel)], check=True, capture_output=True)
    # Only the installed copy is importable: the repository is neither the working folder nor on the path.
    env = {**os.environ, "PYTHONPATH": str(site), "PYTHONNOUSERSITE": "1"}
    code = (
        "import dsvb_pyro, dsvb_pyro.estimator, dsvb_pyro.data.psf_sim, dsvb_pyro.evaluation.scores, dsvb_pyro.plots;"
        "import dsvb_pyro.models.native;"  # it reads the C++ of the step loops, shipped beside it
        "print(dsvb_pyro.__file__)"
    )
    where = subprocess.run([sys.executable, "-c", code], env=env, cwd=elsewhere, capture_output=True, text=True)
    assert where.returncode == 0, where.stderr
    assert where.stdout.strip().startswith(str(site)), where.stdout
    for command in ("fit", "experiment", "ppc", "describe", "simulate"):
        r = subprocess.run(
            [sys.executable, "-m", f"dsvb_pyro.{command}", "--help"],
            env=env,
            cwd=elsewhere,
            capture_output=True,
            text=True,
        )
        assert r.returncode == 0 and "usage: python -m dsvb_pyro." + command in r.stdout, (command, r.stderr[-500:])
