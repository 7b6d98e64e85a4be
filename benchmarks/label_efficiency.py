"""Target error against labelled target seconds, from a grid CSV: tables, goals and the figure.

    python benchmarks/label_efficiency.py [--csv docs/results/labels_runs.csv] [--figure
    docs/figures/label_efficiency.png]
        [--selection-figure docs/figures/label_selection.png]

The grid runs (python -m dsvb_pyro.experiment --set target_label_s=SECONDS ...) record the
labelled seconds per target configuration and their selection in the CSV's `target_label_s`
and `label_select` columns (0: zero-shot). Printed:

* per scenario and budget: DSVB+ (and DSVB+ adapted on the target, where the CSV has it) against
  the GRU given the same labels, on the source and the target, the ratio of their means over the
  seeds both have (with `--table1`, the paper's DSVB against the GRU from the Table I CSV beside
  it, zero-shot);
* per scenario, budget and method: the mean +- sd over seeds of the target RMSE per state
  group in physical units, the share of the gap from the source-only GRU (zero-shot) to the
  oracle GRU that each method closes, and each method's error relative to the best GRU given
  the same labels (any of `gru`, `gru-ft`, whatever their other settings). A run with settings
  beyond the scaling and the labels is its own row, named by them: `gru, labelled_share=0.25`;
* where the CSV records it, the share of the target states inside the 90 % interval of DSVB's
  encoder Gaussian, mean +- sd over seeds.

The figure: target RMSE against labelled seconds (log axis), one panel per scenario with
labelled runs and per state group, mean +- sd over seeds, the zero-shot GRU, the zero-shot
DSVB+ and the oracle as horizontal lines. With `--selection-figure`: the target RMSE per
label selection, a bar per labelled method and budget.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

from dsvb_pyro.config import LABEL_SELECTIONS
from dsvb_pyro.experiments.store import read_runs

GROUPS = (("force", "N"), ("markers", "mm"))
GRUS = ("gru", "gru-ft")
#: The DSVB variants whose ratios to the GRU are printed, where the CSV has them.
RATIO_METHODS = ("dsvb+-gru", "dsvb+-gru-ft")


def runs(csv: Path, domain: str = "target") -> pd.DataFrame:
    """The rows of one domain of the grid CSV, the budget as `seconds` and the selection as `select`."""
    df = read_runs(csv)
    df = df[df.domain == domain].copy()
    df["seconds"] = df["target_label_s"].astype(float)
    df["select"] = df["label_select"].astype(str)
    df["base"] = df["method"].astype(str)  # the method, whatever its other settings; `method` names the variant
    df["method"] = [_variant(m, p) for m, p in zip(df["base"], df["preset"].astype(str))]
    return df


def _variant(method: str, preset: str) -> str:
    """`method`, then any setting of the preset label other than the scaling and the labels' budget and
    selection (which have columns of their own): e.g. ``gru, labelled_share=0.25``."""
    extra = [part for part in preset.split("+")[1:] if part.partition("=")[0] not in _OWN_COLUMNS]
    return ", ".join([method, *extra])


_OWN_COLUMNS = ("scaling", "target_label_s", "label_select")


def ratios(csv: Path, method: str = "dsvb+-gru", baseline: str = "gru") -> pd.DataFrame:
    """Per scenario and budget (`first` selection): `method` / `baseline` for each domain and state group
    (physical units), the ratio of the means over the seeds both have; both named as in the `method` column."""
    rows = []
    both = pd.concat([runs(csv, "source"), runs(csv, "target")])
    both = both[(both["select"] == "first") | (both.seconds == 0)]
    for (sc, secs), sub in both.groupby(["scenario", "seconds"]):
        seeds = sorted(set(sub[sub.method == method].seed) & set(sub[sub.method == baseline].seed))
        if not seeds:
            continue
        row = {"scenario": int(sc), "seconds": secs, "seeds": ", ".join(str(int(k)) for k in seeds)}
        for domain in ("source", "target"):
            for g, _ in GROUPS:
                col = f"rmse_{g}_phys"
                m, b = (
                    sub[(sub.method == x) & (sub.domain == domain) & sub.seed.isin(seeds)][col].mean()
                    for x in (method, baseline)
                )
                row[f"{domain} {g}"] = m / b
        rows.append(row)
    return pd.DataFrame(rows)


def summary(df: pd.DataFrame) -> pd.DataFrame:
    """Mean, sd and count over seeds per (scenario, select, seconds, method) of each group's target RMSE."""
    cols = {f"{g}_{s}": (f"rmse_{g}_phys", s) for g, _ in GROUPS for s in ("mean", "std", "count")}
    return df.groupby(["scenario", "select", "seconds", "method", "base"]).agg(**cols).reset_index()


def _cell(r, g: str) -> str:
    mean, std, n = r[f"{g}_mean"], r[f"{g}_std"], int(r[f"{g}_count"])
    return f"{mean:.4f} ± {std:.4f}" if n > 1 else f"{mean:.4f} (n=1)"


