"""`python -m dsvb_pyro.experiment`: the paper's Table I over scenarios x methods x seeds.

    python -m dsvb_pyro.experiment [--scenarios 1 2 3 4] [--methods gru lstm dsvb-gru ...]
        [--seeds 0 1 2 3 4] [--preset fast] [--workers N] [--csv docs/results/table1_runs.csv]
        [--out runs/experiment] [--figures docs/figures] [--summary-only] [--data PATH]
        [--scaling paper|standard|minmax] [--window N|Ns] [--stride N|Ns] [--eval-stride N|Ns]

The grid reproduces the paper, so its scaling defaults to the paper's convention
(min-max on the first source configuration's Train split, clipped), recorded in
the CSV's preset column as ``fast+scaling=paper``; ``--scaling standard`` runs it
with the default of ``python -m dsvb_pyro.fit``. Window settings given in seconds
are converted with the data's sampling interval and recorded in samples.

Every (scenario, method, seed) is one run in a local worker process (one torch
thread each). A finished run appends one row per domain (source, target) to the
CSV at once, so the grid is resumable: runs whose (scenario, method, seed,
preset) already have rows are skipped. A failed run is reported (traceback in
``<out>/failures.log``) and the grid goes on. Each run leaves its training
history (``history.json``), its model (``model.pt``), its metrics and its
last-epoch checkpoint in ``<out>/<preset>/<scenario>/<method>/seed<k>/``, so a
killed run resumes from its last finished epoch and figures can be redrawn
without retraining (``--summary-only``).

The summary (``table1.md``, ``table1.tex`` next to ``table1_runs.csv``; in
general named after the CSV, see :func:`summary_stem`) gives the scaled RMSE
of all states as mean +- std (sample std, ddof=1) over seeds per scenario, method
and domain, and the ratios target/source and method/GRU.
"""

from __future__ import annotations

import argparse
import csv
import datetime as _dt
import json
import os
import platform
import sys
import time
import traceback
from pathlib import Path

from .atomic import write_json
from .data_options import add_trust_option, add_window_options
from .device import device_arg
from .exits import Parser, EXPERIMENT_EPILOG, RUNS_FAILED, float_range, guarded, int_range, positive_int, seed_type
from .methods import DISPLAY_ORDER as METHOD_ORDER, DSVB_PLUS_ALPHA, LABELS, TABLE1_METHODS, get_spec

METHODS = LABELS
METRICS = ("rmse", "rmse_force", "rmse_markers", "rmse_force_phys", "rmse_markers_phys")
COLUMNS = (
    "scenario", "method", "seed", "domain", *METRICS, "preset", "wall_s", "train_s", "epochs",
    "scenario_name", "samples", "data", "simulator", "date", "host", "cpu", "cpus", "workers", "torch", "version", "device",
)
KEY = ("scenario", "method", "seed", "preset")

# The paper's Table I (mean, std over five runs; the paper does not state on what scale its RMSE is).
PAPER_TABLE1 = {
    "lstm": [(0.952, 0.024, 2.678, 0.074), (0.448, 0.014, 1.087, 0.026), (0.939, 0.032, 1.564, 0.028), (0.883, 0.009, 1.522, 0.022)],
    "dsvb-lstm": [(1.237, 0.053, 0.961, 0.017), (0.594, 0.034, 0.680, 0.049), (1.187, 0.021, 1.005, 0.014), (0.925, 0.046, 1.058, 0.038)],
    "gru": [(0.939, 0.024, 2.863, 0.065), (0.442, 0.013, 1.096, 0.012), (0.915, 0.031, 1.577, 0.040), (0.890, 0.022, 1.487, 0.020)],
    "dsvb-gru": [(1.179, 0.009, 0.940, 0.025), (0.551, 0.017, 0.673, 0.049), (1.157, 0.069, 0.986, 0.017), (0.886, 0.026, 1.021, 0.044)],
}


class ExperimentError(ValueError):
    """A bad argument of the grid; the message says which."""


# ============================================================================ the grid
def preset_label(name: str, overrides: dict | None = None) -> str:
    """The `preset` column of a run: the preset's name, then `+field=value` per training override (sorted)."""
    return "+".join([name, *(f"{k}={v}" for k, v in sorted((overrides or {}).items()))])


def _override_fields() -> dict:
    """Settings `--set` may change: name -> (section, default). `rnn` is the method's, not a setting."""
    import dataclasses

    from .config import ModelConfig, TrainConfig

    fields = {}
    for section, cls in (("model", ModelConfig), ("train", TrainConfig)):
        defaults = cls()
        for f in dataclasses.fields(cls):
            if f.name != "rnn" and not isinstance(getattr(defaults, f.name), tuple):
                fields[f.name] = (section, getattr(defaults, f.name))
    return fields


