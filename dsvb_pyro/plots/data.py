"""Figures of the simulator and of data sets: recordings, finger shapes, hysteresis, value ranges."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ._pyplot import pyplot as _pyplot


def _state_index(dataset, name: str) -> int:
    try:
        return dataset.state_names.index(name)
    except ValueError:
        raise KeyError(f"data set has no state {name!r}; states: {', '.join(dataset.state_names)}") from None


def plot_recording_stretch(
    dataset, configuration: str, split: str = "Train", seconds: float = 60.0, ax=None, start_s: float = 0.0
):
    """Draw a stretch of one recording: pressure, flex reading, tip position and contact force.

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


def plot_configurations(
    dataset, split: str = "Train", seconds: float = 60.0, configurations: Sequence[str] | None = None
):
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

    from ..data.simulator import PSFParams, static_shape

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
            a.plot(
                [P.surface_bulb_x_mm] * 2,
                [P.surface_bulb_z_min_mm, P.surface_bulb_z_max_mm],
                color="0.3",
                lw=3,
                alpha=0.4,
            )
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


def plot_hysteresis(
    periods_s: Sequence[float] = (40.0, 12.0, 4.0), params=None, mean_kpa: float = 30.0, amp_kpa: float = 25.0, ax=None
):
    """Pressure-to-tip-angle loops of the free finger under sinusoidal actuation at several periods."""
    plt = _pyplot()
    from ..data.simulator import OUTPUT_DT_S, PSFParams, simulate_response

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
    """Draw one panel per measurement and state: its distribution in each configuration (both splits).

    Boxes from the 25th to the 75th percentile, whiskers from the 1st to the 99th; source blue,
    target orange, other configurations grey. Where the target's boxes leave the source's,
    a scaler fitted on the source extrapolates (or clips).
    """
    plt = _pyplot()
    import matplotlib
    from matplotlib.patches import Patch

    # `vert` is deprecated from matplotlib 3.10 on, where `orientation` replaces it
    new_api = tuple(int(v) for v in matplotlib.__version__.split(".")[:2]) >= (3, 10)
    horizontal = {"orientation": "horizontal"} if new_api else {"vert": False}
    configs = dataset.configurations
    domain = {
        c: (scenario.domain(c) if scenario is not None and c in scenario.configurations else None) for c in configs
    }
    panels = [("y", j, n, u) for j, (n, u) in enumerate(zip(dataset.measurement_names, dataset.measurement_units))]
    panels += [("x", j, n, u) for j, (n, u) in enumerate(zip(dataset.state_names, dataset.state_units))]
    ncols = min(ncols, len(panels))
    nrows = int(np.ceil(len(panels) / ncols))
    fig, axes = plt.subplots(
        nrows, ncols, figsize=(3.2 * ncols, 0.35 * len(configs) * nrows + 1.2 * nrows), squeeze=False
    )
    for a, (attr, j, name, unit) in zip(axes.flat, panels):
        data, labels = [], []
        for c in configs:
            v = np.concatenate([getattr(dataset.get(c, s), attr)[:, j] for s in ("Train", "Test") if dataset.has(c, s)])
            data.append(v[np.isfinite(v)])
            labels.append(c)
        drawn = [k for k, d in enumerate(data) if len(d)]
        box = a.boxplot(
            [data[k] for k in drawn],
            positions=drawn,
            whis=(1, 99),
            showfliers=False,
            widths=0.6,
            patch_artist=True,
            medianprops={"color": "black"},
            **horizontal,
        )
        for k, patch in zip(drawn, box["boxes"]):
            patch.set_facecolor(DOMAIN_COLOURS[domain[configs[k]]])
            patch.set_alpha(0.7)
        a.set_yticks(range(len(configs)), labels if a in axes[:, 0] else [""] * len(configs), fontsize=7)
        a.set_ylim(-0.7, len(configs) - 0.3)
        a.invert_yaxis()
        a.set_title(f"{'measurement' if attr == 'y' else 'state'} {name}" + (f" [{unit}]" if unit else ""), fontsize=8)
        a.tick_params(axis="x", labelsize=7)
        a.grid(alpha=0.3, axis="x")
    for a in list(axes.flat)[len(panels) :]:
        a.set_visible(False)
    if scenario is not None:
        handles = [Patch(color=DOMAIN_COLOURS[d], alpha=0.7, label=d or "other") for d in ("source", "target", None)]
        fig.legend(handles=handles, loc="upper right", fontsize=8, ncols=3)
    fig.tight_layout(rect=(0, 0, 1, 0.97) if scenario is not None else None)
    return fig
