"""What `experiment` does: run the grid's missing runs (experiments.grid), then write its summary tables and
figures from the CSV."""

from __future__ import annotations

import dataclasses
import sys
from dataclasses import dataclass, field
from pathlib import Path

from ..data.io import load_dataset
from ..data.requests import WindowRequest, load_data_file, window_overrides
from ..data.timing import parse_length
from ..experiments import ExperimentError
from ..experiments.figures import make_figures
from ..experiments.grid import default_data_path, ensure_data, run_grid
from ..experiments.presets import parse_overrides, preset_label, resolve_preset
from ..experiments.run import table_scenario
from ..experiments.store import TABLE_SCENARIO
from ..experiments.tables import write_summary
from ..methods import TABLE1_METHODS
from ..training.device import thread_plan


@dataclass
class ExperimentRequest:
    """Which grid to run and summarise: the options of `python -m dsvb_pyro.experiment`, one field each."""

    scenarios: tuple = (1, 2, 3, 4)
    methods: tuple = TABLE1_METHODS
    seeds: tuple = (0, 1, 2, 3, 4)
    preset: str = "fast"
    set: tuple = ()  # NAME=VALUE settings on top of the preset
    scaling: str = "standard"
    windows: WindowRequest = field(default_factory=WindowRequest)
    workers: int = 1
    threads: int | None = None
    device: str = "cpu"
    executor: str = "local"
    address: str | None = None
    cpus_per_task: float = 1.0
    gpus_per_task: float = 0.0
    out: Path = Path("runs/experiment")
    csv: Path | None = None  # default <out>/runs.csv
    figures: Path | None = None  # default <out>/figures
    data: Path | None = None
    columns: Path | None = None  # the TOML column mapping of a table given as --data
    source: tuple = ()  # a grid on a table: its source (labelled) configurations
    target: tuple = ()  # and its target ones (then scenarios is the table's one, store.TABLE_SCENARIO)
    summary_only: bool = False
    no_figures: bool = False
    tsne_points: int = 1500
    no_progress: bool = False
    trust_pickle: bool = False


def _window_settings(req: ExperimentRequest) -> dict:
    """The window lengths in samples (seconds are converted with the data's sampling interval)."""
    w = req.windows
    data = None
    if any(parse_length(v)[1] == "s" for v in (w.window, w.stride, w.eval_stride) if v):
        data = load_dataset(
            ensure_data(req.data, req.preset, progress=not req.no_progress),
            trust_pickle=True if req.trust_pickle else None,
        )
    return window_overrides(w, data)


def _table(req: ExperimentRequest, trust) -> dict | None:
    """The columns, source and target of a grid on a table of the user's (checked against the table), or None."""
    if not (req.source or req.target):
        if req.columns is not None:
            raise ExperimentError("--columns maps a table's columns for a grid on it: give --source and --target too")
        return None
    if not (req.source and req.target):
        raise ExperimentError("a grid on a table needs both --source and --target configurations")
    if req.data is None:
        raise ExperimentError("--source and --target name configurations of a table: give it with --data")
    table = {
        "columns": str(req.columns) if req.columns is not None else None,
        "source": list(req.source),
        "target": list(req.target),
        "name": Path(req.data).stem,
    }
    scenario = table_scenario(table)
    scenario.validate(load_data_file(Path(req.data), req.columns, trust))
    return table


def _one_table_per_csv(csv_path: Path, data: Path) -> None:
    """Refuse a grid on a table into a CSV that holds a grid on another table: their rows share one scenario
    number, and the means would mix two robots."""
    from ..experiments.store import read_runs

    df = read_runs(csv_path)
    if df.empty:
        return
    other = {str(d) for d in df[df["scenario"].astype(int) == TABLE_SCENARIO]["data"]} - {str(data)}
    if other:
        raise ExperimentError(
            f"{csv_path} holds a grid on another table ({', '.join(sorted(other))}): give this one its own --out"
        )


