"""docs/results.md, generated from the committed CSVs: :func:`build_report` reads a report spec (TOML) and writes
every table from the rows it names, so that no number in the report is ever typed by hand or stale.

The spec (``docs/results/report.toml``) holds the report's sections in order. A section has a title, a
text (what was run and what it shows), the commands behind its CSVs, figures, and tables. A table has
rows, each ``{label, csv, preset, method}`` (the runs of one method under one preset label of one CSV),
one of which may be the ``baseline``; its cells are the mean +- sample std over seeds of each state
group's RMSE in physical units, per domain, and each row's ratio to the baseline, paired by seed with a
95 % interval (intervals.py), and the verdict. A row's ``alpha`` (optional) keeps the DSVB+ runs of one
alpha (experiments/store.py reads the alpha of rows written before it had a column). A table's ``metric``
(optional) shows another per-group column of the CSVs instead of the RMSE, e.g. ``coverage90`` (the share of
the labelled states inside the 90 % intervals), ratios included where a row is the baseline.

A row may also name a CSV of the benchmarks' paired runs (``benchmarks/paired_seeds.py``, ``stability.py``,
``small_gap.py``: one row per run with ``source`` and ``target`` RMSE of the first state group, in ``unit``):
its table's ``scenarios`` are then the values of its ``name`` column (the split: ``hsa-day``), or, where it
has none, the one label the table gives; the row's ``group`` (default ``states``) names the state group.

A table with ``listing`` (a CSV beside the report) shows that CSV's rows as they are: its ``columns``
({column: header}, in order), the rows its ``where`` keeps, numbers to ``digits`` significant digits. It
is for measurements that are not runs over seeds (a benchmark's one row per case).

A table's ``forest`` (optional: a figure path beside the report, ``figures/forest_x.png``) draws its ratios
to the baseline as a forest plot (:func:`forest_entries`; the `report` command writes it); the tables that
name one path share its figure, which a section's ``figures`` shows.
"""

from __future__ import annotations

import math
import tomllib
from pathlib import Path

import pandas as pd

from . import ExperimentError
from .intervals import paired_ratio
from .store import read_runs

DOMAINS = ("source", "target")


