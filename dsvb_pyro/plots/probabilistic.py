"""Figures of the probabilistic outputs (``python -m dsvb_pyro.ppc``): state bands, predictive checks, reliability."""

from __future__ import annotations

import json

import numpy as np

from ._pyplot import pyplot as _pyplot

# dsvb_pyro.evaluation (torch, pyro, scipy) is imported inside the functions that need it,
# so that importing the figures stays as cheap as importing numpy.


def pick_states(truth: np.ndarray, groups: dict, names=None) -> list[int]:
    """Pick one state per group to show: the one that moves most (largest std of the truth).

    E.g. force_z and the tip marker.
    """
    out = []
    for _, idx in groups.items():
        idx = list(idx)
        sd = np.nanstd(np.asarray(truth, dtype=float)[:, idx], axis=0)
        sd = np.where(np.isfinite(sd), sd, -1.0)
        out.append(idx[int(np.argmax(sd))])
    return out


def plot_state_series(
    time,
    truth,
    predictions: dict,
    states,
    names,
    units,
    bands: dict | None = None,
    axes=None,
    title: str | None = None,
    seconds: float | None = None,
):
    """Truth vs estimates over time, one panel per state index in `states`, with shaded intervals.

    predictions: {label: [T, n_x]}; bands: {label: (lo, hi)} [T, n_x] each; `seconds`
    limits the plot to the first seconds of the series.
    """
    plt = _pyplot()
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
                ax.fill_between(
                    time[:n], lo[:n, j], hi[:n, j], color=c, alpha=0.25, lw=0, label=f"{label} 90% interval"
                )
            ax.plot(time[:n], np.asarray(pred)[:n, j], color=c, lw=1.0, label=label)
        ax.set_ylabel(f"{names[j]} ({units[j]})" if units[j] else names[j])
    axes[-1].set_xlabel("time (s)")
    axes[0].legend(loc="upper right", fontsize=8, ncol=3)
    if title:
        axes[0].set_title(title, fontsize=9)
    fig.tight_layout()
    return fig


def plot_state_bands(
    series: dict, names, units, groups, configurations=None, seconds: float | None = 60.0, level: float = 0.9
):
    """Draw the truth, the DSVB mean with its 90% band and the baselines, per configuration.

    The configurations default to the first source and the first target.

    `series` as ``evaluation.calibration.CalibrationResult.series``: {cfg: {"domain", "time", "truth", "samples" [S,
    T, n_x], ..., baseline label: [T, n_x]}}.
    """
    from ..evaluation.scores import central_interval

    plt = _pyplot()
    if configurations is None:
        configurations = []
        for d in ("source", "target"):
            configurations += [c for c, s in series.items() if s["domain"] == d][:1]
    states = pick_states(series[configurations[0]]["truth"], groups, names)
    fig, axes = plt.subplots(
        len(states),
        len(configurations),
        figsize=(6.5 * len(configurations), 2.4 * len(states)),
        squeeze=False,
        sharex="col",
    )
    for c, cfg in enumerate(configurations):
        s = series[cfg]
        lo, hi = central_interval(s["samples"], level)
        preds = {"DSVB": s["samples"].mean(0)}
        preds |= {
            k: v for k, v in s.items() if k not in ("domain", "time", "truth", "samples", "recal", "loc", "scale")
        }
        plot_state_series(
            s["time"],
            s["truth"],
            preds,
            states,
            names,
            units,
            bands={"DSVB": (lo, hi)},
            axes=axes[:, c],
            title=f"{cfg} ({s['domain']}, Test)",
            seconds=seconds,
        )
    fig.tight_layout()
    return fig


def _units_attr(ds) -> dict:
    try:
        return json.loads(ds.attrs.get("units", "{}"))
    except ValueError:
        return {}


def plot_ppc_density(idata, num_pp_samples: int = 50, seed: int = 0):
    """``arviz.plot_ppc`` of the measurements: observed vs replicated densities, one panel per measurement."""
    from ..evaluation.arviz_export import import_arviz

    _pyplot()
    az = import_arviz()
    pp = idata.posterior_predictive
    num_pp_samples = min(num_pp_samples, pp.sizes["chain"] * pp.sizes["draw"])
    axes = az.plot_ppc(
        idata, var_names=["y"], flatten=["window", "time"], num_pp_samples=num_pp_samples, random_seed=seed, show=False
    )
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
    plt = _pyplot()
    obs = idata.observed_data["y"]
    rep = (
        idata.posterior_predictive["y"]
        .stack(sample=("chain", "draw"))
        .transpose("sample", "window", "time", "measurement")
        .values
    )
    dom = obs["domain"].values.astype(str)
    if windows is None:
        windows = [int(np.flatnonzero(dom == d)[0]) for d in ("source", "target") if (dom == d).any()]
    meas = [str(m) for m in obs["measurement"].values]
    units = _units_attr(idata.observed_data)
    time_s = (
        idata.constant_data["time_s"].values
        if "constant_data" in idata.groups() and "time_s" in idata.constant_data
        else None
    )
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


def plot_reliability(reliability: dict, levels=None):
    """Reliability diagram: empirical coverage of central intervals vs their nominal level, one panel per state group.

    levels: the nominal levels (default: ``evaluation.calibration.RELIABILITY_LEVELS``, those the calibration
    measured). reliability: {(domain, variant, group): coverage per level}, as
    ``evaluation.calibration.CalibrationResult.reliability``.
    """
    if levels is None:
        from ..evaluation.calibration import RELIABILITY_LEVELS as levels
    plt = _pyplot()
    groups = list(dict.fromkeys(k[2] for k in reliability))
    fig, axes = plt.subplots(1, len(groups), figsize=(4.2 * len(groups), 4.2), squeeze=False)
    styles = {"samples": "-", "recalibrated": "--"}
    colors = {"source": "C0", "target": "C3"}
    for ax, g in zip(axes[0], groups):
        ax.plot([0, 1], [0, 1], color="0.6", lw=1, ls=":")
        ax.fill_between([0.85, 0.95], 0.85, 0.95, color="0.85", lw=0, label="85-95 % at 90 %")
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