def paired_lines(csv_path: Path, methods, baseline: str = "gru") -> list[str]:
    """Per method and domain, its RMSE (all states, scaled) over the baseline's, paired by seed, 95 % interval."""
    from ..experiments.intervals import paired_ratio
    from ..experiments.store import read_runs

    df = read_runs(csv_path)
    if df.empty or baseline not in set(df["method"]):
        return []

    def by_seed(name: str, domain: str) -> dict:
        return {int(r.seed): float(r.rmse) for r in df[(df.method == name) & (df.domain == domain)].itertuples()}

    lines = []
    for m in methods:
        if m == baseline:
            continue
        for domain in ("source", "target"):
            r = paired_ratio(by_seed(m, domain), by_seed(baseline, domain))
            lines.append(f"{m} / {baseline}, {domain} (all states, scaled): {r.text()} {r.verdict} ({r.n} seeds)")
    return lines


def run(req: ExperimentRequest) -> int:
    """Run the grid's missing runs, then write its summary tables and figures; the exit code (4: runs failed)."""
    progress = not req.no_progress
    trust = True if req.trust_pickle else None
    table = _table(req, trust)
    if table is not None:
        req = dataclasses.replace(req, scenarios=(TABLE_SCENARIO,), no_figures=True)
    overrides = parse_overrides(list(req.set))
    overrides.setdefault("scaling", req.scaling)
    if req.windows.given:
        overrides.update(_window_settings(req))
    req = dataclasses.replace(
        req,
        preset=preset_label(req.preset, overrides),
        csv=req.csv if req.csv is not None else req.out / "runs.csv",
        figures=req.figures if req.figures is not None else req.out / "figures",
    )
    resolve_preset(req.preset)
    if req.csv.exists() and not req.csv.is_file():
        raise ExperimentError(f"--csv {req.csv}: is a folder, not a CSV file")
    if table is not None:
        _one_table_per_csv(req.csv, req.data)
    if req.out.exists() and not req.out.is_dir():
        raise ExperimentError(f"--out {req.out}: is a file, not a folder")
    failed = []
    if not req.summary_only:
        if req.executor != "ray" and (req.address or req.gpus_per_task or req.cpus_per_task != 1.0):
            raise ExperimentError("--address, --cpus-per-task and --gpus-per-task need --executor ray")
        ray_options = {
            "address": req.address,
            "cpus_per_task": req.cpus_per_task,
            "gpus_per_task": req.gpus_per_task,
        }
        threads, warning = thread_plan(req.threads, req.workers if req.executor == "local" else 1)
        if warning:
            print(f"warning: {warning}", file=sys.stderr, flush=True)
        res = run_grid(
            list(req.scenarios),
            list(req.methods),
            list(req.seeds),
            preset=req.preset,
            workers=req.workers,
            csv_path=req.csv,
            out=req.out,
            data=req.data,
            progress=progress,
            trust_pickle=trust,
            executor=req.executor,
            ray_options=ray_options,
            device=req.device,
            threads=threads,
            table=table,
        )
        failed = res["failed"]
    if not req.csv.is_file():
        raise ExperimentError(f"no runs CSV at {req.csv}: run the grid first")
    s = write_summary(req.csv)
    print(f"summary: {s['md']}, {s['tex']}")
    if table is not None:  # the seeds-and-intervals comparison a robot's own table gets
        for line in paired_lines(req.csv, req.methods):
            print(line)
    if not req.no_figures:
        data = req.data if req.data is not None else default_data_path(req.preset)
        if not Path(data).exists():
            print(f"figures skipped: no data at {data}", file=sys.stderr)
        else:
            make_figures(
                req.csv,
                req.out,
                req.figures,
                req.preset,
                list(req.scenarios),
                data,
                tsne_points=req.tsne_points,
                trust_pickle=trust,
            )
    if failed:
        print(
            f"error: {len(failed)} runs failed: {', '.join(failed)} (see {req.out / 'failures.log'})", file=sys.stderr
        )
        return 4
    return 0
