"""The figures people look at (matplotlib, safe under the Agg backend).

A plain module of functions: each takes data (and optionally axes) and returns
the matplotlib Figure it drew on. Nothing here writes files unless asked.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np


def _pyplot():
    """pyplot, lazily (matplotlib falls back to Agg where there is no display)."""
    import matplotlib.pyplot as plt

    return plt


def _state_index(dataset, name: str) -> int:
    try:
        return dataset.state_names.index(name)
    except ValueError:
        raise KeyError(f"data set has no state {name!r}; states: {', '.join(dataset.state_names)}") from None


def plot_recording_stretch(dataset, configuration: str, split: str = "Train", seconds: float = 60.0, ax=None, start_s: float = 0.0):
    """A stretch of one recording: pressure, flex reading, tip position and contact force.

    ``ax``: None (a new figure with four stacked panels) or a sequence of four Axes.
    Returns the Figure.
    """
    plt = _pyplot()
    rec = dataset.get(configuration, split)
    t = rec.time
    sel = (t >= t[0] + start_s) & (t < t[0] + start_s + seconds)
    if ax is None:
        fig, axes = plt.subplots(4, 1, figsize=(8, 7), sharex=True)
    else:
        axes = list(ax)
        if len(axes) != 4:
            raise ValueError(f"plot_recording_stretch needs 4 axes, got {len(axes)}")
        fig = axes[0].figure
    tt = t[sel] - t[sel][0] if sel.any() else t[sel]
    names = dataset.measurement_names
    units = dataset.measurement_units
    i_p = names.index("pressure") if "pressure" in names else 1
    i_f = names.index("flex") if "flex" in names else 0
    axes[0].plot(tt, rec.y[sel, i_p], lw=1.0, color="C0")
    axes[0].set_ylabel(f"pressure\n[{units[i_p]}]")
    axes[1].plot(tt, rec.y[sel, i_f], lw=1.0, color="C1")
    axes[1].set_ylabel(f"flex\n[{units[i_f].replace('ADC counts', 'counts')}]")
    n_mk = sum(1 for n in dataset.state_names if n.startswith("marker_") and n.endswith("_x"))
    ix = _state_index(dataset, f"marker_{n_mk}_x")
    iz = _state_index(dataset, f"marker_{n_mk}_z")
    axes[2].plot(tt, rec.x[sel, ix], lw=1.0, color="C2", label="tip x (bending)")
    axes[2].plot(tt, rec.x[sel, iz], lw=1.0, color="C3", label="tip z (axis)")
    axes[2].set_ylabel("tip marker\n[mm]")
    axes[2].legend(loc="upper right", fontsize=7, ncol=2)
    fx, fz = _state_index(dataset, "force_x"), _state_index(dataset, "force_z")
    axes[3].plot(tt, rec.x[sel, fx], lw=1.0, color="C4", label="force x")
    axes[3].plot(tt, rec.x[sel, fz], lw=1.0, color="C5", label="force z")
    axes[3].set_ylabel("force on bulb\n[N]")
    axes[3].legend(loc="upper right", fontsize=7, ncol=2)
    axes[3].set_xlabel("time [s]")
    axes[0].set_title(f"{configuration} ({split}), {seconds:g} s")
    for a in axes:
        a.grid(alpha=0.3)
    return fig


def plot_configurations(dataset, split: str = "Train", seconds: float = 60.0, configurations: Sequence[str] | None = None):
    """All configurations side by side: one column of four panels (see plot_recording_stretch) each."""
    plt = _pyplot()
    cfgs = tuple(configurations or dataset.configurations)
    fig, axes = plt.subplots(4, len(cfgs), figsize=(3.2 * len(cfgs), 7.5), sharex=True, sharey="row", squeeze=False)
    for j, cfg in enumerate(cfgs):
        plot_recording_stretch(dataset, cfg, split=split, seconds=seconds, ax=axes[:, j])
        axes[0, j].set_title(cfg, fontsize=9)
        if j:
            for a in axes[:, j]:
                a.set_ylabel("")
                leg = a.get_legend()
                if leg is not None:
                    leg.remove()
    fig.tight_layout()
    return fig


def plot_finger_shapes(
    pressures_kpa: Sequence[float] = (0, 10, 20, 30, 40, 50, 60),
    params=None,
    contacts: Sequence[str] = ("free", "tip", "surface"),
    surface_bulb_z_mm: float = 65.0,
    ax=None,
):
    """Steady finger shapes (base layer, markers) at several pressures, with the bulb where there is one.

    One panel per contact case ("free", "tip", "surface"; surface with the bulb
    at ``surface_bulb_z_mm`` along the finger axis). ``ax``: None or a sequence
    of Axes, one per contact case. Returns the Figure.
    """
    plt = _pyplot()
    from matplotlib.patches import Circle

    from .data.simulator import PSFParams, static_shape

    P = params if params is not None else PSFParams()
    contacts = tuple(contacts)
    if ax is None:
        fig, axes = plt.subplots(1, len(contacts), figsize=(4.2 * len(contacts), 4.4), squeeze=False)
        axes = list(axes[0])
    else:
        axes = list(np.atleast_1d(ax))
        fig = axes[0].figure
    cmap = plt.get_cmap("viridis")
    p = np.asarray(pressures_kpa, dtype=float)
    for a, contact in zip(axes, contacts):
        bz = surface_bulb_z_mm if contact == "surface" else None
        r = static_shape(p, P, contact=contact, bulb_z_mm=bz)
        for i, pk in enumerate(p):
            m = np.vstack([[0.0, 0.0], r["markers"][i]])
            f = float(np.hypot(*r["force"][i]))
            label = f"{pk:g} kPa" + (f", {f:.2f} N" if contact != "free" else f", {r['tip_angle_deg'][i]:.0f}°")
            a.plot(m[:, 0], m[:, 1], "-o", ms=2.5, lw=1.5, color=cmap(i / max(len(p) - 1, 1)), label=label)
        if contact == "tip":
            a.add_patch(Circle((P.tip_bulb_x_mm, P.tip_bulb_z_mm), P.bulb_radius_mm, color="0.4", alpha=0.6))
        elif contact == "surface":
            a.add_patch(Circle((P.surface_bulb_x_mm, bz), P.bulb_radius_mm, color="0.4", alpha=0.6))
            a.axvline(P.surface_bulb_x_mm, color="0.6", ls=":", lw=1)
            a.plot([P.surface_bulb_x_mm] * 2, [P.surface_bulb_z_min_mm, P.surface_bulb_z_max_mm], color="0.3", lw=3, alpha=0.4)
        a.plot([-8, 8], [0, 0], color="k", lw=4)  # clamp at the base
        a.set_aspect("equal")
        a.set_xlim(-10, 95)
        a.set_ylim(-10, 110)
        a.set_xlabel("x [mm] (bending direction)")
        a.set_ylabel("z [mm] (finger axis, base frame)")
        title = {"free": "free", "tip": "tip contact"}.get(contact) or f"surface contact (bulb at z = {bz:g} mm)"
        a.set_title(title, fontsize=10)
        a.legend(fontsize=6.5, loc="lower left")
        a.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def plot_hysteresis(periods_s: Sequence[float] = (40.0, 12.0, 4.0), params=None, mean_kpa: float = 30.0, amp_kpa: float = 25.0, ax=None):
    """Pressure-to-tip-angle loops of the free finger under sinusoidal actuation at several periods."""
    plt = _pyplot()
    from .data.simulator import OUTPUT_DT_S, PSFParams, simulate_response

    P = params if params is not None else PSFParams()
    if ax is None:
        fig, ax = plt.subplots(figsize=(4.5, 4))
    else:
        fig = ax.figure
    for per in periods_s:
        T = int(round(5 * per / OUTPUT_DT_S)) + 1
        t = OUTPUT_DT_S * np.arange(T)
        r = simulate_response(mean_kpa + amp_kpa * np.sin(2 * np.pi * t / per), "free", P, warmup=True)
        n = int(round(per / OUTPUT_DT_S)) + 1
        ax.plot(r["pressure"][0, -n:], r["tip_angle_deg"][0, -n:], lw=1.2, label=f"period {per:g} s")
    ax.set_xlabel("chamber pressure [kPa]")
    ax.set_ylabel("tip angle [deg]")
    ax.set_title("hysteresis (free finger)", fontsize=10)
    ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    return fig


DOMAIN_COLOURS = {"source": "tab:blue", "target": "tab:orange", None: "tab:grey"}


def plot_data_ranges(dataset, scenario=None, ncols: int = 4):
    """One panel per measurement and state: its distribution in each configuration (both splits),
    boxes from the 25th to the 75th percentile, whiskers from the 1st to the 99th; source blue,
    target orange, other configurations grey. Where the target's boxes leave the source's,
    a scaler fitted on the source extrapolates (or clips)."""
    plt = _pyplot()
    from matplotlib.patches import Patch

    import matplotlib

    # `vert` is deprecated from matplotlib 3.10 on, where `orientation` replaces it
    new_api = tuple(int(v) for v in matplotlib.__version__.split(".")[:2]) >= (3, 10)
    horizontal = {"orientation": "horizontal"} if new_api else {"vert": False}
    configs = dataset.configurations
    domain = {c: (scenario.domain(c) if scenario is not None and c in scenario.configurations else None) for c in configs}
    panels = [("y", j, n, u) for j, (n, u) in enumerate(zip(dataset.measurement_names, dataset.measurement_units))]
    panels += [("x", j, n, u) for j, (n, u) in enumerate(zip(dataset.state_names, dataset.state_units))]
    ncols = min(ncols, len(panels))
    nrows = int(np.ceil(len(panels) / ncols))
    fig, axes = plt.subplots(nrows, ncols, figsize=(3.2 * ncols, 0.35 * len(configs) * nrows + 1.2 * nrows), squeeze=False)
    for a, (attr, j, name, unit) in zip(axes.flat, panels):
        data, labels = [], []
        for c in configs:
            v = np.concatenate([getattr(dataset.get(c, s), attr)[:, j] for s in ("Train", "Test") if dataset.has(c, s)])
            data.append(v[np.isfinite(v)])
            labels.append(c)
        drawn = [k for k, d in enumerate(data) if len(d)]
        box = a.boxplot([data[k] for k in drawn], positions=drawn, whis=(1, 99), showfliers=False, widths=0.6,
                        patch_artist=True, medianprops={"color": "black"}, **horizontal)
        for k, patch in zip(drawn, box["boxes"]):
            patch.set_facecolor(DOMAIN_COLOURS[domain[configs[k]]])
            patch.set_alpha(0.7)
        a.set_yticks(range(len(configs)), labels if a in axes[:, 0] else [""] * len(configs), fontsize=7)
        a.set_ylim(-0.7, len(configs) - 0.3)
        a.invert_yaxis()
        a.set_title(f"{'measurement' if attr == 'y' else 'state'} {name}" + (f" [{unit}]" if unit else ""), fontsize=8)
        a.tick_params(axis="x", labelsize=7)
        a.grid(alpha=0.3, axis="x")
    for a in list(axes.flat)[len(panels):]:
        a.set_visible(False)
    if scenario is not None:
        handles = [Patch(color=DOMAIN_COLOURS[d], alpha=0.7, label=d or "other") for d in ("source", "target", None)]
        fig.legend(handles=handles, loc="upper right", fontsize=8, ncols=3)
    fig.tight_layout(rect=(0, 0, 1, 0.97) if scenario is not None else None)
    return fig


# ============================================================================ experiment grid (python -m dsvb_pyro.experiment)
def _experiment_pyplot():
    import matplotlib.pyplot as plt

    return plt


def resultant_force_and_tip(x, names) -> tuple[np.ndarray, np.ndarray]:
    """|F| = hypot(force_x, force_z) and the tip marker's distance from the base (markers are in the finger-base frame)."""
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
    """The paper's Fig. 3: resultant contact force and tip-marker distance over time, one scenario per row.

    rows: [{"title", "time" [T], "truth" [T, n_x], "predictions": {label: [T, n_x]}}], physical units.
    """
    plt = _experiment_pyplot()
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
    """The paper's Fig. 4: t-SNE of ground-truth states and of DSVB posterior-mean states, coloured by domain.

    rows: [{"title", "truth" [N, n_x], "latent" [N, n_x], "domain" [N] ("source"/"target")}], one row of panels each.
    """
    from sklearn.manifold import TSNE

    plt = _experiment_pyplot()
    fig, axes = plt.subplots(len(rows), 2, figsize=(10, 4.6 * len(rows)), squeeze=False)
    colors = {"source": "C0", "target": "C3"}
    for r, row in enumerate(rows):
        dom = np.asarray(row["domain"])
        for c, (key, what) in enumerate((("truth", "ground-truth states"), ("latent", "DSVB posterior mean states"))):
            x = np.asarray(row[key], dtype=float)
            emb = TSNE(n_components=2, perplexity=min(perplexity, (len(x) - 1) / 3), init="pca", random_state=seed).fit_transform(x)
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


