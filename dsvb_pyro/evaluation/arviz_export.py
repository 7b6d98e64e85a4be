"""ArviZ export of a posterior predictive check, and the PPC summary read back from it.

:func:`to_inference_data` builds an ArviZ 0.x ``InferenceData`` in physical units:
``posterior`` (x: chain, draw, window, time, state), ``posterior_predictive`` and
``observed_data`` (y: window, time, measurement), ``log_likelihood`` (y: the
pointwise log density of the observed measurements along each posterior path, for
``az.loo`` / ``az.compare``), ``prior`` / ``prior_predictive``, and ``constant_data``
with the true states ``x_true`` where known (NaN elsewhere) and the window times.

:func:`ppc_summary`: the share of observed measurements inside the central 90%
predictive interval, and posterior predictive p-values of the mean, std and lag-1
autocorrelation per measurement, per domain.
"""

from __future__ import annotations

import json
import warnings

import numpy as np

from .predictive import PPCWindows
from .scores import ppc_pvalues, predictive_interval_share


def import_arviz():
    """arviz, imported lazily and without its FutureWarning (ArviZ 0.x announces its 1.0 refactor on import)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        import arviz as az
    return az


def to_inference_data(loaded, windows: PPCWindows, post: dict, prior: dict | None = None):
    """An ArviZ ``InferenceData`` in physical units from scaled posterior/prior predictive draws.

    Groups: posterior (x), posterior_predictive (y), observed_data (y), log_likelihood (y,
    if `post` has ``log_likelihood``), prior (x) and prior_predictive (y) if `prior`,
    constant_data (x_true, NaN where no label; time_s).
    Dims chain (1), draw, window, time, state / measurement; coordinates name the
    states and measurements, and the windows carry configuration, domain and start.
    """
    import xarray as xr

    az = import_arviz()
    y_scaler, x_scaler = loaded.scalers
    states, meas = list(loaded.state_names), list(loaded.measurement_names)
    W, T = windows.y.shape[:2]
    win = {
        "window": np.arange(W),
        "configuration": ("window", windows.configuration.astype(str)),
        "domain": ("window", windows.domain.astype(str)),
        "start": ("window", windows.start.astype(np.int64)),
    }
    base = {**win, "time": np.arange(T), "state": states, "measurement": meas}

    def ds(name, values, dims, unit_names, units, chain=True):
        values = np.asarray(values, dtype=np.float32)
        if chain:
            values = values[None]
            dims = ("chain", "draw") + dims
        coords = {k: v for k, v in base.items() if (k in dims) or (isinstance(v, tuple) and v[0] in dims)}
        if chain:
            coords |= {"chain": [0], "draw": np.arange(values.shape[1])}
        da = xr.DataArray(values, dims=dims, coords=coords, name=name)
        return xr.Dataset({name: da}, attrs={"units": json.dumps(dict(zip(unit_names, units)))})

    x_units = list(loaded.state_units)
    y_units = list(getattr(loaded, "measurement_units", ()) or [""] * len(meas))
    groups = {
        "posterior": ds("x", x_scaler.inverse_transform(post["x"]), ("window", "time", "state"), states, x_units),
        "posterior_predictive": ds(
            "y", y_scaler.inverse_transform(post["y"]), ("window", "time", "measurement"), meas, y_units
        ),
        "observed_data": ds("y", windows.y, ("window", "time", "measurement"), meas, y_units, chain=False),
        "constant_data": ds("x_true", windows.x_true, ("window", "time", "state"), states, x_units, chain=False),
    }
    groups["constant_data"]["time_s"] = xr.DataArray(windows.time_s, dims=("window", "time"))
    if prior is not None:
        pw = prior["x"].shape[1]
        pbase = {"window": np.arange(pw), "time": np.arange(prior["x"].shape[2]), "state": states, "measurement": meas}
        for group, name, vals, dims, units in (
            ("prior", "x", x_scaler.inverse_transform(prior["x"]), ("window", "time", "state"), x_units),
            (
                "prior_predictive",
                "y",
                y_scaler.inverse_transform(prior["y"]),
                ("window", "time", "measurement"),
                y_units,
            ),
        ):
            coords = {k: v for k, v in pbase.items() if k in dims} | {"chain": [0], "draw": np.arange(vals.shape[0])}
            da = xr.DataArray(
                np.asarray(vals, np.float32)[None], dims=("chain", "draw") + dims, coords=coords, name=name
            )
            groups[group] = xr.Dataset(
                {name: da}, attrs={"units": json.dumps(dict(zip(states if name == "x" else meas, units)))}
            )
    idata = az.InferenceData(**groups)
    if "log_likelihood" in post:
        idata.extend(_log_likelihood(az, post["log_likelihood"], y_scaler, win, T, meas))
    return idata


def _log_likelihood(az, log_lik_scaled, y_scaler, win: dict, T: int, meas: list):
    """The ``log_likelihood`` group: log p(y | x) per draw and element, of y in physical units.

    The draws' densities are of the scaled y; y_scaled = a y + b per measurement, so the
    density of the physical y adds log a (the same for every draw: PSIS weights do not
    change, elpd values become comparable with models on other scalers).
    """
    log_a = -np.log(y_scaler.inverse_scale(np.ones(len(meas))))
    values = (np.asarray(log_lik_scaled, dtype=np.float64) + log_a)[None]  # chain 0
    dims = ["window", "time", "measurement"]  # those of observed_data's y
    out = az.from_dict(
        log_likelihood={"y": values},
        coords={"window": win["window"], "time": np.arange(T), "measurement": meas},
        dims={"y": dims},
    )
    out.log_likelihood = out.log_likelihood.assign_coords({k: v for k, v in win.items() if k != "window"})
    out.log_likelihood.attrs["note"] = (
        "nats; density of each observed measurement (physical units) given the posterior path of its draw"
    )
    return out


def ppc_summary(idata, level: float = 0.9) -> object:
    """Per measurement: share of observed values in the predictive `level` interval, p-values of mean, std, lag-1
    autocorrelation.

    Per domain (source / target windows) and for all windows.
    """
    import pandas as pd

    y_rep = (
        idata.posterior_predictive["y"]
        .stack(sample=("chain", "draw"))
        .transpose("sample", "window", "time", "measurement")
        .values
    )
    y_obs = idata.observed_data["y"].transpose("window", "time", "measurement").values
    dom = idata.observed_data["domain"].values.astype(str)
    meas = [str(m) for m in idata.observed_data["measurement"].values]
    rows = []
    for d in ("all", "source", "target"):
        sel = np.ones(len(dom), bool) if d == "all" else dom == d
        if not sel.any():
            continue
        share = predictive_interval_share(y_rep[:, sel], y_obs[sel], level)
        pv = ppc_pvalues(y_rep[:, sel], y_obs[sel])
        for j, m in enumerate(meas):
            rows.append(
                {
                    "windows": d,
                    "measurement": m,
                    f"in_{int(level * 100)}pct_interval": share[j],
                    **{f"p_{k}": float(v[j]) for k, v in pv.items()},
                }
            )
    return pd.DataFrame(rows)
