"""The grid's results on disk: the per-run CSV and the run folders.

The CSV holds one row per run and domain (source, target); a run is named by :data:`KEY`,
so the grid resumes by skipping the keys it finds. Its run folder is :func:`run_dir`.
"""

from __future__ import annotations

import csv
import os
from pathlib import Path

import pandas as pd

from ..files.atomic import atomic_write
from . import ExperimentError
from .presets import resolve_preset

METRICS = ("rmse", "rmse_force", "rmse_markers", "rmse_force_phys", "rmse_markers_phys")
#: The scenario number of a grid on a table of the user's (`experiment --source ... --target ...`): the
#: CSV names its configurations in ``scenario_name``; the simulator's scenarios are 1-4.
TABLE_SCENARIO = 0
#: Of the labelled Test states of each state group, for methods with a posterior (empty otherwise): the share
#: inside the central 50, 80 and 90 % intervals of the encoder Gaussian (calibrated where the run was), the
#: mean width of the 90 % interval and its interval (Winkler) score, both in the group's physical unit.
INTERVAL_GROUPS = ("force", "markers")
COVERAGE = tuple(
    f"{what}_{g}"
    for g in INTERVAL_GROUPS
    for what in ("coverage90", "coverage50", "coverage80", "width90", "interval_score90")
)
#: The labelled-target settings of a run, spelled out beside the preset label that also names them.
LABEL_COLUMNS = ("target_label_s", "label_select", "labelled_share")
COLUMNS = (
    "scenario",
    "method",
    "seed",
    "domain",
    *METRICS,
    *COVERAGE,
    "preset",
    *LABEL_COLUMNS,
    "alpha",
    "wall_s",
    "train_s",
    "epochs",
    "steps",
    "threads",
    "scenario_name",
    "samples",
    "data",
    "simulator",
    "date",
    "host",
    "cpu",
    "cpus",
    "workers",
    "torch",
    "version",
    "device",
)
#: A run is named by these (and, for DSVB+, by the alpha it trained with: :func:`run_alpha`).
KEY = ("scenario", "method", "seed", "preset")
#: The alpha of `dsvb+` in rows written by versions before 0.5.0, which ran it at 10 without naming it in
#: their preset (:func:`run_alpha` reads the committed grids' old rows so).
DSVB_PLUS_ALPHA_BEFORE_0_5 = 10.0


def run_alpha(method: str, preset: str, version: str | None = None) -> float:
    """The alpha (posterior_label_weight) a run of `method` under the preset label `preset` trained with: the
    label's own where it names one, else the method's: DSVB+'s alpha, which was 10 in versions before 0.5.0
    (`version`, the CSV's version column; None: this version)."""
    from ..methods import REGISTRY

    if "posterior_label_weight=" in preset:
        return float(resolve_preset(preset).train.posterior_label_weight)
    spec = REGISTRY.get(method)
    own = float(spec.train.get("posterior_label_weight", 0.0)) if spec is not None else 0.0
    if own > 0 and version is not None and _older_than(str(version), (0, 5, 0)):
        return DSVB_PLUS_ALPHA_BEFORE_0_5
    return own


def _older_than(version: str, than: tuple) -> bool:
    parts = []
    for piece in version.split(".")[:3]:
        digits = "".join(ch for ch in piece if ch.isdigit())
        parts.append(int(digits) if digits else 0)
    return tuple(parts) < than


def run_dir(out: Path, preset: str, scenario: int, method: str, seed: int) -> Path:
    return Path(out) / preset / str(scenario) / method / f"seed{seed}"