TRAINING_TERMS = (("elbo", "ELBO (per step)"), ("kl", "KL"), ("nll_label", "label NLL"), ("bce", "discriminator BCE"),
                  ("disc_acc", "discriminator accuracy"), ("mse", "baseline MSE"))


def plot_training_curves(histories: dict):
    """Loss terms and discriminator accuracy per epoch, one row per scenario, one colour per method (a line per seed).

    histories: {(scenario, method, seed): [per-epoch dicts as FitState.history]}.
    """
    plt = _experiment_pyplot()
    terms = [(k, t) for k, t in TRAINING_TERMS if any(k in rec for h in histories.values() for rec in h)]
    scenarios = sorted({k[0] for k in histories})
    methods = sorted({k[1] for k in histories})
    color = {m: f"C{i}" for i, m in enumerate(methods)}
    fig, axes = plt.subplots(len(scenarios), len(terms), figsize=(3.3 * len(terms), 2.6 * len(scenarios)), squeeze=False)
    handles = {}
    for (sc, method, seed), hist in sorted(histories.items()):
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
    fig.legend(list(handles.values()), list(handles), loc="lower center", ncol=max(len(handles), 1), fontsize=8, bbox_to_anchor=(0.5, 1.0))
    for ax in axes[-1]:
        ax.set_xlabel("epoch")
    fig.tight_layout()
    return fig