def parse_overrides(items) -> dict:
    """`["adv_weight=10", "decoder_memory=false"]` -> {"adv_weight": 10.0, "decoder_memory": False},
    typed as the TrainConfig / ModelConfig fields they name."""
    from .config import ConfigError, parse_assignments

    defaults = {k: default for k, (_, default) in _override_fields().items()}
    try:
        return parse_assignments(items, defaults, "a training or model setting")
    except ConfigError as exc:
        raise ExperimentError(str(exc)) from None


def split_overrides(over: dict) -> dict:
    """{"adv_weight": 10.0, "decoder_memory": False} -> {"train": {...}, "model": {...}} for config.with_overrides."""
    fields = _override_fields()
    out = {"model": {}, "train": {}}
    for k, v in over.items():
        out[fields[k][0]][k] = v
    return out


def resolve_preset(label: str):
    """The Preset a `preset` column names: `fast`, or `fast+adv_weight=10.0+...` (see :func:`preset_label`)."""
    from .config import get_preset, with_overrides

    name, *items = label.split("+")
    base = get_preset(name)
    over = parse_overrides(items)
    return with_overrides(base, **split_overrides(over)) if over else base


def figure_tag(preset: str) -> str:
    """A preset label as it appears in figure names: without the grid's default ``scaling=paper``."""
    return "+".join(part for part in preset.split("+") if part != "scaling=paper")


def run_dir(out: Path, preset: str, scenario: int, method: str, seed: int) -> Path:
    return Path(out) / preset / str(scenario) / method / f"seed{seed}"


def default_data_path(preset_name: str) -> Path:
    """The simulated data a preset uses when no --data is given (as `python -m dsvb_pyro.fit` does)."""
    from .data.simulator import default_data_dir

    d = resolve_preset(preset_name).data
    return default_data_dir(d.train_len, d.test_len)


def ensure_data(data: Path | None, preset_name: str, progress: bool = True) -> Path:
    """The data path the workers read: `data`, or the preset's simulated data (simulated once, here)."""
    if data is not None:
        if not Path(data).exists():
            from .data.schema import DataError

            raise DataError(f"data path {str(data)!r} does not exist")
        return Path(data)
    from .data.simulator import ensure_simulated

    d = resolve_preset(preset_name).data
    out = default_data_path(preset_name)
    ensure_simulated(out, seed=d.sim_seed, train_len=d.train_len, test_len=d.test_len, progress=progress)
    return out


def read_runs(csv_path: Path):
    """The CSV as a DataFrame (empty with the standard columns if absent)."""
    import pandas as pd

    p = Path(csv_path)
    if not p.is_file() or p.stat().st_size == 0:
        return pd.DataFrame(columns=list(COLUMNS))
    return pd.read_csv(p)


def done_keys(csv_path: Path) -> set:
    df = read_runs(csv_path)
    if df.empty:
        return set()
    return {(int(r.scenario), str(r.method), int(r.seed), str(r.preset)) for r in df[list(KEY)].itertuples(index=False)}


def data_simulator(data_path: Path) -> str:
    """The simulator version of a simulated data folder (its simulation.json), "" for other data."""
    from .data.simulator import read_simulation_record

    record = read_simulation_record(data_path) if Path(data_path).is_dir() else None
    return str(record.get("simulator_version", "")) if record else ""


def check_same_data(csv_path: Path, simulator: str) -> None:
    """Refuse to add runs on other data to a CSV: its means would mix two data sets (e.g. simulator 1.1.0 and 1.2.0)."""
    df = read_runs(csv_path)
    if df.empty:
        return
    if "simulator" not in df.columns:  # written before 0.3.0
        have = {"unknown (rows written before dsvb_pyro 0.3.0)"}
    else:  # an empty cell (read as NaN): data that were not simulated
        have = {v or "none (not simulated)" for v in df["simulator"].fillna("").astype(str)}
    now = simulator or "none (not simulated)"
    if have != {now}:
        raise ExperimentError(
            f"{csv_path} holds runs on data of simulator {', '.join(sorted(have))}; these data are simulator {now}: "
            "pass another --csv and --out, or move them aside"
        )


def append_rows(csv_path: Path, rows: list[dict]) -> None:
    """Append rows (header first if the file is new), flushed and fsynced; existing header order wins."""
    p = Path(csv_path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fields = list(COLUMNS)
    new = not p.is_file() or p.stat().st_size == 0
    if not new:
        with p.open(newline="") as f:
            header = next(csv.reader(f), None)
        if header:
            fields = header
    with p.open("a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
        if new:
            w.writeheader()
        for r in rows:
            w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in fields})
        f.flush()
        os.fsync(f.fileno())


def _cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _worker_init() -> None:
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    import torch

    torch.set_num_threads(1)


_PREP_CACHE: dict = {}


def _prepared(data: str, scenario: int, preset_name: str, trust_pickle: bool | None = None):
    """Scaled windows per (data, scenario, preset), cached in the worker (the last one only)."""
    from .data.io import load_dataset
    from .data.scenarios import get_scenario
    from .pipeline import prepare

    key = (data, scenario, preset_name)
    if key not in _PREP_CACHE:
        _PREP_CACHE.clear()
        _PREP_CACHE[key] = prepare(load_dataset(data, trust_pickle=trust_pickle), get_scenario(scenario), resolve_preset(preset_name))
    return _PREP_CACHE[key]