def read_runs(csv_path: Path) -> pd.DataFrame:
    """The CSV as a DataFrame (empty with the standard columns if absent). A CSV written before the
    :data:`LABEL_COLUMNS` existed gets them from each row's preset label, which names the same settings."""
    p = Path(csv_path)
    if not p.is_file() or p.stat().st_size == 0:
        return pd.DataFrame(columns=list(COLUMNS))
    try:
        df = pd.read_csv(p)
    except Exception as exc:  # noqa: BLE001 - ParserError, UnicodeDecodeError, ... of a damaged file
        raise ExperimentError(
            f"{p}: not a readable runs CSV ({type(exc).__name__}: {' '.join(str(exc).split())[:120]}); "
            "repair it, or pass another --csv"
        ) from None
    need = [c for c in KEY if c not in df.columns]
    if need:
        raise ExperimentError(f"{p}: not a runs CSV of dsvb_pyro (no {', '.join(need)} column); pass another --csv")
    missing = [c for c in LABEL_COLUMNS if c not in df.columns]
    if missing and "preset" in df.columns:
        settings = {name: label_settings(name) for name in df["preset"].astype(str).unique()}
        for c in missing:
            df[c] = [settings[name][c] for name in df["preset"].astype(str)]
    if "alpha" not in df.columns or df["alpha"].isna().any():
        versions = df["version"] if "version" in df.columns else [None] * len(df)
        derived = [
            run_alpha(str(m), str(pr), None if pd.isna(v) else str(v))
            for m, pr, v in zip(df["method"], df["preset"], versions)
        ]
        df["alpha"] = df["alpha"].fillna(pd.Series(derived, index=df.index)) if "alpha" in df.columns else derived
    return df


def label_settings(preset: str) -> dict:
    """The :data:`LABEL_COLUMNS` of a preset label such as ``fast+scaling=standard+target_label_s=30.0``."""
    t = resolve_preset(preset).train
    return {
        "target_label_s": float(t.target_label_s),
        "label_select": str(t.label_select),
        "labelled_share": float(t.labelled_share),
    }


def done_keys(csv_path: Path) -> set:
    df = read_runs(csv_path)
    if df.empty:
        return set()
    return {
        (int(r.scenario), str(r.method), int(r.seed), str(r.preset), float(r.alpha))
        for r in df[[*KEY, "alpha"]].itertuples(index=False)
    }


def runs_of(df: pd.DataFrame, preset: str, scenario: int) -> dict[str, list[int]]:
    """The runs a CSV holds of one preset and scenario: method -> its seeds, ascending."""
    if df.empty:
        return {}
    sub = df[(df["preset"].astype(str) == preset) & (df["scenario"].astype(int) == int(scenario))]
    out: dict[str, list[int]] = {}
    for method, seed in sorted({(str(m), int(s)) for m, s in zip(sub["method"], sub["seed"])}):
        out.setdefault(method, []).append(seed)
    return out


def check_same_data(csv_path: Path, simulator: str) -> None:
    """Refuse to add runs on other data to a CSV: its means would mix two data sets (e.g. simulator 1.1.0 and 1.2.0)."""
    df = read_runs(csv_path)
    if df.empty:
        return
    if "simulator" not in df.columns:  # written before 0.3.0
        have = {"unknown (rows written before dsvb_pyro 0.3.0)"}
    else:  # an empty cell (read as NaN): data that were not simulated
        have = {"none (not simulated)" if pd.isna(v) or v == "" else str(v) for v in df["simulator"]}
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
        if header and set(COLUMNS) - set(header):
            fields = _widen(p, header)
    with p.open("a", newline="") as f:
        w = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
        if new:
            w.writeheader()
        for r in rows:
            w.writerow({k: ("" if r.get(k) is None else r.get(k)) for k in fields})
        f.flush()
        os.fsync(f.fileno())


def _widen(p: Path, header: list[str]) -> list[str]:
    """Rewrite a CSV written before some of :data:`COLUMNS` existed with all of them (the new ones
    empty in the old rows, the label columns from their presets), so that no new value is dropped."""
    df = read_runs(p)
    fields = header + [c for c in COLUMNS if c not in header]
    df = df.reindex(columns=fields)
    with atomic_write(p) as tmp:
        df.to_csv(tmp, index=False)
    return fields