# ============================================================================ probabilistic outputs (python -m dsvb_pyro.ppc)
def _ppc_pyplot():
    import matplotlib.pyplot as plt

    return plt


def pick_states(truth: np.ndarray, groups: dict, names=None) -> list[int]:
    """One state per group to show: the one that moves most (largest std of the truth), e.g. force_z and the tip marker."""
    out = []
    for _, idx in groups.items():
        idx = list(idx)
        sd = np.nanstd(np.asarray(truth, dtype=float)[:, idx], axis=0)
        sd = np.where(np.isfinite(sd), sd, -1.0)
        out.append(idx[int(np.argmax(sd))])
    return out


def plot_state_series(time, truth, predictions: dict, states, names, units, bands: dict | None = None, axes=None,
                      title: str | None = None, seconds: float | None = None):
    """Truth vs estimates over time, one panel per state index in `states`, with shaded intervals.

    predictions: {label: [T, n_x]}; bands: {label: (lo, hi)} [T, n_x] each; `seconds`
    limits the plot to the first seconds of the series.
    """
    plt = _ppc_pyplot()
    states = list(states)
    if axes is None:
        fig, axes = plt.subplots(len(states), 1, figsize=(9, 2.4 * len(states)), sharex=True, squeeze=False)
        axes = axes[:, 0]
    else:
        axes = np.atleast_1d(axes)
        fig = axes[0].figure
    time = np.asarray(time, dtype=float)
    n = len(time) if seconds is None else max(2, int(np.searchsorted(time, time[0] + seconds)))
    for ax, j in zip(axes, states):
        ax.plot(time[:n], np.asarray(truth)[:n, j], color="k", lw=1.4, label="truth")
        for k, (label, pred) in enumerate(predictions.items()):
            c = f"C{k}"
            if bands and label in bands:
                lo, hi = bands[label]
                ax.fill_between(time[:n], lo[:n, j], hi[:n, j], color=c, alpha=0.25, lw=0, label=f"{label} 90% interval")
            ax.plot(time[:n], np.asarray(pred)[:n, j], color=c, lw=1.0, label=label)
        ax.set_ylabel(f"{names[j]} ({units[j]})" if units[j] else names[j])
    axes[-1].set_xlabel("time (s)")
    axes[0].legend(loc="upper right", fontsize=8, ncol=3)
    if title:
        axes[0].set_title(title, fontsize=9)
    fig.tight_layout()
    return fig