def gap_table(s: pd.DataFrame) -> pd.DataFrame:
    """Per scenario, budget and labelled method: the share of the zero-shot-GRU-to-oracle gap closed, and
    the ratio to the best GRU (trained on source + labels, or fine-tuned) given the same labels."""
    rows = []
    for sc, sub in s.groupby("scenario"):
        zs = sub[(sub.seconds == 0) & (sub.method == "gru")]
        oracle = sub[(sub.seconds == 0) & (sub.method == "oracle-gru")]
        for (select, secs), cell in sub[sub.seconds > 0].groupby(["select", "seconds"]):
            for _, r in cell.iterrows():
                row = {
                    "scenario": sc,
                    "select": select,
                    "seconds": secs,
                    "method": r.method,
                    "seeds": int(r.force_count),
                }
                for g, unit in GROUPS:
                    row[f"{g} ({unit})"] = _cell(r, g)
                    if len(zs) and len(oracle):
                        z, o = zs[f"{g}_mean"].iloc[0], oracle[f"{g}_mean"].iloc[0]
                        row[f"{g} gap closed"] = f"{100 * (z - r[f'{g}_mean']) / (z - o):.0f} %"
                    grus = cell[cell.base.isin(GRUS)]  # every GRU given these labels, whatever its batches
                    if len(grus) and r.base not in GRUS:
                        row[f"{g} / best GRU"] = f"{r[f'{g}_mean'] / grus[f'{g}_mean'].min():.2f}"
                rows.append(row)
    return pd.DataFrame(rows).fillna("")


def coverage_table(df: pd.DataFrame) -> pd.DataFrame:
    """Per scenario, selection, budget and method: the mean +- sd over seeds of the share of the target
    states inside the 90 % interval, per state group, for the rows that record it."""
    cols = [f"coverage90_{g}" for g, _ in GROUPS]
    if not set(cols) <= set(df.columns):
        return pd.DataFrame()
    df = df.dropna(subset=cols, how="all")
    rows = []
    for (sc, select, secs, method), sub in df.groupby(["scenario", "select", "seconds", "method"]):
        row = {"scenario": int(sc), "select": select, "seconds": secs, "method": method, "seeds": len(sub)}
        for g, _ in GROUPS:
            v = 100 * sub[f"coverage90_{g}"].astype(float)
            row[f"{g} covered"] = f"{v.mean():.1f} ± {v.std():.1f} %" if len(v) > 1 else f"{v.mean():.1f} % (n=1)"
        rows.append(row)
    return pd.DataFrame(rows)


def _legend_entries(axes) -> tuple[list, list[str]]:
    """The handles and names of every panel's labelled artists, each name once, in order of first appearance."""
    legend = {}
    for ax in axes.flat:
        for h, n in zip(*ax.get_legend_handles_labels()):
            legend.setdefault(n, h)
    return list(legend.values()), list(legend)


