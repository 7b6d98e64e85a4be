"""What `ppc` does: posterior and prior predictive draws of a trained DSVB run, saved as an ArviZ netCDF, with
the PPC summary, the calibration table of the state posterior (and its baselines), the recalibration
factors and the figures. The parts live in :mod:`dsvb_pyro.evaluation` and :mod:`dsvb_pyro.plots`."""

from __future__ import annotations

import sys
import time as _time
from dataclasses import dataclass
from pathlib import Path

from ..data.schema import DataError
from ..evaluation.arviz_export import ppc_summary, to_inference_data
from ..evaluation.calibration import RELIABILITY_LEVELS, calibration_table
from ..evaluation.model_folders import find_model_dirs, resolve_dataset
from ..evaluation.predictive import posterior_predictive, ppc_windows, prior_predictive
from ..files.atomic import write_json
from ..files.locks import WriterLock
from ..training.device import resolve_device


def markdown_table(frame) -> str:
    """A markdown table (``DataFrame.to_markdown``); floats with 3 decimals, NaN (undefined, e.g. a point estimate's
    coverage) as n/a."""
    # tabulate's `missingval` stands in for None only, so NaN becomes None first
    return frame.astype(object).where(frame.notna(), None).to_markdown(index=False, floatfmt=".3f", missingval="n/a")


def run_ppc(
    checkpoint,
    out,
    data=None,
    num_samples: int = 100,
    windows: int = 8,
    seed: int = 0,
    stride: int | None = None,
    whole: bool = False,
    figures: bool = True,
    progress: bool = False,
    trust_pickle: bool | None = None,
    device="cpu",
) -> dict:
    """Everything the CLI writes: netCDF, PPC summary, calibration table, recalibration factors, figures.

    The draws are made on `device` (the models load there); results are moved to the CPU.
    Returns a dict of paths and the tables (pandas).
    """
    from ..estimator import Estimator

    if num_samples < 2:
        raise DataError(f"--samples must be >= 2, got {num_samples}")
    if windows < 1:
        raise DataError(f"--windows must be >= 1, got {windows}")
    if stride is not None and stride < 1:
        raise DataError(f"--stride must be >= 1, got {stride}")
    t0 = _time.perf_counter()
    dsvb_dir, baseline_dirs = find_model_dirs(Path(checkpoint))
    loaded = Estimator.load(dsvb_dir, device=device)
    if not loaded.has_posterior:
        raise DataError(f"{dsvb_dir} holds a {loaded.label!r} model; the predictive checks need a DSVB checkpoint")
    dataset, data_path = resolve_dataset(loaded, dsvb_dir, data, progress=progress, trust_pickle=trust_pickle)
    if tuple(dataset.state_names) != tuple(loaded.state_names) or tuple(dataset.measurement_names) != tuple(
        loaded.measurement_names
    ):
        raise DataError(
            f"data {data_path} have states/measurements {dataset.state_names[:3]}.../{dataset.measurement_names}, "
            f"the model {loaded.state_names[:3]}.../{loaded.measurement_names}"
        )
    loaded.scenario.check_present(dataset)
    baselines = {}
    for lbl, d in baseline_dirs.items():
        try:
            baselines[lbl] = Estimator.load(d, device=device)
        except Exception as exc:  # a broken sibling should not stop the checks of the DSVB model
            print(f"warning: skipping baseline {d.name}: {' '.join(str(exc).split())}", file=sys.stderr)
    out = Path(out)
    (out / "figures").mkdir(parents=True, exist_ok=True)
    net = loaded.net
    net.eval()

    from tqdm.auto import tqdm

    stages = ["posterior predictive", "prior predictive", "calibration"] + (["figures"] if figures else [])
    bar = tqdm(total=len(stages), desc="ppc", unit="stage", file=sys.stderr, disable=not progress, leave=False)

    def stage(i: int) -> None:
        if i:
            bar.update(1)
        if i < len(stages):
            bar.set_description(f"ppc: {stages[i]} ({num_samples} draws)")

    stage(0)
    win = ppc_windows(dataset, loaded, "Test", windows)
    post = posterior_predictive(net, win.y_scaled, num_samples, seed=seed)
    stage(1)
    prior = prior_predictive(net, num_samples, len(win.y), win.y.shape[1], seed=seed + 1)
    idata = to_inference_data(loaded, win, post, prior)
    idata.attrs.update(
        {
            "checkpoint": str(dsvb_dir),
            "data": data_path,
            "seed": seed,
            "scenario": loaded.scenario.name,
            "note": "physical units; observed y are the measurements as the model sees them (scaled, clipped to the "
            "source range where the scaler clips, mapped back)",
        }
    )
    nc = out / "ppc.nc"
    idata.to_netcdf(str(nc))
    summary = ppc_summary(idata)
    summary.to_csv(out / "ppc_summary.csv", index=False)
    (out / "ppc_summary.md").write_text(markdown_table(summary) + "\n")

    stage(2)
    cal = calibration_table(loaded, dataset, num_samples, seed, stride=stride, whole=whole, baselines=baselines)
    stage(3)
    cal.table.to_csv(out / "calibration.csv", index=False)
    scope = "whole sequences" if whole else f"windows of {loaded.preset.train.seq_len} at stride {cal.stride}, stitched"
    head = (
        f"Calibration of the state posterior on the Test split ({scope}; {num_samples} samples; seed {seed}); "
        f"checkpoint {dsvb_dir}; recalibration fitted on {cal.recalibration.fitted_on_}\n\n"
    )
    (out / "calibration.md").write_text(
        head
        + markdown_table(cal.table.drop(columns=["note"]))
        + "\n\nNotes:\n\n"
        + "\n".join(f"- {m}: {n}" for m, n in dict(zip(cal.table["method"], cal.table["note"])).items())
        + "\n"
    )
    write_json(out / "recalibration.json", cal.recalibration.to_dict())
    paths = {
        "netcdf": nc,
        "ppc_summary": out / "ppc_summary.csv",
        "calibration": out / "calibration.csv",
        "calibration_md": out / "calibration.md",
        "recalibration": out / "recalibration.json",
    }
    if figures:
        from .. import plots

        plt = plots.pyplot()

        figs = {
            "ppc_kde": plots.plot_ppc_density(idata),
            "ppc_timeseries": plots.plot_ppc_timeseries(idata),
            "reliability": plots.plot_reliability(cal.reliability, RELIABILITY_LEVELS),
            "state_bands": plots.plot_state_bands(
                cal.series, loaded.state_names, loaded.state_units, loaded.state_groups
            ),
        }
        for name, fig in figs.items():
            p = out / "figures" / f"{name}.png"
            fig.savefig(p, dpi=110, bbox_inches="tight")
            plt.close(fig)
            paths[name] = p
        stage(4)
    bar.close()
    write_json(
        out / "ppc.json",
        {
            "checkpoint": str(dsvb_dir),
            "data": data_path,
            "samples": num_samples,
            "windows_per_configuration": windows,
            "seed": seed,
            "stride": cal.stride,
            "whole": whole,
            "recalibration": cal.recalibration.to_dict(),
            "recalibration_held_out": cal.held_out,
            "diagnostic_factor_for_90pct_on_test": cal.factor_needed,
            "seconds": round(_time.perf_counter() - t0, 1),
            "files": {k: str(v) for k, v in paths.items()},
        },
    )
    return {"paths": paths, "idata": idata, "summary": summary, "calibration": cal, "loaded": loaded}