def plot_state_bands(series: dict, names, units, groups, configurations=None, seconds: float | None = 60.0, level: float = 0.9):
    """Per configuration (default: the first source and the first target), truth, DSVB mean with its 90% band, baselines.

    `series` as ``ppc.CalibrationResult.series``: {cfg: {"domain", "time", "truth", "samples" [S, T, n_x], ..., baseline label: [T, n_x]}}.
    """
    plt = _ppc_pyplot()
    if configurations is None:
        configurations = []
        for d in ("source", "target"):
            configurations += [c for c, s in series.items() if s["domain"] == d][:1]
    states = pick_states(series[configurations[0]]["truth"], groups, names)
    fig, axes = plt.subplots(len(states), len(configurations), figsize=(6.5 * len(configurations), 2.4 * len(states)), squeeze=False, sharex="col")
    for c, cfg in enumerate(configurations):
        s = series[cfg]
        q = np.quantile(s["samples"], [(1 - level) / 2, (1 + level) / 2], axis=0)
        preds = {"DSVB": s["samples"].mean(0)}
        preds |= {k: v for k, v in s.items() if k not in ("domain", "time", "truth", "samples", "recal", "loc", "scale")}
        plot_state_series(s["time"], s["truth"], preds, states, names, units, bands={"DSVB": (q[0], q[1])}, axes=axes[:, c],
                          title=f"{cfg} ({s['domain']}, Test)", seconds=seconds)
    fig.tight_layout()
    return fig


