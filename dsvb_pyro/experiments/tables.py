"""The summary of a grid's CSV: Table I in the paper's form (mean ± std over seeds) and the ratios.

:func:`write_summary` writes ``<stem>.md`` and ``<stem>.tex`` next to the CSV (see :func:`summary_stem`);
methods appear in the registry's display order (``methods.DISPLAY_ORDER``).
"""

from __future__ import annotations

import math
from pathlib import Path

import pandas as pd

from ..methods import DISPLAY_ORDER as METHOD_ORDER
from .paper import PAPER_TABLE1
from .store import KEY, METRICS, TABLE_SCENARIO, read_runs


def summarize(df):
    """Long table: preset, scenario, method, domain, n, mean, std (ddof=1) of each metric over seeds."""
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
    if mean is None or (isinstance(mean, float) and math.isnan(mean)):
        return ""
    if n is None or n < 2 or std is None or (isinstance(std, float) and math.isnan(std)):
        return f"{mean:.{digits}f} (n={n})"
    return f"{mean:.{digits}f} ± {std:.{digits}f}"


def _methods_in(sub) -> list[str]:
    """The methods of a table in display order; labels outside the registry last, sorted."""
    have = set(sub["method"])
    return [m for m in METHOD_ORDER if m in have] + sorted(have - set(METHOD_ORDER))


def paper_table(long, preset: str, metric: str = "rmse"):
    """Rows = methods, columns = S<k> source / S<k> target, cells "mean ± std" (the paper's Table I form)."""
    sub = long[long["preset"] == preset]
    scen = sorted(sub["scenario"].unique())
    methods = _methods_in(sub)
    rows = []
    for m in methods:
        row = {"method": m}
        for s in scen:
            for d in ("source", "target"):
                r = sub[(sub.method == m) & (sub.scenario == s) & (sub.domain == d)]
                row[f"S{s} {d}"] = (
                    _cell(r[f"{metric}_mean"].iloc[0], r[f"{metric}_std"].iloc[0], int(r["n"].iloc[0]))
                    if len(r)
                    else ""
                )
        rows.append(row)
    return pd.DataFrame(rows).set_index("method") if rows else pd.DataFrame()


def ratio_table(long, preset: str, metric: str = "rmse"):
    """Per method and scenario: target/source, target/GRU target, source/GRU source (ratios of means)."""
    sub = long[long["preset"] == preset]
    mean = {(r.scenario, r.method, r.domain): getattr(r, f"{metric}_mean") for r in sub.itertuples(index=False)}
    scen = sorted(sub["scenario"].unique())
    methods = _methods_in(sub)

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
    """The ratios of :func:`ratio_table` computed from the paper's Table I."""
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
            out.append(
                f"- {s}: DSVB-GRU target/GRU {t:.3f} (goal <= 0.7), source/GRU {src:.3f} (goal <= 1.3): "
                f"{'met' if ok else 'NOT met'}"
            )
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
    """Write <stem>.md and <stem>.tex (next to the CSV by default, see :func:`summary_stem`); returns {"long": df,
    "md": path, "tex": path}."""
    csv_path = Path(csv_path)
    stem = summary_stem(csv_path)
    md_path = Path(md_path) if md_path else stem.with_suffix(".md")
    tex_path = Path(tex_path) if tex_path else stem.with_suffix(".tex")
    df = read_runs(csv_path)
    long = summarize(df)
    # the paper's Table I and its goals belong to the simulator's scenarios, not to a grid on a robot's table
    simulated = bool((df["scenario"].astype(int) != TABLE_SCENARIO).any()) if len(df) else True
    md = [
        "# Table I, measured" if simulated else "# Measured runs",
        "",
        f"Generated by `python -m dsvb_pyro.experiment --summary-only --csv {csv_path}` from `{csv_path.name}`; do not "
        "edit by hand.",
        "RMSE of the scaled states (all states, then per state group), Test split, in the scaling the preset names; "
        "mean ± sample std (ddof=1) over seeds;",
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
        md += [
            f"## preset `{preset}`",
            "",
            f"{lead}; {len(sub) // 2} runs; "
            f"summed run wall time {sub.drop_duplicates(subset=list(KEY))['wall_s'].astype(float).sum() / 3600:.2f} h.",
            "",
        ]
        md += ["### Scaled RMSE (all states)", "", t1.to_markdown(), ""]
        for metric, title in (("rmse_force", "force states"), ("rmse_markers", "marker states")):
            col = f"{metric}_mean"  # a group the runs of this preset have no state of is left out
            if col in long.columns and long.loc[long["preset"] == preset, col].notna().any():
                md += [f"### Scaled RMSE ({title})", "", paper_table(long, preset, metric).to_markdown(), ""]
        md += ["### Ratios", "", rt.to_markdown(floatfmt=".3f"), ""]
        goals = goal_lines(long, preset) if simulated else []
        if goals:
            md += ["The paper's ratios as goals (DSVB-GRU target <= 0.7x GRU's, source <= 1.3x):", "", *goals, ""]
        tex += [
            f"% preset {preset}: scaled RMSE (all states), mean $\\pm$ std over seeds",
            t1.to_latex(escape=True).replace("±", "$\\pm$"),
            f"% preset {preset}: ratios of mean RMSE",
            rt.to_latex(float_format="%.3f", na_rep="--", escape=True),
        ]
    if simulated:
        md += ["## The paper's ratios (from its Table I)", "", paper_ratio_table().to_markdown(floatfmt=".3f"), ""]
    md_path.parent.mkdir(parents=True, exist_ok=True)
    md_path.write_text("\n".join(md))
    tex_path.write_text("\n".join(tex) + "\n")
    return {"long": long, "md": md_path, "tex": tex_path}
