"""Which data, which scenario, which windows a command asks for, as typed requests, and reading them.

`fit`, `describe`, `adapt` and `experiment` name their data the same way (a table, its column mapping
or its columns; else the simulated PSF data), their scenario (a paper scenario, or source and target
configurations) and their window lengths (samples, or seconds converted with the data's sampling
interval). The command line fills these requests (cli/requests.py); Python callers build them directly.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from .io import data_file
from .schema import DataError


@dataclass
class DataRequest:
    """A table and how to read it, or (`data` None) the simulated PSF data of the preset."""

    data: Path | None = None  # PSF pickle, Parquet or CSV table, or a folder
    columns: Path | None = None  # TOML column mapping of a tidy table
    measurements: tuple | None = None  # measurement columns of a tidy table (with `states`; its other
    states: tuple | None = None  # columns named configuration, time and split: ColumnMapping's defaults)
    drop_constant: bool = False  # drop near-constant source measurement columns instead of refusing them
    max_abs: float | None = None  # refuse any value beyond +-max_abs
    trust_pickle: bool = False  # open a pickle (it runs the code it holds)


@dataclass
class ScenarioRequest:
    """A paper scenario (1-4 or its name), or custom `source` and `target` configurations."""

    scenario: str | None = "1"
    source: tuple | None = None
    target: tuple | None = None


@dataclass
class WindowRequest:
    """Window lengths as given: samples (``"100"``) or seconds (``"8s"``); None keeps the preset's."""

    window: str | None = None
    stride: str | None = None
    eval_stride: str | None = None

    @property
    def given(self) -> bool:
        return bool(self.window or self.stride or self.eval_stride)


def load_data(req: DataRequest, data_config, progress: bool = True):
    """(data set, the path it came from): the table `req` names, or the simulated PSF data of `data_config`."""
    from .io import load_dataset
    from .simulator import default_data_dir, ensure_simulated

    if req.data is None:
        if req.columns or req.measurements or req.states:
            raise DataError("--columns/--measurements/--states describe a table given with --data")
        d = data_config
        out = default_data_dir(d.train_len, d.test_len)
        return ensure_simulated(
            out, seed=d.sim_seed, train_len=d.train_len, test_len=d.test_len, progress=progress
        ), out
    mapping = None
    if req.columns is not None:
        from .columns import ColumnMapping

        if not Path(req.columns).exists():
            raise DataError(f"column mapping file not found: {req.columns}")
        if not Path(req.columns).is_file():
            raise DataError(f"--columns {req.columns}: is a folder, not a TOML column mapping file")
        mapping = ColumnMapping.from_toml(req.columns)
    elif req.measurements or req.states:
        from .columns import ColumnMapping

        if not (req.measurements and req.states):
            raise DataError("a tidy table needs both --measurements and --states (or a --columns TOML file)")
        mapping = ColumnMapping(measurements=tuple(req.measurements), states=tuple(req.states))
    trust = True if req.trust_pickle else None
    data_file(req.data, trust)
    return load_dataset(req.data, mapping, trust_pickle=trust), req.data


def load_data_file(path: Path, columns: Path | None, trust_pickle=None):
    """The data set at `path` (any format fit reads), with the column mapping of the TOML `columns` if given."""
    from .columns import ColumnMapping
    from .io import load_dataset

    mapping = None
    if columns is not None:
        if not Path(columns).is_file():
            raise DataError(f"column mapping file not found: {columns}")
        mapping = ColumnMapping.from_toml(columns)
    data_file(path, trust_pickle)
    return load_dataset(path, mapping, trust_pickle=trust_pickle)


def scenario_of(req: ScenarioRequest):
    """The scenario of `source`/`target`, else of `scenario`; None when neither is given."""
    from .scenarios import custom_scenario, get_scenario

    if req.source or req.target:
        if not (req.source and req.target):
            raise DataError("a custom scenario needs both --source and --target")
        return custom_scenario(req.source, req.target)
    return get_scenario(req.scenario) if req.scenario is not None else None


def window_overrides(req: WindowRequest, dataset, configurations=None) -> dict:
    """TrainConfig overrides (seq_len, stride, eval_stride) in samples from the lengths `req` gives.

    Seconds are converted with the median sampling interval of the Train recordings of
    `configurations` (all if None).
    """
    from .timing import dataset_interval, parse_length, to_samples

    flags = {"seq_len": "--window", "stride": "--stride", "eval_stride": "--eval-stride"}
    given = {k: v for k, v in (("seq_len", req.window), ("stride", req.stride), ("eval_stride", req.eval_stride)) if v}
    seconds = any(parse_length(v, flags[k])[1] == "s" for k, v in given.items())
    interval = dataset_interval(dataset, configurations) if seconds else None
    return {k: to_samples(v, interval, flags[k]) for k, v in given.items()}


def sampling_warnings(dataset, configurations) -> list[str]:
    """Warnings about the time axis of `configurations`: irregular sampling, or rates that differ between them."""
    from .timing import IRREGULAR_TOLERANCE, sampling

    lines, rates = [], {}
    for cfg in configurations:
        for split in ("Train", "Test"):
            if not dataset.has(cfg, split):
                continue
            s = sampling(dataset.get(cfg, split))
            if split == "Train":
                rates[cfg] = s.rate
            if not s.regular:
                lines.append(
                    f"{cfg} ({split}): irregular sampling: {100 * s.irregular_share:.1f} % of intervals are more than "
                    f"{100 * IRREGULAR_TOLERANCE:.0f} % off the median {s.interval:.4g} s (min {s.min_interval:.4g} s, "
                    f"max {s.max_interval:.4g} s); windows count samples, not seconds"
                )
    known = {c: r for c, r in rates.items() if r == r}
    if known and max(known.values()) > 1.01 * min(known.values()):
        listing = ", ".join(f"{c} {r:.3g} Hz" for c, r in known.items())
        lines.append(
            f"configurations are sampled at different rates ({listing}): a window of N samples spans different times"
        )
    return lines