def _units_attr(ds) -> dict:
    import json

    try:
        return json.loads(ds.attrs.get("units", "{}"))
    except ValueError:
        return {}


def plot_ppc_density(idata, num_pp_samples: int = 50, seed: int = 0):
    """``arviz.plot_ppc`` of the measurements: observed vs replicated densities, one panel per measurement."""
    from .ppc import _arviz

    _ppc_pyplot()
    az = _arviz()
    pp = idata.posterior_predictive
    num_pp_samples = min(num_pp_samples, pp.sizes["chain"] * pp.sizes["draw"])
    axes = az.plot_ppc(idata, var_names=["y"], flatten=["window", "time"], num_pp_samples=num_pp_samples, random_seed=seed, show=False)
    axes = np.atleast_1d(axes).ravel()
    fig = axes[0].figure
    units = _units_attr(idata.observed_data)
    for ax in axes:
        for m, u in units.items():
            if m in ax.get_title() and u:
                ax.set_xlabel(f"{m} ({u})")
    fig.suptitle("posterior predictive check of the measurements (Test windows)", y=1.02)
    return fig


def plot_ppc_timeseries(idata, windows=None, level: float = 0.9):
    """Observed measurement vs the posterior predictive median and central `level` band over time.

    One row per measurement, one column per window (default: the first source and the first target window).
    """
    plt = _ppc_pyplot()
    obs = idata.observed_data["y"]
    rep = idata.posterior_predictive["y"].stack(sample=("chain", "draw")).transpose("sample", "window", "time", "measurement").values
    dom = obs["domain"].values.astype(str)
    if windows is None:
        windows = [int(np.flatnonzero(dom == d)[0]) for d in ("source", "target") if (dom == d).any()]
    meas = [str(m) for m in obs["measurement"].values]
    units = _units_attr(idata.observed_data)
    time_s = idata.constant_data["time_s"].values if "constant_data" in idata.groups() and "time_s" in idata.constant_data else None
    fig, axes = plt.subplots(len(meas), len(windows), figsize=(6 * len(windows), 2.3 * len(meas)), squeeze=False)
    for c, w in enumerate(windows):
        t = time_s[w] if time_s is not None else np.arange(obs.shape[1])
        lo, med, hi = np.quantile(rep[:, w], [(1 - level) / 2, 0.5, (1 + level) / 2], axis=0)
        for r, m in enumerate(meas):
            ax = axes[r, c]
            ax.fill_between(t, lo[:, r], hi[:, r], color="C0", alpha=0.3, lw=0, label=f"predictive {int(level * 100)}%")
            ax.plot(t, med[:, r], color="C0", lw=1, label="predictive median")
            ax.plot(t, obs.values[w, :, r], color="k", lw=1, label="observed")
            ax.set_ylabel(f"{m} ({units[m]})" if units.get(m) else m)
            if r == 0:
                ax.set_title(f"window {w}: {obs['configuration'].values[w]} ({dom[w]})", fontsize=9)
        axes[-1, c].set_xlabel("time (s)")
    axes[0, 0].legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    return fig


def plot_reliability(reliability: dict, levels):
    """Reliability diagram: empirical coverage of central intervals vs their nominal level, one panel per state group.

    reliability: {(domain, variant, group): coverage per level}, as ``ppc.CalibrationResult.reliability``.
    """
    plt = _ppc_pyplot()
    groups = list(dict.fromkeys(k[2] for k in reliability))
    fig, axes = plt.subplots(1, len(groups), figsize=(4.2 * len(groups), 4.2), squeeze=False)
    styles = {"samples": "-", "recalibrated": "--"}
    colors = {"source": "C0", "target": "C3"}
    for ax, g in zip(axes[0], groups):
        ax.plot([0, 1], [0, 1], color="0.6", lw=1, ls=":")
        ax.fill_between([0.85, 0.95], 0.85, 0.95, color="0.85", lw=0, label="goal at 90%")
        for (d, v, gg), cov in reliability.items():
            if gg == g:
                ax.plot(levels, cov, ls=styles.get(v, "-"), color=colors.get(d), marker=".", label=f"{d} {v}")
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1)
        ax.set_aspect("equal")
        ax.set_title(g)
        ax.set_xlabel("nominal central interval")
    axes[0, 0].set_ylabel("empirical coverage (Test)")
    axes[0, 0].legend(fontsize=8, loc="upper left")
    fig.tight_layout()
    return fig