def run_one(spec: dict) -> dict:
    """Train, save and evaluate one (scenario, method, seed); returns {"rows": [...]} or {"error": traceback}.

    Runs in a worker process; never raises (the parent reports errors).
    """
    t0 = time.perf_counter()
    try:
        import dataclasses

        import torch

        from . import __version__
        from .estimator import Estimator

        method = spec["method"]
        get_spec(method)  # an unknown label fails here, naming the choices
        # A copy: active labelling (label_select=uncertain) labels its own copy, never the worker's cache.
        prep = dataclasses.replace(_prepared(spec["data"], spec["scenario"], spec["preset"], spec.get("trust_pickle")))
        out = Path(spec["dir"])
        out.mkdir(parents=True, exist_ok=True)
        model = Estimator(method, preset=prep.preset, seed=spec["seed"], device=spec.get("device", "cpu"))
        model.fit_prepared(prep, out_dir=out, resume=True, progress=False)
        device = model.device
        model.meta.update(data=spec["data"], experiment_method=method)
        metrics = model.evaluate()
        model.save(out)
        write_json(out / "history.json", model.fit_state.history, indent=1)
        write_json(out / "metrics.json", metrics)
        wall = time.perf_counter() - t0
        common = {
            "scenario": spec["scenario"], "method": method, "seed": spec["seed"], "preset": spec["preset"],
            "wall_s": round(wall, 2), "train_s": round(model.meta["train_seconds"], 2), "epochs": model.meta["epochs_completed"],
            "scenario_name": prep.scenario.name, "data": spec["data"], "simulator": prep.dataset.meta.get("simulator_version", ""),
            "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
            "host": platform.node(), "cpu": _cpu_name(), "cpus": os.cpu_count(), "workers": spec.get("workers"),
            "torch": torch.__version__, "version": __version__, "device": str(device),
        }
        rows = []
        for domain in ("source", "target"):
            m = metrics[domain]
            samples = sum(c["samples"] for c in metrics["configurations"].values() if c["domain"] == domain)
            rows.append({**common, "domain": domain, "samples": samples, **{k: m.get(k) for k in METRICS}})
        return {"rows": rows, "wall_s": wall}
    except Exception:  # noqa: BLE001 - the parent reports it and the grid goes on
        return {"error": traceback.format_exc(), "wall_s": time.perf_counter() - t0}


def _local_results(specs: list[dict], workers: int):
    """(spec, result) per run as it finishes, from a pool of local worker processes (one torch thread each)."""
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    import multiprocessing as mp

    pool = ProcessPoolExecutor(max_workers=min(workers, len(specs)), mp_context=mp.get_context("spawn"), initializer=_worker_init)
    try:
        pending = {pool.submit(run_one, sp): sp for sp in specs}
        while pending:
            finished, _ = wait(pending, return_when=FIRST_COMPLETED)
            for fut in finished:
                sp = pending.pop(fut)
                try:
                    res = fut.result()
                except Exception:  # noqa: BLE001 - e.g. a worker killed by the OS (BrokenProcessPool)
                    res = {"error": traceback.format_exc()}
                yield sp, res
    except BaseException:
        # Stop at once (Ctrl-C): drop the queued runs and end the workers (their last finished epoch is checkpointed).
        procs = list((getattr(pool, "_processes", None) or {}).values())
        pool.shutdown(wait=False, cancel_futures=True)
        for proc in procs:
            proc.terminate()
        raise
    pool.shutdown(wait=True)


def _run_one_in_ray(spec: dict) -> dict:
    """A Ray task: one run, one torch thread per CPU the task holds."""
    import ray

    cpus = max(1, int(round(ray.get_runtime_context().get_assigned_resources().get("CPU", 1))))
    os.environ["OMP_NUM_THREADS"] = str(cpus)
    import torch

    torch.set_num_threads(cpus)
    return run_one(spec)


def _ray_results(specs: list[dict], workers: int, address: str | None = None, cpus_per_task: float = 1.0,
                 gpus_per_task: float = 0.0, num_cpus: int | None = None, object_store_memory: int | None = None):
    """(spec, result) per run as it finishes, each run a Ray task on the cluster at `address`
    (None: a local Ray with `num_cpus`, default `workers`, and `object_store_memory` bytes, default Ray's).
    A task that fails is reported, and the grid goes on. Runs pass only small dicts, so the object store
    can be small."""
    try:
        import ray
    except ImportError:
        raise ExperimentError("--executor ray needs Ray: pip install -e '.[ray]'") from None
    started = not ray.is_initialized()
    if started:
        if address:
            ray.init(address=address, log_to_driver=False)
        else:
            ray.init(num_cpus=num_cpus or workers, object_store_memory=object_store_memory, log_to_driver=False,
                     include_dashboard=False)
    task = ray.remote(num_cpus=cpus_per_task, num_gpus=gpus_per_task, max_retries=0)(_run_one_in_ray)
    pending = {task.remote(sp): sp for sp in specs}
    try:
        while pending:
            ready, _ = ray.wait(list(pending), num_returns=1)
            sp = pending.pop(ready[0])
            try:
                res = ray.get(ready[0])
            except Exception:  # noqa: BLE001 - a worker that died, a task the cluster could not run
                res = {"error": traceback.format_exc()}
            yield sp, res
    except BaseException:
        for ref in pending:
            ray.cancel(ref, force=True)
        raise
    finally:
        if started:
            ray.shutdown()


