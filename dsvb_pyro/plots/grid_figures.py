"""Figures of the experiment grid (``python -m dsvb_pyro.experiment``).

Force and tip series, t-SNE of domains, training curves.
"""

from __future__ import annotations

import numpy as np

from ._pyplot import pyplot as _pyplot


def resultant_force_and_tip(x, names) -> tuple[np.ndarray, np.ndarray]:
    """Return |F| = hypot(force_x, force_z) and the tip marker's distance from the base.

    The markers are in the finger-base frame.
    """
    names = list(names)
    x = np.asarray(x, dtype=float)
    markers = sorted({int(n.split("_")[1]) for n in names if n.startswith("marker_") and n.endswith("_x")})
    if not {"force_x", "force_z"} <= set(names) or not markers:
        raise ValueError("resultant force and tip distance need the PSF states force_x, force_z and marker_<i>_x/_z")
    tip = markers[-1]
    f = np.hypot(x[:, names.index("force_x")], x[:, names.index("force_z")])
    d = np.hypot(x[:, names.index(f"marker_{tip}_x")], x[:, names.index(f"marker_{tip}_z")])
    return f, d


def plot_force_tip_series(rows: list, names, seconds: float | None = 120.0):
    """Draw the paper's Fig. 3: resultant contact force and tip-marker distance over time, one scenario per row.

    rows: [{"title", "time" [T], "truth" [T, n_x], "predictions": {label: [T, n_x]}}], physical units.
    """
    plt = _pyplot()
    fig, axes = plt.subplots(len(rows), 2, figsize=(13, 2.6 * len(rows)), squeeze=False)
    for r, row in enumerate(rows):
        t = np.asarray(row["time"], dtype=float)
        t = t - t[0]
        n = len(t) if seconds is None else max(2, int(np.searchsorted(t, seconds)))
        series = {"truth": row["truth"], **row["predictions"]}
        for k, (label, x) in enumerate(series.items()):
            f, d = resultant_force_and_tip(np.asarray(x)[:n], names)
            style = {"color": "k", "lw": 1.4} if label == "truth" else {"color": f"C{k - 1}", "lw": 1.0}
            axes[r, 0].plot(t[:n], f, label=label, **style)
            axes[r, 1].plot(t[:n], d, label=label, **style)
        axes[r, 0].set_ylabel("|F| (N)")
        axes[r, 1].set_ylabel("tip distance (mm)")
        axes[r, 0].set_title(row["title"], fontsize=9, loc="left")
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    axes[0, 1].legend(loc="upper right", fontsize=8, ncol=3)
    fig.tight_layout()
    return fig


def plot_tsne_domains(rows: list, seed: int = 0, perplexity: float = 30.0):
    """Draw the paper's Fig. 4: t-SNE of ground-truth states and of DSVB posterior-mean states, coloured by domain.

    rows: [{"title", "truth" [N, n_x], "latent" [N, n_x], "domain" [N] ("source"/"target")}], one row of panels each.
    """
    from sklearn.manifold import TSNE

    plt = _pyplot()
    fig, axes = plt.subplots(len(rows), 2, figsize=(10, 4.6 * len(rows)), squeeze=False)
    colors = {"source": "C0", "target": "C3"}
    for r, row in enumerate(rows):
        dom = np.asarray(row["domain"])
        for c, (key, what) in enumerate((("truth", "ground-truth states"), ("latent", "DSVB posterior mean states"))):
            x = np.asarray(row[key], dtype=float)
            emb = TSNE(
                n_components=2, perplexity=min(perplexity, (len(x) - 1) / 3), init="pca", random_state=seed
            ).fit_transform(x)
            ax = axes[r, c]
            for d in ("source", "target"):
                sel = dom == d
                ax.scatter(emb[sel, 0], emb[sel, 1], s=3, alpha=0.5, color=colors[d], label=d, rasterized=True)
            ax.set_title(f"{row['title']}: {what}", fontsize=9)
            ax.set_xticks([])
            ax.set_yticks([])
        axes[r, 0].legend(markerscale=4, fontsize=8)
    fig.tight_layout()
    return fig


