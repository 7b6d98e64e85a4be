"""What `simulate` does: the six PSF configurations simulated, then written as tables (the default data
layout) or as robot logs (one ROS bag per configuration and split, for the walkthrough), into a folder
that holds no data already unless ``--overwrite`` says to replace it."""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path

from ..config import parse_assignments
from ..data.logs.demo import demo_specs, write_bag
from ..data.psf_sim.store import DATA_FILES
from ..data.schema import DataError
from ..data.simulator import SIMULATOR_VERSION, PSFParams, simulate_psf, write_simulation
from ..runs.folder import RefusedError, Writing, lock_run

FORMATS = ("tables", "ros2", "ros2-mcap", "ros1")


@dataclass
class SimulateResult:
    paths: list
    configurations: tuple
    recordings: int
    sim_s: float
    total_s: float


def parse_params(overrides) -> PSFParams:
    """PSFParams with ``NAME=VALUE`` overrides; ConfigError/DataError with one clear line on a bad one."""
    defaults = dataclasses.asdict(PSFParams())
    changes = parse_assignments(overrides, defaults, "a PSFParams parameter", list_choices=False)
    return dataclasses.replace(PSFParams(), **changes)  # validate() names a value outside its range


def _bag_name(cfg: str, split: str, fmt: str) -> str:
    return f"{cfg}_{split.lower()}" + (".bag" if fmt == "ros1" else "")


def _sources_toml(dataset) -> str:
    lines = [
        "# The source mapping of the bags python -m dsvb_pyro.simulate --format wrote (dsvb convert --columns FILE).",
        "[sources]",
    ]
    specs = demo_specs(
        dataset.measurement_names,
        dataset.measurement_units,
        dataset.state_names,
        dataset.state_units,
        dataset.state_groups,
    )
    for role in ("measure", "state"):
        lines.append(f"{role} = [" + ", ".join(f'"{text}"' for r, text in specs if r == role) + "]")
    lines.append("rate = 10.0")
    return "\n".join(lines) + "\n"


@dataclass
class SimulateRequest:
    """Which data to simulate where: the options of `python -m dsvb_pyro.simulate`, one field each."""

    out: Path
    seed: int = 0
    train_len: int = 15000
    test_len: int = 3000
    format: str = "tables"
    overrides: tuple = ()  # NAME=VALUE simulator parameters (--set)
    overwrite: bool = False


def run(req: SimulateRequest) -> SimulateResult:
    fmt = req.format
    if fmt not in FORMATS:
        raise DataError(f"--format must be one of {', '.join(FORMATS)}, got {fmt!r}")
    params = parse_params(req.overrides)
    out = Path(req.out)
    if out.exists() and not out.is_dir():
        raise RefusedError(f"--out {out}: is a file, not a folder")
    with lock_run(out) as lock:  # before the checks: a second writer is refused before it simulates
        known = DATA_FILES if fmt == "tables" else None
        held = [p.name for p in out.iterdir() if not p.name.startswith(".")] if out.is_dir() else []
        if held and not req.overwrite:
            raise RefusedError(
                f"--out {out} holds {', '.join(sorted(held)[:3])}{' ...' if len(held) > 3 else ''}: pass "
                "--overwrite to replace simulated data there, or choose another --out"
            )
        if held and fmt != "tables":
            raise RefusedError(
                f"--out {out} is not empty: bags are written into an empty folder only (choose another --out)"
            )
        foreign = [n for n in held if n not in DATA_FILES]
        if held and foreign:
            raise RefusedError(
                f"--out {out} holds {', '.join(sorted(foreign)[:3])}, which simulate did not write: "
                "--overwrite replaces simulated data only; choose another --out"
            )
        t0 = time.perf_counter()
        dataset = simulate_psf(seed=req.seed, train_len=req.train_len, test_len=req.test_len, params=params)
        sim_s = time.perf_counter() - t0
        with Writing(out, overwrite=req.overwrite, known=known, lock=lock) as folder:
            if fmt == "tables":
                paths = write_simulation(dataset, out, wall_time_s=sim_s)
            else:
                storage = {"ros2": "sqlite3", "ros2-mcap": "mcap", "ros1": "ros1"}[fmt]
                paths = []
                for i, ((cfg, split), rec) in enumerate(dataset.recordings.items()):
                    paths.append(
                        write_bag(
                            rec,
                            dataset.measurement_names,
                            out / _bag_name(cfg, split, fmt),
                            storage=storage,
                            seed=req.seed + i,
                        )
                    )
                (out / "sources.toml").write_text(_sources_toml(dataset))
                paths.append(out / "sources.toml")
            folder.record(*[p for p in paths if p.is_file()])
        return SimulateResult(paths, dataset.configurations, len(dataset.recordings), sim_s, time.perf_counter() - t0)


__all__ = ["FORMATS", "SIMULATOR_VERSION", "SimulateResult", "parse_params", "run"]
