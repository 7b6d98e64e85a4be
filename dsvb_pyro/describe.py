"""`python -m dsvb_pyro.describe`: a report on a data set before anything is trained.

    python -m dsvb_pyro.describe robot.csv --columns robot.toml [--source a b --target c d] [--plot ranges.png]

Per configuration and split: samples, duration, sample rate and whether it is
regular; per state and configuration, the share of samples labelled; per
measurement and state, its range in each configuration. With a scenario (paper
scenario or --source/--target), the share of the target's measurements and
labelled states outside the source range, against what each scaling is fitted
on: this is what a scaler clips (``--scaling paper``) or extrapolates (the
default). ``--plot`` draws the per-configuration distributions, source vs target.
Without a file, the simulated PSF data of the ``fast`` preset are described.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from . import __version__
from .config import get_preset
from .exits import Parser, EPILOG, guarded
from .data_options import add_data_options, add_scenario_options, load_data, sampling_warnings, scenario_from


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog="python -m dsvb_pyro.describe", description=__doc__.split("\n\n")[0].split(": ", 1)[1],
                                epilog=EPILOG)
    p.add_argument("file", nargs="?", type=Path, help="data file or folder (default: the simulated PSF data)")
    add_data_options(p)
    add_scenario_options(p, default=None)
    p.add_argument("--plot", type=Path, metavar="OUT.png", help="draw the per-configuration distributions here")
    p.add_argument("--no-progress", action="store_true", help="no progress bar while simulating the default data")
    p.add_argument("--version", action="version", version=f"dsvb_pyro {__version__}")
    return p


def _fmt(frame, percent=False) -> str:
    if percent:
        return frame.to_string(float_format=lambda v: f"{100 * v:.1f} %", na_rep="-")
    return frame.to_string(index=False, float_format=lambda v: f"{v:.4g}")


def report(dataset, data_path, scenario=None) -> str:
    from .data.summary import coverage_table, outside_table, range_table, sampling_table

    names = lambda ns, us: ", ".join(f"{n} [{u}]" if u else n for n, u in zip(ns, us))  # noqa: E731
    lines = [
        f"data: {data_path} ({dataset.meta.get('format', 'simulated' if 'simulator_version' in dataset.meta else 'data')}; "
        f"{len(dataset.configurations)} configurations)",
        f"measurements ({dataset.n_y}): {names(dataset.measurement_names, dataset.measurement_units)}",
        f"states ({dataset.n_x}): {names(dataset.state_names, dataset.state_units)}",
        f"split: {dataset.meta.get('split_from', 'column')}",
        "",
        "sampling per configuration and split (labelled: share of state values with a label)",
    ]
    samp = sampling_table(dataset)
    samp["labelled"] = samp["labelled"].map(lambda v: f"{100 * v:.1f} %")
    lines += [_fmt(samp), "", "label coverage per state (share of samples labelled, Train and Test)", _fmt(coverage_table(dataset), percent=True)]
    lines += ["", "range per configuration (min..max, Train and Test)", range_table(dataset).to_string()]
    if scenario is not None:
        lines += [
            "",
            f"scenario {scenario.name}: source {'+'.join(scenario.source)} -> target {'+'.join(scenario.target)}",
            "share of the target's values (Train and Test; states where labelled) outside the source Train range",
            _fmt(outside_table(dataset, scenario), percent=True),
        ]
    return "\n".join(lines)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    args.data = args.file if args.file is not None else args.data
    return guarded(lambda: _describe(args))


def _describe(args) -> None:
    scenario = scenario_from(args)
    dataset, data_path = load_data(args, get_preset("fast").data, progress=not args.no_progress)
    if scenario is not None:
        scenario.validate(dataset)
    print(report(dataset, data_path, scenario))
    for line in sampling_warnings(dataset, dataset.configurations):
        print(f"warning: {line}", file=sys.stderr)
    if args.plot is not None:
        from .plots import plot_data_ranges

        args.plot.parent.mkdir(parents=True, exist_ok=True)
        plot_data_ranges(dataset, scenario).savefig(args.plot, dpi=110)
        print(f"figure: {args.plot}")


if __name__ == "__main__":
    sys.exit(main())