TRAINING_TERMS = (
    ("elbo", "ELBO (per step)"),
    ("kl", "KL"),
    ("nll_label", "label NLL"),
    ("bce", "discriminator BCE"),
    ("disc_acc", "discriminator accuracy"),
    ("mse", "baseline MSE"),
)


def plot_training_curves(histories: dict):
    """Loss terms and discriminator accuracy per epoch, one row per scenario, one colour per method (a line per seed).

    histories: {(scenario, method, seed): [per-epoch dicts as FitState.history]}.
    """
    plt = _pyplot()
    terms = [(k, t) for k, t in TRAINING_TERMS if any(k in rec for h in histories.values() for rec in h)]
    scenarios = sorted({k[0] for k in histories})
    methods = sorted({k[1] for k in histories})
    color = {m: f"C{i}" for i, m in enumerate(methods)}
    fig, axes = plt.subplots(
        len(scenarios), len(terms), figsize=(3.3 * len(terms), 2.6 * len(scenarios)), squeeze=False
    )
    handles = {}
    for (sc, method, _seed), hist in sorted(histories.items()):
        r = scenarios.index(sc)
        for c, (k, _) in enumerate(terms):
            pts = [(rec["epoch"], rec[k]) for rec in hist if k in rec and np.isfinite(rec[k])]
            if pts:
                e, v = zip(*pts)
                (line,) = axes[r, c].plot(e, v, color=color[method], lw=1, alpha=0.8)
                handles.setdefault(method, line)
    for r, sc in enumerate(scenarios):
        for c, (k, title) in enumerate(terms):
            ax = axes[r, c]
            ax.set_title(f"S{sc}: {title}", fontsize=9)
            if k == "disc_acc":
                ax.axhline(0.5, color="0.6", lw=0.8, ls=":")
    fig.legend(
        list(handles.values()),
        list(handles),
        loc="lower center",
        ncol=max(len(handles), 1),
        fontsize=8,
        bbox_to_anchor=(0.5, 1.0),
    )
    for ax in axes[-1]:
        ax.set_xlabel("epoch")
    fig.tight_layout()
    return fig


#: The colour of a paired ratio's verdict in a forest plot.
VERDICT_COLOURS = {"better": "tab:green", "worse": "tab:red", "level": "0.45", "n/a": "0.7"}


def plot_forest(entries: list, title: str = ""):
    """Draw a forest plot: one line per paired ratio, its geometric mean and 95 % interval on a log axis.

    entries: ``[(label, Ratio), ...]`` (experiments.intervals.Ratio), drawn top to bottom in that order and
    coloured by verdict (better: the interval below 1; worse: above; level: across it).
    """
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(8.0, 0.26 * len(entries) + 1.2))
    for i, (_, r) in enumerate(entries):
        y = len(entries) - 1 - i
        colour = VERDICT_COLOURS.get(r.verdict, "0.7")
        if np.isfinite(r.lo) and np.isfinite(r.hi):
            ax.plot([r.lo, r.hi], [y, y], color=colour, lw=2)
        ax.plot([r.ratio], [y], "o", color=colour, ms=5)
    ax.axvline(1.0, color="0.3", lw=0.8, ls="--")
    ax.set_xscale("log")
    values = [v for _, r in entries for v in (r.lo, r.ratio, r.hi) if np.isfinite(v) and v > 0]
    lo, hi = (min(values), max(values)) if values else (0.5, 2.0)
    ticks = [t for t in (0.1, 0.2, 0.3, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 5.0) if lo / 1.2 <= t <= hi * 1.2]
    ax.set_xticks(ticks)
    ax.set_xticklabels([f"{t:g}" for t in ticks])
    ax.xaxis.set_minor_formatter(plt.NullFormatter())
    ax.set_yticks(range(len(entries)))
    ax.set_yticklabels([label for label, _ in reversed(entries)], fontsize=8)
    ax.set_xlabel("error ratio to the baseline, paired by seed, 95 % interval (below 1: lower error)", fontsize=8)
    if title:
        ax.set_title(title, fontsize=9)
    ax.tick_params(axis="x", labelsize=8)
    fig.tight_layout()
    return fig
