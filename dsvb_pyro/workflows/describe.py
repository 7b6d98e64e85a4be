"""What `describe` does: read a data set and say what it holds, per configuration and split."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from ..config import get_preset
from ..data.requests import DataRequest, ScenarioRequest, load_data, sampling_warnings, scenario_of
from ..data.schema import DataError
from ..files.atomic import atomic_write


@dataclass
class DescribeRequest:
    """What to describe: the options of `python -m dsvb_pyro.describe`, one field each."""

    data: DataRequest = field(default_factory=DataRequest)
    scenario: ScenarioRequest = field(default_factory=lambda: ScenarioRequest(scenario=None))
    plot: Path | None = None  # a figure of the ranges, written by the command
    overwrite: bool = False
    no_progress: bool = False


@dataclass
class DescribeResult:
    text: str
    warnings: list
    figure: object | None


def _fmt(frame, percent=False) -> str:
    if percent:
        return frame.to_string(float_format=lambda v: f"{100 * v:.1f} %", na_rep="-")
    return frame.to_string(index=False, float_format=lambda v: f"{v:.4g}")


def report(dataset, data_path, scenario=None) -> str:
    from ..data.summary import coverage_table, outside_table, range_table, sampling_table, shifted_measurements

    names = lambda ns, us: ", ".join(f"{n} [{u}]" if u else n for n, u in zip(ns, us))  # noqa: E731
    lines = [
        f"data: {data_path} "
        f"({dataset.meta.get('format', 'simulated' if 'simulator_version' in dataset.meta else 'data')}; "
        f"{len(dataset.configurations)} configurations)",
        f"measurements ({dataset.n_y}): {names(dataset.measurement_names, dataset.measurement_units)}",
        f"states ({dataset.n_x}): {names(dataset.state_names, dataset.state_units)}",
        f"split: {dataset.meta.get('split_from', 'column')}",
        "",
        "sampling per configuration and split (labelled: share of state values with a label)",
    ]
    samp = sampling_table(dataset)
    samp["labelled"] = samp["labelled"].map(lambda v: f"{100 * v:.1f} %")
    lines += [
        _fmt(samp),
        "",
        "label coverage per state (share of samples labelled, Train and Test)",
        _fmt(coverage_table(dataset), percent=True),
    ]
    lines += ["", "range per configuration (min..max, Train and Test)", range_table(dataset).to_string()]
    if scenario is not None:
        lines += [
            "",
            f"scenario {scenario.name}: source {'+'.join(scenario.source)} -> target {'+'.join(scenario.target)}",
            "share of the target's values (Train and Test; states where labelled) outside the source Train range",
            _fmt(outside_table(dataset, scenario), percent=True),
        ]
        lines += [_shift_line(s) for s in shifted_measurements(dataset, scenario)]
    return "\n".join(lines)


def _shift_line(shift: dict) -> str:
    unit = f" {shift['unit']}" if shift["unit"] else ""
    turns = shift["turns"]
    hint = (
        f"; {turns:+d} turn{'s' if abs(turns) > 1 else ''} of 2 pi is {turns * 2 * math.pi:+.4g}: an angle "
        "counted a turn further?"
        if turns
        else "; a sensor re-zeroed between the sessions?"
    )
    return (
        f"offset: {shift['name']}: the target's values look like the source's moved by {shift['offset']:+.4g}{unit} "
        f"(their 5-95 % quantiles differ by {shift['low']:+.4g} to {shift['high']:+.4g}; the source's middle half "
        f"spans {shift['iqr']:.4g}){hint} A model trained on the source reads the target as values it never saw"
        + (
            f"; fit --set wrap={shift['name']} reads the angle within half a turn of its centre on the source"
            if turns
            else ""
        )
    )


def run(req: DescribeRequest) -> DescribeResult:
    if req.plot is not None and req.plot.exists() and not req.overwrite:
        raise DataError(f"--plot {req.plot} exists: pass --overwrite to replace it, or choose another name")
    scenario = scenario_of(req.scenario)
    dataset, data_path = load_data(req.data, get_preset("fast").data, progress=not req.no_progress)
    if scenario is not None:
        scenario.validate(dataset)
    figure = None
    if req.plot is not None:
        from ..plots import plot_data_ranges

        figure = plot_data_ranges(dataset, scenario)
    return DescribeResult(
        report(dataset, data_path, scenario), sampling_warnings(dataset, dataset.configurations), figure
    )


def write_figure(figure, path: Path) -> None:
    """`figure` at `path`, written atomically: never half a figure over an old one."""
    with atomic_write(path) as tmp:
        figure.savefig(tmp, dpi=110, format=Path(path).suffix.lstrip(".").lower())