@dataclass
class PPCRequest:
    """Which run to check: the options of `python -m dsvb_pyro.ppc`, one field each."""

    model: Path  # a run folder, a model folder or its model.pt
    out: Path  # the output folder
    data: Path | None = None  # default: the data the run was trained on
    samples: int = 100
    windows: int = 8
    seed: int = 0
    stride: int | None = None
    whole: bool = False
    device: str = "auto"
    no_figures: bool = False
    no_progress: bool = False
    overwrite: bool = False  # replace the files ppc writes where --out holds them
    trust_pickle: bool = False


#: What `ppc` writes into its --out folder (FIGURES under figures/): nothing else there is touched.
OUTPUTS = (
    "ppc.nc",
    "ppc_summary.csv",
    "ppc_summary.md",
    "calibration.csv",
    "calibration.md",
    "recalibration.json",
    "ppc.json",
)
FIGURES = ("ppc_kde.png", "ppc_timeseries.png", "reliability.png", "state_bands.png")


def refuse_to_replace(out: Path, overwrite: bool, figures: bool = True) -> None:
    """Refuse an --out folder that holds a file of the name ppc writes, unless `overwrite`: a user's own
    ``calibration.md`` is never written over without leave."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise DataError(f"--out {out}: is a file, not a folder")
    names = [*OUTPUTS, *(f"figures/{f}" for f in (FIGURES if figures else ()))]
    there = [n for n in names if (out / n).exists()]
    if there and not overwrite:
        more = f" (and {len(there) - 1} more of ppc's files)" if len(there) > 1 else ""
        raise DataError(
            f"--out {out} holds {there[0]}{more}: pass --overwrite to replace what ppc writes there, or choose "
            "another folder"
        )


def run(req: PPCRequest) -> dict:
    refuse_to_replace(req.out, req.overwrite, figures=not req.no_figures)
    with WriterLock(Path(req.out), folder=True):
        return _run(req)


def _run(req: PPCRequest) -> dict:
    return run_ppc(
        req.model,
        req.out,
        req.data,
        req.samples,
        req.windows,
        req.seed,
        req.stride,
        req.whole,
        figures=not req.no_figures,
        progress=not req.no_progress,
        trust_pickle=True if req.trust_pickle else None,
        device=resolve_device(req.device),
    )