def figure(s: pd.DataFrame, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    scenarios = sorted(s[s.seconds > 0].scenario.unique())
    fig, axes = plt.subplots(
        len(GROUPS), len(scenarios), figsize=(4.2 * len(scenarios), 3.4 * len(GROUPS)), squeeze=False
    )
    first = s[s["select"] == "first"]
    colour = {
        m: f"C{k % 10}" for k, m in enumerate(sorted(set(first[first.seconds > 0].method)))
    }  # the same in every panel
    for j, sc in enumerate(scenarios):
        sub = first[first.scenario == sc]
        for i, (g, unit) in enumerate(GROUPS):
            ax = axes[i, j]
            for method in sorted(set(sub[sub.seconds > 0].method)):
                m = sub[(sub.method == method) & (sub.seconds > 0)].sort_values("seconds")
                ax.errorbar(
                    m.seconds,
                    m[f"{g}_mean"],
                    yerr=m[f"{g}_std"].fillna(0),
                    marker="o",
                    capsize=3,
                    label=method,
                    color=colour[method],
                )
            for method, style, name in (
                ("gru", "--", "GRU zero-shot"),
                ("dsvb+-gru", "-.", "DSVB+ zero-shot"),
                ("oracle-gru", ":", "oracle GRU"),
            ):
                ref = sub[(sub.seconds == 0) & (sub.method == method)]
                if len(ref):
                    ax.axhline(ref[f"{g}_mean"].iloc[0], color="grey", linestyle=style, label=name)
            ax.set_xscale("log")
            budgets = sorted(set(sub[sub.seconds > 0].seconds))
            ax.set_xticks(budgets, [f"{b:g}" for b in budgets])
            ax.minorticks_off()
            ax.set_title(f"scenario {sc}: {g}")
            ax.set_xlabel("labelled seconds per target configuration")
            ax.set_ylabel(f"target RMSE ({unit})")
            ax.grid(alpha=0.3)
    axes[0, 0].legend(*_legend_entries(axes), fontsize=8)  # every panel's methods: a scenario may lack some
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    return path


def selection_figure(s: pd.DataFrame, path: Path) -> Path:
    """Target RMSE per label selection (first, random, uncertain, diverse): one panel per scenario and state group,
    a bar per labelled method and budget and selection, mean +- sd over seeds; the zero-shot GRU and the
    oracle as horizontal lines."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labelled = s[s.seconds > 0]
    scenarios = sorted(labelled.scenario.unique())
    selects = [x for x in LABEL_SELECTIONS if x in set(labelled["select"])]
    series = sorted({(m, secs) for m, secs in zip(labelled.method, labelled.seconds)}, key=lambda k: (k[1], k[0]))
    fig, axes = plt.subplots(
        len(GROUPS), len(scenarios), figsize=(5.2 * len(scenarios), 3.6 * len(GROUPS)), squeeze=False
    )
    width = 0.8 / max(1, len(series))
    for j, sc in enumerate(scenarios):
        sub = s[s.scenario == sc]
        for i, (g, unit) in enumerate(GROUPS):
            ax = axes[i, j]
            for k, (method, secs) in enumerate(series):
                rows = [sub[(sub.method == method) & (sub.seconds == secs) & (sub["select"] == x)] for x in selects]
                x = [n + (k - (len(series) - 1) / 2) * width for n, r in enumerate(rows) if len(r)]
                if x:
                    got = [r.iloc[0] for r in rows if len(r)]
                    ax.bar(
                        x,
                        [r[f"{g}_mean"] for r in got],
                        width,
                        yerr=[np.nan_to_num(r[f"{g}_std"]) for r in got],
                        capsize=2,
                        label=f"{method}, {secs:g} s",
                        color=f"C{k % 10}",
                    )  # one colour per series in every panel
            for method, style, name in (("gru", "--", "GRU zero-shot"), ("oracle-gru", ":", "oracle GRU")):
                ref = sub[(sub.seconds == 0) & (sub.method == method)]
                if len(ref):
                    ax.axhline(ref[f"{g}_mean"].iloc[0], color="grey", linestyle=style, label=name)
            ax.set_xticks(range(len(selects)), selects)
            ax.set_title(f"scenario {sc}: {g}")
            ax.set_ylabel(f"target RMSE ({unit})")
            ax.grid(alpha=0.3, axis="y")
    fig.legend(
        *_legend_entries(axes), loc="lower center", ncol=4, fontsize=8, frameon=False
    )  # below the panels: bars stay visible
    fig.tight_layout(rect=(0, 0.1, 1, 1))
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    return path


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--csv", type=Path, default=Path("docs/results/labels_runs.csv"))
    p.add_argument("--figure", type=Path, default=Path("docs/figures/label_efficiency.png"))
    p.add_argument(
        "--selection-figure",
        type=Path,
        default=None,
        help="also draw the target RMSE per label selection (first, random, uncertain, diverse) to this file",
    )
    p.add_argument(
        "--table1",
        type=Path,
        default=None,
        help="a Table I grid CSV: print the paper's DSVB-GRU / GRU beside DSVB+ / GRU (zero-shot)",
    )
    args = p.parse_args(argv)
    for method in RATIO_METHODS:
        rt = ratios(args.csv, method=method)
        if not len(rt):
            continue
        print(
            f"{method} / gru (the GRU trained on the same labels; ratio of mean RMSE in physical units over the "
            "seeds both have):"
        )
        print(rt.to_markdown(index=False, floatfmt=".2f"))
        print()
    if args.table1:
        print("zero-shot, the paper's DSVB-GRU / GRU (the Table I CSV, its own preset and scaling):")
        print(ratios(args.table1, method="dsvb-gru").to_markdown(index=False, floatfmt=".2f"))
        print()
    target = runs(args.csv)
    s = summary(target)
    ref = s[s.seconds == 0]
    print("zero-shot and oracle (target RMSE, mean ± sd over seeds):")
    print(
        pd.DataFrame(
            [
                {
                    "scenario": r.scenario,
                    "method": r.method,
                    "seeds": int(r.force_count),
                    **{f"{g} ({u})": _cell(r, g) for g, u in GROUPS},
                }
                for _, r in ref.iterrows()
            ]
        ).to_markdown(index=False)
    )
    print()
    print("labelled target seconds:")
    print(gap_table(s).to_markdown(index=False))
    cov = coverage_table(target)
    if len(cov):
        print("\n90 % intervals of the encoder Gaussian, share of the target states inside:")
        print(cov.to_markdown(index=False))
    if not np.isnan(s.force_mean).all():
        print(f"\nfigure: {figure(s, args.figure)}")
        if args.selection_figure is not None:
            print(f"figure: {selection_figure(s, args.selection_figure)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