def _log_failure(out: Path, spec: dict, text: str) -> Path:
    log = Path(out) / "failures.log"
    log.parent.mkdir(parents=True, exist_ok=True)
    stamp = _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")
    with log.open("a") as f:
        f.write(f"=== {stamp} scenario {spec['scenario']} {spec['method']} seed {spec['seed']} preset {spec['preset']}\n{text}\n")
    return log


def _label(spec: dict) -> str:
    return f"S{spec['scenario']} {spec['method']} seed {spec['seed']}"


def run_grid(
    scenarios,
    methods,
    seeds,
    preset: str = "fast",
    workers: int | None = None,
    csv_path: Path = Path("docs/results/table1_runs.csv"),
    out: Path = Path("runs/experiment"),
    data: Path | None = None,
    progress: bool = True,
    trust_pickle: bool | None = None,
    executor: str = "local",
    ray_options: dict | None = None,
    device: str = "cpu",
) -> dict:
    """Run the missing runs of the grid; returns {"done": n, "skipped": n, "failed": [labels]}.

    `executor`: "local" (a pool of `workers` processes on this machine) or "ray" (one Ray task per
    run; `ray_options`: address, cpus_per_task, gpus_per_task, num_cpus for a local Ray).

    A pickle as `data` is read only when trusted (`trust_pickle`, or DSVB_TRUST_PICKLE=1), checked here
    before any worker starts."""
    from .data_options import data_file

    from tqdm.auto import tqdm

    resolve_preset(preset)  # a clear error for a bad preset name or override before anything starts
    data_path = ensure_data(data, preset, progress=progress)
    data_file(data_path, trust_pickle)
    check_same_data(csv_path, data_simulator(data_path))
    workers = max(1, int(workers or os.cpu_count() or 1))
    done = done_keys(csv_path)
    specs, skipped = [], 0
    for sc in scenarios:
        for m in methods:
            for s in seeds:
                if (int(sc), m, int(s), preset) in done:
                    skipped += 1
                    continue
                specs.append({
                    "scenario": int(sc), "method": m, "seed": int(s), "preset": preset, "data": str(data_path),
                    "dir": str(run_dir(out, preset, sc, m, s)), "workers": workers, "trust_pickle": trust_pickle,
                    "device": device,
                })
    # Longest first, so the slow DSVB runs do not end up alone at the tail of the grid.
    specs.sort(key=lambda sp: (not sp["method"].startswith("dsvb"), sp["scenario"], sp["seed"]))
    result = {"done": 0, "skipped": skipped, "failed": []}
    say = tqdm.write if progress else print
    where = "Ray tasks" if executor == "ray" else f"{min(workers, max(len(specs), 1))} workers"
    say(f"grid: {len(specs)} runs to do, {skipped} already in {csv_path}; {where}; data {data_path}")
    if not specs:
        return result
    t0 = time.perf_counter()
    bar = tqdm(total=len(specs), desc="runs", unit="run", disable=not progress, dynamic_ncols=True)
    runner = _ray_results(specs, workers, **(ray_options or {})) if executor == "ray" else _local_results(specs, workers)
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
    say(f"grid: {result['done']} runs done, {len(result['failed'])} failed, {skipped} skipped, wall time {result['wall_s']:.0f} s")
    return result


# ============================================================================ summary
def summarize(df):
    """Long table: preset, scenario, method, domain, n, mean, std (ddof=1) of each metric over seeds."""
    import pandas as pd

    if df.empty:
        return pd.DataFrame(columns=["preset", "scenario", "method", "domain", "n"])
    df = df.copy()
    df["scenario"] = df["scenario"].astype(int)
    metrics = [m for m in METRICS if m in df.columns]
    # One row per run and domain (a CSV edited by hand could repeat one; the last one counts).
    df = df.drop_duplicates(subset=[*KEY, "domain"], keep="last")
    g = df.groupby(["preset", "scenario", "method", "domain"], sort=False)
    out = g.size().rename("n").to_frame()
    for m in metrics:
        vals = pd.to_numeric(df[m], errors="coerce")
        gm = vals.groupby([df["preset"], df["scenario"], df["method"], df["domain"]])
        out[f"{m}_mean"] = gm.mean()
        out[f"{m}_std"] = gm.std(ddof=1)
    out = out.reset_index()
    order = {m: i for i, m in enumerate(METHOD_ORDER)}
    out["_o"] = out["method"].map(lambda m: order.get(m, len(order)))
    out = out.sort_values(["preset", "scenario", "_o", "method", "domain"]).drop(columns="_o").reset_index(drop=True)
    return out


