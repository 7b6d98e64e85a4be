"""The grid: its data, the runs still to do, and :func:`run_grid`, which runs them and appends their rows.

A finished run appends its rows to the CSV at once, so a grid is resumable: runs whose
(scenario, method, seed, preset) already have rows are skipped. A failed run is logged
(``<out>/failures.log``) and the grid goes on.
"""

from __future__ import annotations

import datetime as _dt
import os
import time
from pathlib import Path

from tqdm.auto import tqdm

from ..data.io import data_file
from ..data.schema import DataError
from ..data.simulator import default_data_dir, ensure_simulated, read_simulation_record
from ..files.locks import WriterLock
from .executors import local_results, ray_results
from .presets import check_overrides, resolve_preset
from .run import first_stage_dir
from .store import append_rows, check_same_data, done_keys, run_alpha, run_dir


def default_data_path(preset_name: str) -> Path:
    """The simulated data a preset uses when no --data is given (as `python -m dsvb_pyro.fit` does)."""
    d = resolve_preset(preset_name).data
    return default_data_dir(d.train_len, d.test_len)


def ensure_data(data: Path | None, preset_name: str, progress: bool = True) -> Path:
    """The data path the workers read: `data`, or the preset's simulated data (simulated once, here)."""
    if data is not None:
        if not Path(data).exists():
            raise DataError(f"data path {str(data)!r} does not exist")
        return Path(data)
    d = resolve_preset(preset_name).data
    out = default_data_path(preset_name)
    ensure_simulated(out, seed=d.sim_seed, train_len=d.train_len, test_len=d.test_len, progress=progress)
    return out


def data_simulator(data_path: Path) -> str:
    """The simulator version of a simulated data folder (its simulation.json), "" for other data."""
    record = read_simulation_record(data_path) if Path(data_path).is_dir() else None
    return str(record.get("simulator_version", "")) if record else ""


def grid_specs(
    scenarios,
    methods,
    seeds,
    preset: str,
    data_path: Path,
    out: Path,
    done: set,
    workers: int,
    trust_pickle: bool | None = None,
    device: str = "cpu",
    table: dict | None = None,
) -> tuple[list[dict], int]:
    """The specs of the runs not in `done` (longest first) and how many were skipped; `table`: the columns,
    source and target of a grid on a table of the user's (its one scenario is store.TABLE_SCENARIO)."""
    specs, skipped = [], 0
    for sc in scenarios:
        for m in methods:
            for s in seeds:
                if (int(sc), m, int(s), preset, run_alpha(m, preset)) in done:
                    skipped += 1
                    continue
                specs.append(
                    {
                        "scenario": int(sc),
                        "method": m,
                        "seed": int(s),
                        "preset": preset,
                        "data": str(data_path),
                        "dir": str(run_dir(out, preset, sc, m, s)),
                        "workers": workers,
                        "trust_pickle": trust_pickle,
                        "device": device,
                        "table": table,
                    }
                )
    # Longest first, so the slow DSVB runs do not end up alone at the tail of the grid.
    specs.sort(key=lambda sp: (not sp["method"].startswith("dsvb"), sp["scenario"], sp["seed"]))
    return with_first_stages(specs), skipped


def with_first_stages(specs: list[dict]) -> list[dict]:
    """Each spec with ``after``: the run folder of the grid's run that is its first stage (dsvb+-gru of the
    same cell for dsvb+-gru-ft, see ``run._reuse_pretraining``), or None. The executors start a run only
    after that one has finished, so that it resumes from it instead of training the same first stage beside it."""
    dirs = {sp["dir"] for sp in specs}
    for sp in specs:
        first = first_stage_dir(Path(sp["dir"]), sp["method"], sp["preset"])
        sp["after"] = str(first) if first is not None and str(first) in dirs else None
    return specs


def _log_failure(out: Path, spec: dict, text: str) -> Path:
    log = Path(out) / "failures.log"
    log.parent.mkdir(parents=True, exist_ok=True)
    stamp = _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds")
    with log.open("a") as f:
        f.write(
            f"=== {stamp} scenario {spec['scenario']} {spec['method']} seed {spec['seed']} preset "
            f"{spec['preset']}\n{text}\n"
        )
    return log


