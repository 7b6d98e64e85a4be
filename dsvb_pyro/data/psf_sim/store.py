"""Simulated data on disk: the default folder, writing and reading a simulation, and the cache.

A simulated data folder holds ``new_soro_all.pkl`` (the original pickle
layout), ``psf.parquet`` (the tidy table) and ``simulation.json`` (simulator
version, seed, lengths, configurations, parameters and wall time).
:func:`ensure_simulated` reads the Parquet table back when ``simulation.json``
records the same simulation, and otherwise simulates and writes all three.
"""

from __future__ import annotations

import dataclasses
import json
import time as _time
from pathlib import Path

from ..schema import RobotDataset
from .generate import simulate_psf
from .params import SIMULATOR_VERSION, PSFParams


def default_data_dir(train_len: int = 15000, test_len: int = 3000) -> Path:
    """Where simulated data go by default, relative to the working directory.

    ``data/psf_sim`` at the default lengths, ``data/psf_sim_<train>_<test>``
    otherwise, so that a small preset never overwrites the full-size data.
    """
    base = Path("data") / "psf_sim"
    return base if (train_len, test_len) == (15000, 3000) else base.with_name(f"psf_sim_{train_len}_{test_len}")


def _simulation_record(seed: int, train_len: int, test_len: int, params: PSFParams) -> dict:
    return {
        "simulator_version": SIMULATOR_VERSION,
        "seed": int(seed),
        "train_len": int(train_len),
        "test_len": int(test_len),
        "params": dataclasses.asdict(params),
    }


#: The files a simulated data folder holds.
DATA_FILES = ("new_soro_all.pkl", "psf.parquet", "simulation.json")


def write_simulation(dataset: RobotDataset, out_dir, wall_time_s: float | None = None) -> list[Path]:
    """Write ``new_soro_all.pkl`` (original pickle layout), ``psf.parquet`` (tidy) and ``simulation.json``."""
    from ..psf_pickle import write_psf_pickle
    from ..tidy_writer import write_tidy

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    meta = dataset.meta
    paths = [out / "new_soro_all.pkl", out / "psf.parquet", out / "simulation.json"]
    write_psf_pickle(dataset, paths[0])
    write_tidy(dataset, paths[1])
    P = PSFParams(**meta["params"])
    record = _simulation_record(meta["seed"], meta["train_len"], meta["test_len"], P)
    record["configurations"] = list(dataset.configurations)
    record["wall_time_s"] = None if wall_time_s is None else round(float(wall_time_s), 3)
    from ...files.atomic import write_json

    write_json(paths[2], record)
    return paths


def read_simulation_record(out_dir) -> dict | None:
    """The ``simulation.json`` of a simulated data folder (seed, lengths, parameters, version), or None."""
    path = Path(out_dir) / "simulation.json"
    if not path.is_file():
        return None
    try:
        record = json.loads(path.read_text())
    except (OSError, ValueError):
        return None
    return record if isinstance(record, dict) else None


def ensure_simulated(
    out_dir=None,
    seed: int = 0,
    train_len: int = 15000,
    test_len: int = 3000,
    params: PSFParams = PSFParams(),
    progress: bool = True,
) -> RobotDataset:
    """Return the simulated data set, reading ``out_dir`` if it already holds the same simulation.

    A cache hit needs ``psf.parquet`` and a ``simulation.json`` with the same
    seed, lengths, parameters and simulator version; otherwise the data are
    simulated and all three files are (re)written.
    """
    out = Path(out_dir) if out_dir is not None else default_data_dir()
    parquet = out / "psf.parquet"
    wanted = _simulation_record(seed, train_len, test_len, params)
    if parquet.is_file():
        have = read_simulation_record(out)
        if have is not None and all(have.get(k) == v for k, v in json.loads(json.dumps(wanted)).items()):
            from ..tidy import read_tidy

            if progress:
                print(f"reading simulated PSF data from {parquet}")
            return read_tidy(parquet)
    from ...files.locks import WriterLock

    out.mkdir(parents=True, exist_ok=True)
    with WriterLock(out, folder=True):  # two runs that both need the data: the second waits for none, it is refused
        if progress:
            print(f"simulating PSF data (seed {seed}, {train_len}+{test_len} samples per configuration) into {out} ...")
        t0 = _time.perf_counter()
        ds = simulate_psf(seed=seed, train_len=train_len, test_len=test_len, params=params)
        wall = _time.perf_counter() - t0
        write_simulation(ds, out, wall)
    if progress:
        print(f"simulated in {wall:.1f} s")
    return ds