def _cell(mean, std, n, digits=4) -> str:
    import math

    if mean is None or (isinstance(mean, float) and math.isnan(mean)):
        return ""
    if n is None or n < 2 or std is None or (isinstance(std, float) and math.isnan(std)):
        return f"{mean:.{digits}f} (n={n})"
    return f"{mean:.{digits}f} ± {std:.{digits}f}"


def paper_table(long, preset: str, metric: str = "rmse"):
    """Rows = methods, columns = S<k> source / S<k> target, cells "mean ± std" (the paper's Table I form)."""
    import pandas as pd

    sub = long[long["preset"] == preset]
    scen = sorted(sub["scenario"].unique())
    methods = [m for m in METHOD_ORDER if m in set(sub["method"])] + sorted(set(sub["method"]) - set(METHOD_ORDER))
    rows = []
    for m in methods:
        row = {"method": m}
        for s in scen:
            for d in ("source", "target"):
                r = sub[(sub.method == m) & (sub.scenario == s) & (sub.domain == d)]
                row[f"S{s} {d}"] = _cell(r[f"{metric}_mean"].iloc[0], r[f"{metric}_std"].iloc[0], int(r["n"].iloc[0])) if len(r) else ""
        rows.append(row)
    return pd.DataFrame(rows).set_index("method") if rows else pd.DataFrame()


def ratio_table(long, preset: str, metric: str = "rmse"):
    """Per method and scenario: target/source, target/GRU target, source/GRU source (ratios of means)."""
    import pandas as pd

    sub = long[long["preset"] == preset]
    mean = {(r.scenario, r.method, r.domain): getattr(r, f"{metric}_mean") for r in sub.itertuples(index=False)}
    scen = sorted(sub["scenario"].unique())
    methods = [m for m in METHOD_ORDER if m in set(sub["method"])] + sorted(set(sub["method"]) - set(METHOD_ORDER))

    def div(a, b):
        return round(a / b, 3) if a is not None and b is not None and b == b and b != 0 else None

    rows = []
    for m in methods:
        row = {"method": m}
        for s in scen:
            src, tgt = mean.get((s, m, "source")), mean.get((s, m, "target"))
            row[f"S{s} target/source"] = div(tgt, src)
            row[f"S{s} target/GRU"] = div(tgt, mean.get((s, "gru", "target")))
            row[f"S{s} source/GRU"] = div(src, mean.get((s, "gru", "source")))
        rows.append(row)
    return pd.DataFrame(rows).set_index("method") if rows else pd.DataFrame()


def paper_ratio_table():
    import pandas as pd

    rows = []
    for m in METHOD_ORDER:
        if m not in PAPER_TABLE1:
            continue
        row = {"method": m}
        for s, (src, _, tgt, _) in enumerate(PAPER_TABLE1[m], start=1):
            gsrc, _, gtgt, _ = PAPER_TABLE1["gru"][s - 1]
            row[f"S{s} target/source"] = round(tgt / src, 3)
            row[f"S{s} target/GRU"] = round(tgt / gtgt, 3)
            row[f"S{s} source/GRU"] = round(src / gsrc, 3)
        rows.append(row)
    return pd.DataFrame(rows).set_index("method")


def goal_lines(long, preset: str) -> list[str]:
    """The paper's ratios as goals per scenario: DSVB-GRU target <= 0.7x GRU's, source <= 1.3x GRU's."""
    rt = ratio_table(long, preset)
    if "dsvb-gru" not in rt.index or "gru" not in rt.index:
        return []
    out = []
    for col in rt.columns:
        if col.endswith("target/GRU"):
            s = col.split()[0]
            t, src = rt.loc["dsvb-gru", col], rt.loc["dsvb-gru", f"{s} source/GRU"]
            if t is None or src is None or t != t or src != src:
                continue
            ok = t <= 0.7 and src <= 1.3
            out.append(f"- {s}: DSVB-GRU target/GRU {t:.3f} (goal <= 0.7), source/GRU {src:.3f} (goal <= 1.3): {'met' if ok else 'NOT met'}")
    return out


def summary_stem(csv_path: Path) -> Path:
    """Where a CSV's summary goes, without suffix: ``table1_runs.csv`` -> ``table1``, ``dev.csv`` -> ``dev_summary``.

    Named after the CSV, so a development CSV kept next to the evaluation one
    (``docs/results/dev_runs.csv``) cannot overwrite ``table1.md``.
    """
    csv_path = Path(csv_path)
    stem = csv_path.stem
    base = stem[: -len("_runs")] if stem.endswith("_runs") and len(stem) > len("_runs") else f"{stem}_summary"
    return csv_path.with_name(base)