def _load(spec_path: Path) -> dict:
    try:
        with open(spec_path, "rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ExperimentError(f"report spec {spec_path} does not exist") from None
    except tomllib.TOMLDecodeError as exc:
        raise ExperimentError(f"report spec {spec_path} is not valid TOML: {exc}") from None


class _Runs:
    """The CSVs of a report, read once each."""

    def __init__(self, folder: Path):
        self.folder = folder
        self._frames: dict[str, pd.DataFrame] = {}

    def rows(self, row: dict, scenario) -> pd.DataFrame:
        csv = row["csv"]
        if csv not in self._frames:
            path = self.folder / csv
            if not path.is_file():
                raise ExperimentError(f"report: {path} does not exist")
            head = pd.read_csv(path, nrows=0).columns
            if "domain" not in head:  # a benchmark's paired runs: one row per run, both domains in it
                self._frames[csv] = pd.read_csv(path)
            else:
                self._frames[csv] = read_runs(path) if "preset" in head else pd.read_csv(path)
        df = self._frames[csv]
        if "domain" not in df.columns:
            df = _per_domain(df, row.get("group", "states"))
        where = {**{k: row[k] for k in ("method", "preset") if k in row}, **row.get("where", {})}
        sel = df["scenario"].astype(str) == str(scenario) if "scenario" in df.columns else df["seed"].notna()
        for k, v in where.items():
            if k not in df.columns:
                raise ExperimentError(f"report row {row['label']!r}: {csv} has no column {k!r}")
            sel &= _matches(df, k, v)
        if "alpha" in row:
            sel &= df["alpha"].astype(float) == float(row["alpha"])
        return df[sel]


def _matches(df: pd.DataFrame, column: str, value) -> pd.Series:
    """The rows whose `column` is `value` (numbers compared as numbers, anything else as text), or any of a
    list's values (``threads = [1, 2]``: runs that give the same digits at either count)."""
    if isinstance(value, list):
        return pd.concat([_matches(df, column, v) for v in value], axis=1).any(axis=1)
    if isinstance(value, (int, float)):
        return df[column].astype(float) == float(value)
    return df[column].astype(str) == str(value)


def _per_domain(df: pd.DataFrame, group: str) -> pd.DataFrame:
    """A benchmark's paired runs (``source`` and ``target`` in one row) as the grid's rows: one per domain, the
    RMSE as ``rmse_<group>_phys``, the split's ``name`` as the scenario."""
    parts = []
    for domain in DOMAINS:
        part = df.drop(columns=[d for d in DOMAINS if d != domain]).rename(columns={domain: f"rmse_{group}_phys"})
        parts.append(part.assign(domain=domain))
    out = pd.concat(parts, ignore_index=True)
    return out.rename(columns={"name": "scenario"}) if "name" in out.columns else out


def _groups(df: pd.DataFrame) -> list[str]:
    return [c[len("rmse_") : -len("_phys")] for c in df.columns if c.startswith("rmse_") and c.endswith("_phys")]


def _by_seed(df: pd.DataFrame, domain: str, column: str) -> dict[int, float]:
    sub = df[df["domain"] == domain]
    return {int(s): float(v) for s, v in zip(sub["seed"], sub[column]) if pd.notna(v)}


def _cell(values: dict[int, float], digits: int) -> str:
    v = list(values.values())
    if not v:
        return "-"
    mean = sum(v) / len(v)
    if len(v) < 2:
        return f"{mean:.{digits}g}"
    sd = math.sqrt(sum((x - mean) ** 2 for x in v) / (len(v) - 1))
    return f"{mean:.{digits}g} ± {sd:.2g}"


def _metric_column(table: dict):
    """group -> the CSV column a table shows: ``rmse_<group>_phys`` (physical units), or for a ``metric`` such
    as ``coverage90`` (a share per state group) the grid's ``coverage90_<group>``."""
    metric = table.get("metric", "rmse")
    return (lambda g: f"rmse_{g}_phys") if metric == "rmse" else (lambda g: f"{metric}_{g}")


def _table(runs: _Runs, table: dict, scenarios) -> list[str]:
    rows = table["rows"]
    base = next((r for r in rows if r.get("baseline")), None)
    groups = table.get("groups")
    units = table.get("units", {})
    digits = int(table.get("digits", 3))
    domains = table.get("domains", list(DOMAINS))
    metric = table.get("metric", "rmse")
    column = _metric_column(table)
    what = "" if metric == "rmse" else f" {metric}"
    lines = []
    if table.get("caption"):
        lines += [f"*{table['caption']}*", ""]
    header, body = None, []
    for sc in scenarios:
        base_df = runs.rows(base, sc) if base is not None else None
        for r in rows:
            df = runs.rows(r, sc)
            if df.empty:
                continue
            gs = groups or _groups(df)
            if header is None:
                header = ["scenario", "method", "seeds"] + [
                    f"{d} {g}{what}" + (f" ({units[g]})" if g in units else "") for d in domains for g in gs
                ]
                if base is not None:
                    header += [f"{d} {g} / {base['label']}" for d in domains for g in gs]
            cells = [str(sc), r["label"], str(df["seed"].nunique())]
            cells += [_cell(_by_seed(df, d, column(g)), digits) for d in domains for g in gs]
            if base is not None:
                for d in domains:
                    for g in gs:
                        if r is base:
                            cells.append("1")
                            continue
                        rat = paired_ratio(_by_seed(df, d, column(g)), _by_seed(base_df, d, column(g)))
                        cells.append(rat.text() + ("" if rat.verdict in ("n/a",) else f" {rat.verdict}"))
            body.append(cells)
    if header is None:
        raise ExperimentError(
            f"report table {table.get('caption', rows[0]['label'])!r}: no rows match in {rows[0]['csv']}"
        )
    lines.append("| " + " | ".join(header) + " |")
    lines.append("|" + "|".join("---" if i < 2 else "---:" for i in range(len(header))) + "|")
    lines += ["| " + " | ".join(c) + " |" for c in body]
    return lines


def _listing(folder: Path, table: dict) -> list[str]:
    """The rows of the CSV a ``listing`` table names, in its columns, as a markdown table."""
    path = folder / table["listing"]
    if not path.is_file():
        raise ExperimentError(f"report: {path} does not exist")
    df = pd.read_csv(path)
    columns = table.get("columns") or {c: c for c in df.columns}
    missing = [c for c in [*columns, *table.get("where", {})] if c not in df.columns]
    if missing:
        raise ExperimentError(f"report listing {table['listing']}: no column {missing[0]!r}; it has {list(df.columns)}")
    for k, v in table.get("where", {}).items():
        df = df[_matches(df, k, v)]
    if df.empty:
        raise ExperimentError(f"report listing {table['listing']}: no rows match {table.get('where', {})}")
    digits = int(table.get("digits", 3))

    def cell(v) -> str:
        if isinstance(v, float):
            return "-" if math.isnan(v) else f"{v:.{digits}g}"
        return str(v)

    lines = [f"*{table['caption']}*", ""] if table.get("caption") else []
    lines.append("| " + " | ".join(columns.values()) + " |")
    lines.append("|" + "|".join("---:" if pd.api.types.is_numeric_dtype(df[c]) else "---" for c in columns) + "|")
    lines += ["| " + " | ".join(cell(v) for v in row) + " |" for row in df[list(columns)].itertuples(index=False)]
    return lines


def _ratios(runs: _Runs, table: dict, scenarios):
    """(scenario, domain, group, row label, Ratio) for every row but the baseline, in the table's order."""
    rows = table["rows"]
    base = next((r for r in rows if r.get("baseline")), None)
    if base is None:
        return
    column = _metric_column(table)
    for sc in scenarios:
        base_df = runs.rows(base, sc)
        for r in rows:
            df = runs.rows(r, sc)
            if r is base or df.empty or r.get("forest") is False:
                continue
            for d in table.get("domains", list(DOMAINS)):
                for g in table.get("groups") or _groups(df):
                    yield (
                        sc,
                        d,
                        g,
                        r["label"],
                        paired_ratio(_by_seed(df, d, column(g)), _by_seed(base_df, d, column(g))),
                    )


def forest_entries(spec_path: Path) -> dict[str, list]:
    """{figure path (relative to the report): [(label, Ratio), ...]} for every table with a ``forest``: one entry
    per row (but the baseline and a row with ``forest = false``), scenario, domain and state group, labelled
    ``scenario group, domain: row``."""
    spec_path = Path(spec_path)
    runs = _Runs(spec_path.parent)
    out: dict[str, list] = {}
    for section in _load(spec_path).get("section", []):
        for table in section.get("table", []):
            if table.get("forest"):
                entries = out.setdefault(table["forest"], [])
                for sc, d, g, label, ratio in _ratios(runs, table, table.get("scenarios", [1, 2, 3, 4])):
                    where = f"scenario {sc}" if isinstance(sc, int) else str(sc)
                    entries.append((f"{where} {g}, {d}: {label}", ratio))
    return out


def build_report(spec_path: Path) -> str:
    """The markdown of the report that `spec_path` describes (its CSVs beside it)."""
    spec_path = Path(spec_path)
    spec = _load(spec_path)
    runs = _Runs(spec_path.parent)
    out = [
        f"# {spec.get('title', 'Results')}",
        "",
        "<!-- Written by python -m dsvb_pyro.report from docs/results/report.toml and the CSVs beside it; "
        "edit those, not this file. -->",
        "",
    ]
    if spec.get("intro"):
        out += [spec["intro"].strip(), ""]
    for section in spec.get("section", []):
        out += [f"## {section['title']}", ""]
        if section.get("text"):
            out += [section["text"].strip(), ""]
        if section.get("commands"):
            out += ["```bash", *[c.strip() for c in section["commands"]], "```", ""]
        for table in section.get("table", []):
            if "listing" in table:
                out += _listing(spec_path.parent, table) + [""]
            else:
                out += _table(runs, table, table.get("scenarios", [1, 2, 3, 4])) + [""]
        if section.get("after"):
            out += [section["after"].strip(), ""]
        for fig in section.get("figures", []):
            out += [f"![{Path(fig).stem}]({fig})", ""]
    return "\n".join(out).rstrip() + "\n"