def _label(spec: dict) -> str:
    return f"S{spec['scenario']} {spec['method']} seed {spec['seed']}"


def run_grid(
    scenarios,
    methods,
    seeds,
    preset: str = "fast",
    workers: int | None = None,
    csv_path: Path = Path("runs/experiment/runs.csv"),
    out: Path = Path("runs/experiment"),
    data: Path | None = None,
    progress: bool = True,
    trust_pickle: bool | None = None,
    executor: str = "local",
    ray_options: dict | None = None,
    device: str = "cpu",
    threads: int | None = None,
    table: dict | None = None,
) -> dict:
    """Run the missing runs of the grid; returns {"done": n, "skipped": n, "failed": [labels]}.

    `executor`: "local" (a pool of `workers` processes on this machine) or "ray" (one Ray task per
    run; `ray_options`: address, cpus_per_task, gpus_per_task, num_cpus for a local Ray).

    A pickle as `data` is read only when trusted (`trust_pickle`, or DSVB_TRUST_PICKLE=1), checked here
    before any worker starts."""
    check_overrides(preset, methods)  # a clear error for a bad preset, override or contradiction before anything starts
    with WriterLock(csv_path, folder=False):  # one grid per CSV: a second one is refused, naming the first
        return _run_grid(
            scenarios,
            methods,
            seeds,
            preset,
            workers,
            csv_path,
            out,
            data,
            progress,
            trust_pickle,
            executor,
            ray_options,
            device,
            threads,
            table,
        )


def _run_grid(
    scenarios,
    methods,
    seeds,
    preset,
    workers,
    csv_path,
    out,
    data,
    progress,
    trust_pickle,
    executor,
    ray_options,
    device,
    threads=None,
    table=None,
) -> dict:
    data_path = ensure_data(data, preset, progress=progress)
    data_file(data_path, trust_pickle)
    check_same_data(csv_path, data_simulator(data_path))
    workers = max(1, int(workers or os.cpu_count() or 1))
    specs, skipped = grid_specs(
        scenarios,
        methods,
        seeds,
        preset,
        data_path,
        out,
        done_keys(csv_path),
        workers,
        trust_pickle=trust_pickle,
        device=device,
        table=table,
    )
    result = {"done": 0, "skipped": skipped, "failed": []}
    say = tqdm.write if progress else print
    where = "Ray tasks" if executor == "ray" else f"{min(workers, max(len(specs), 1))} workers"
    say(f"grid: {len(specs)} runs to do, {skipped} already in {csv_path}; {where}; data {data_path}")
    if not specs:
        return result
    t0 = time.perf_counter()
    bar = tqdm(total=len(specs), desc="runs", unit="run", disable=not progress, dynamic_ncols=True)
    runner = (
        ray_results(specs, workers, **(ray_options or {}))
        if executor == "ray"
        else local_results(specs, workers, threads)
    )
    try:
        # The driver alone writes the CSV, one run at a time as it finishes: resuming works the same for any executor.
        for sp, res in runner:
            if "error" in res:
                log = _log_failure(out, sp, res["error"])
                last = res["error"].strip().splitlines()[-1]
                say(f"FAILED {_label(sp)}: {last} (traceback in {log})")
                result["failed"].append(_label(sp))
                bar.set_postfix_str(f"{_label(sp)}: failed", refresh=False)
            else:
                append_rows(csv_path, res["rows"])
                result["done"] += 1
                src, tgt = (r["rmse"] for r in res["rows"])
                post = f"{_label(sp)}: source {src:.4f} target {tgt:.4f} ({res['wall_s']:.0f} s)"
                bar.set_postfix_str(post, refresh=False)
                if not progress:
                    print(post, flush=True)
            bar.update(1)
    finally:
        runner.close()  # ends the workers or cancels the Ray tasks still queued (Ctrl-C)
        bar.close()
    result["wall_s"] = time.perf_counter() - t0
    say(
        f"grid: {result['done']} runs done, {len(result['failed'])} failed, {skipped} skipped, wall time "
        f"{result['wall_s']:.0f} s"
    )
    return result