def write_summary(csv_path: Path, md_path: Path | None = None, tex_path: Path | None = None) -> dict:
    """Write <stem>.md and <stem>.tex (next to the CSV by default, see :func:`summary_stem`); returns {"long": df, "md": path, "tex": path}."""
    csv_path = Path(csv_path)
    stem = summary_stem(csv_path)
    md_path = Path(md_path) if md_path else stem.with_suffix(".md")
    tex_path = Path(tex_path) if tex_path else stem.with_suffix(".tex")
    df = read_runs(csv_path)
    long = summarize(df)
    md = [
        "# Table I, measured",
        "",
        f"Generated by `python -m dsvb_pyro.experiment --summary-only --csv {csv_path}` from `{csv_path.name}`; do not edit by hand.",
        "RMSE of the min-max scaled states (all 22), Test split; mean ± sample std (ddof=1) over seeds;",
        "`(n=1)` marks a single run. Ratios are ratios of the means. The preset names the scaling:",
        "`scaling=paper` is fitted on the first source configuration's Train split and clipped to [0, 1]",
        "(the paper's convention); `scaling=standard` and `scaling=minmax` on all source Train data, not clipped.",
        "",
    ]
    tex = [f"% Generated by python -m dsvb_pyro.experiment --summary-only from {csv_path.name}; do not edit by hand."]
    for preset in sorted(long["preset"].unique()) if not long.empty else []:
        sub = df[df["preset"] == preset]
        t1, rt = paper_table(long, preset), ratio_table(long, preset)
        seeds = sorted(int(s) for s in sub["seed"].unique())
        sims = sorted(str(v) for v in sub["simulator"].dropna().unique()) if "simulator" in sub.columns else []
        seed_list = ", ".join(map(str, seeds))
        lead = f"Data of simulator {', '.join(sims)}; seeds {seed_list}" if sims else f"Seeds: {seed_list}"
        md += [f"## preset `{preset}`", "", f"{lead}; {len(sub) // 2} runs; "
               f"summed run wall time {sub.drop_duplicates(subset=list(KEY))['wall_s'].astype(float).sum() / 3600:.2f} h.", ""]
        md += ["### Scaled RMSE (all states)", "", t1.to_markdown(), ""]
        for metric, title in (("rmse_force", "force states"), ("rmse_markers", "marker states")):
            if f"{metric}_mean" in long.columns:
                md += [f"### Scaled RMSE ({title})", "", paper_table(long, preset, metric).to_markdown(), ""]
        md += ["### Ratios", "", rt.to_markdown(floatfmt=".3f"), ""]
        goals = goal_lines(long, preset)
        if goals:
            md += ["The paper's ratios as goals (DSVB-GRU target <= 0.7x GRU's, source <= 1.3x):", "", *goals, ""]
        tex += [
            f"% preset {preset}: scaled RMSE (all states), mean $\\pm$ std over seeds",
            t1.to_latex(escape=True).replace("±", "$\\pm$"),
            f"% preset {preset}: ratios of mean RMSE",
            rt.to_latex(float_format="%.3f", na_rep="--", escape=True),
        ]
    md += ["## The paper's ratios (from its Table I)", "", paper_ratio_table().to_markdown(floatfmt=".3f"), ""]
    md_path.parent.mkdir(parents=True, exist_ok=True)
    md_path.write_text("\n".join(md))
    tex_path.write_text("\n".join(tex) + "\n")
    return {"long": long, "md": md_path, "tex": tex_path}


# ============================================================================ figures
def _first_seed(out: Path, preset: str, scenario: int, methods) -> int | None:
    """The lowest seed for which every method in `methods` has a saved model."""
    base = Path(out) / preset / str(scenario)
    seeds = None
    for m in methods:
        have = {int(p.parent.name[4:]) for p in (base / m).glob("seed*/model.pt")}
        seeds = have if seeds is None else seeds & have
    return min(seeds) if seeds else None


def _series(model, rec):
    """Scaled and physical state predictions of a loaded model on a recording."""
    from .evaluate import predict_series

    t = model.preset.train
    pred_s = predict_series(model.predict_scaled, model.scalers.y.transform(rec.y), t.seq_len, t.eval_stride)
    return pred_s, model.scalers.x.inverse_transform(pred_s)


def make_figures(out: Path, figures: Path, preset: str, scenarios, data: Path, tsne_points: int = 1500, seconds: float = 120.0,
                 say=print, trust_pickle: bool | None = None) -> list[Path]:
    """Fig. 3 (force and tip distance on target test), Fig. 4 (t-SNE), training curves; returns the files written."""
    import matplotlib

    matplotlib.use("Agg")
    import numpy as np
    import torch

    torch.set_num_threads(1)  # small ops: one thread is faster than two on a shared 2-core machine

    from . import plots
    from .data.io import load_dataset
    from .data.scenarios import get_scenario
    from .estimator import Estimator

    figures = Path(figures)
    figures.mkdir(parents=True, exist_ok=True)
    written = []
    dataset = load_dataset(data, trust_pickle=trust_pickle)
    names = list(dataset.state_names)
    fig3_rows, tsne_rows = [], []
    for sc in scenarios:
        scenario = get_scenario(sc)
        seed = _first_seed(out, preset, sc, ("gru", "dsvb-gru"))
        if seed is None:
            continue
        models = {m: Estimator.load(run_dir(out, preset, sc, m, seed)) for m in ("gru", "dsvb-gru")}
        cfg = scenario.target[0]
        rec = dataset.get(cfg, "Test")
        preds = {}
        for label, m in (("GRU", models["gru"]), ("DSVB-GRU", models["dsvb-gru"])):
            preds[label] = _series(m, rec)[1]
        n = min(len(p) for p in preds.values())
        fig3_rows.append({"title": f"S{sc} {scenario.name}: {cfg} (target, Test), seed {seed}", "time": rec.time[:n],
                          "truth": rec.x[:n], "predictions": {k: v[:n] for k, v in preds.items()}})
        # t-SNE: scaled truth and DSVB posterior means on the Test split of both domains.
        rng = np.random.default_rng(seed)
        x_scaler = models["dsvb-gru"].scalers.x
        truth, latent, dom = [], [], []
        for domain, cfgs in (("source", scenario.source), ("target", scenario.target)):
            tr, la = [], []
            for c in cfgs:
                r = dataset.get(c, "Test")
                pred_s = _series(models["dsvb-gru"], r)[0]
                k = len(pred_s)
                ok = r.mask[:k].all(axis=1)
                tr.append(x_scaler.transform(np.where(r.mask[:k], r.x[:k], 0.0))[ok])
                la.append(pred_s[ok])
            tr, la = np.concatenate(tr), np.concatenate(la)
            pick = rng.choice(len(tr), size=min(tsne_points, len(tr)), replace=False)
            truth.append(tr[pick])
            latent.append(la[pick])
            dom += [domain] * len(pick)
        tsne_rows.append({"title": f"S{sc} {scenario.name}, seed {seed}", "truth": np.concatenate(truth),
                          "latent": np.concatenate(latent), "domain": np.array(dom)})
    if fig3_rows:
        fig = plots.plot_force_tip_series(fig3_rows, names, seconds=seconds)
        written.append(_save(fig, figures / f"fig3_force_tip_{figure_tag(preset)}.png"))
    else:
        say(f"figures: no saved gru and dsvb-gru runs of the same seed under {Path(out) / preset}; Fig. 3 and t-SNE skipped")
    if tsne_rows:
        fig = plots.plot_tsne_domains(tsne_rows, seed=0)
        written.append(_save(fig, figures / f"fig4_tsne_{figure_tag(preset)}.png"))
    histories = {}
    for sc in scenarios:
        for mdir in sorted((Path(out) / preset / str(sc)).glob("*/seed*/history.json")):
            method, seed = mdir.parent.parent.name, int(mdir.parent.name[4:])
            try:
                histories[(int(sc), method, seed)] = json.loads(mdir.read_text())
            except (OSError, UnicodeDecodeError, ValueError) as exc:
                from .data.schema import DataError

                raise DataError(f"{mdir}: not readable JSON ({type(exc).__name__}: {exc}); delete it, or rerun that run") from None
    if histories:
        fig = plots.plot_training_curves(histories)
        written.append(_save(fig, figures / f"training_curves_{figure_tag(preset)}.png"))
    for p in written:
        say(f"figure: {p}")
    return written


def _save(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return path


# ============================================================================ CLI
def build_parser() -> argparse.ArgumentParser:
    p = Parser(
        prog="python -m dsvb_pyro.experiment",
        description="Table I of the paper over scenarios x methods x seeds, in parallel local processes; resumable from the CSV.",
        epilog=EXPERIMENT_EPILOG,
    )
    p.add_argument("--scenarios", nargs="+", type=int, choices=(1, 2, 3, 4), default=[1, 2, 3, 4], help="paper scenarios (default 1 2 3 4)")
    p.add_argument("--methods", nargs="+", choices=METHODS, default=list(TABLE1_METHODS),
                   help=f"methods (default: {' '.join(TABLE1_METHODS)}; dsvb+-gru: labels supervise the encoder mean too)")
    p.add_argument("--seeds", nargs="+", type=seed_type, default=[0, 1, 2, 3, 4], help="seeds (default 0 1 2 3 4)")
    p.add_argument("--preset", default="fast", help="hyperparameter preset: paper, fast, smoke (default fast)")
    p.add_argument("--set", action="append", metavar="NAME=VALUE", default=[],
                   help="override a training or model setting (repeatable), e.g. --set adv_weight=10 or --set decoder_memory=false; the preset column becomes fast+adv_weight=10.0")
    p.add_argument("--scaling", choices=("paper", "standard", "minmax"), default="paper",
                   help="scaling convention (default paper: the first source configuration, clipped, as in the paper's "
                   "Table I; standard or minmax: fitted on all source Train data, not clipped); recorded in the preset column as +scaling=...")
    add_window_options(p)
    p.add_argument("--workers", type=positive_int, default=os.cpu_count() or 1, help=f"parallel worker processes, one torch thread each (default {os.cpu_count()}); with --executor ray and no --address, the CPUs of the local Ray")
    p.add_argument("--device", type=device_arg, default="cpu",
                   help="torch device of each run: cpu (default), cuda, cuda:N or auto; with --executor ray, give "
                   "the tasks GPUs with --gpus-per-task")
    p.add_argument("--executor", choices=("local", "ray"), default="local",
                   help="local: a pool of worker processes on this machine (default); ray: one Ray task per run (pip install -e '.[ray]')")
    p.add_argument("--address", help="Ray cluster address (e.g. 10.0.0.5:6379 or auto); default: start a local Ray")
    p.add_argument("--cpus-per-task", type=float_range(0.0, lo_open=True), default=1.0, help="Ray: CPUs per run, also its torch threads (default 1)")
    p.add_argument("--gpus-per-task", type=float_range(0.0), default=0.0, help="Ray: GPUs (or a fraction) per run (default 0)")
    p.add_argument("--csv", type=Path, default=Path("docs/results/table1_runs.csv"), help="per-run CSV, appended to (default docs/results/table1_runs.csv)")
    p.add_argument("--out", type=Path, default=Path("runs/experiment"), help="runs: <out>/<preset>/<scenario>/<method>/seed<k> (default runs/experiment)")
    p.add_argument("--figures", type=Path, default=Path("docs/figures"), help="figure folder (default docs/figures)")
    p.add_argument("--data", type=Path, help="data set (file or folder, see python -m dsvb_pyro.fit); default: the preset's simulated data")
    p.add_argument("--summary-only", action="store_true", help="train nothing: regenerate the tables and figures from the CSV and saved runs")
    p.add_argument("--no-figures", action="store_true", help="skip the figures")
    p.add_argument("--tsne-points", type=int_range(10), default=1500, help="t-SNE points per domain (default 1500)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar (one line per finished run)")
    add_trust_option(p)
    return p


def _window_settings(args) -> dict:
    """--window/--stride/--eval-stride in samples (seconds are converted with the data's sampling interval)."""
    from .data.io import load_dataset
    from .data.timing import parse_length
    from .data_options import window_overrides

    data = None
    if any(parse_length(v)[1] == "s" for v in (args.window, args.stride, args.eval_stride) if v):
        data = load_dataset(ensure_data(args.data, args.preset, progress=not args.no_progress),
                            trust_pickle=True if args.trust_pickle else None)
    return window_overrides(args, data)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    return guarded(lambda: _main(args), extra_errors=(ExperimentError,),
                   interrupted="interrupted: finished runs are in the CSV; rerun the same command to continue")


def _main(args) -> int:
    progress = not args.no_progress
    trust = True if args.trust_pickle else None
    overrides = parse_overrides(args.set)
    overrides.setdefault("scaling", args.scaling)
    if args.window or args.stride or args.eval_stride:
        overrides.update(_window_settings(args))
    args.preset = preset_label(args.preset, overrides)
    resolve_preset(args.preset)
    if args.csv.exists() and not args.csv.is_file():
        raise ExperimentError(f"--csv {args.csv}: is a folder, not a CSV file")
    if args.out.exists() and not args.out.is_dir():
        raise ExperimentError(f"--out {args.out}: is a file, not a folder")
    failed = []
    if not args.summary_only:
        if args.executor != "ray" and (args.address or args.gpus_per_task or args.cpus_per_task != 1.0):
            raise ExperimentError("--address, --cpus-per-task and --gpus-per-task need --executor ray")
        ray_options = {"address": args.address, "cpus_per_task": args.cpus_per_task, "gpus_per_task": args.gpus_per_task}
        res = run_grid(args.scenarios, args.methods, args.seeds, preset=args.preset, workers=args.workers,
                       csv_path=args.csv, out=args.out, data=args.data, progress=progress, trust_pickle=trust,
                       executor=args.executor, ray_options=ray_options, device=args.device)
        failed = res["failed"]
    if not args.csv.is_file():
        raise ExperimentError(f"no runs CSV at {args.csv}: run the grid first")
    s = write_summary(args.csv)
    print(f"summary: {s['md']}, {s['tex']}")
    if not args.no_figures:
        data = args.data if args.data is not None else default_data_path(args.preset)
        if not Path(data).exists():
            print(f"figures skipped: no data at {data}", file=sys.stderr)
        else:
            make_figures(args.out, args.figures, args.preset, args.scenarios, data, tsne_points=args.tsne_points, trust_pickle=trust)
    if failed:
        print(f"error: {len(failed)} runs failed: {', '.join(failed)} (see {args.out / 'failures.log'})", file=sys.stderr)
        return RUNS_FAILED
    return 0

if __name__ == "__main__":
    sys.exit(main())
