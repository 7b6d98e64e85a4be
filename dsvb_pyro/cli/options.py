"""Command-line options shared by `fit`, `describe` and `experiment`: which data, which scenario, which windows.

One place turns ``--data/--columns/--measurements/--states``, ``--source/--target/--scenario``
and ``--window/--stride/--eval-stride`` into a data set, a scenario and window lengths
in samples, so that every command reads a table the same way.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..data.io import data_file
from ..data.schema import DataError
from ..training.device import device_arg  # noqa: F401  (the commands' --device type)


def add_data_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--data", type=Path, help="data: PSF pickle, Parquet or CSV table, or a folder (default: simulated PSF data)"
    )
    p.add_argument("--columns", type=Path, help="TOML column mapping of a tidy table (see docs/examples/columns.toml)")
    p.add_argument("--measurements", nargs="+", metavar="COL", help="measurement columns of a tidy table")
    p.add_argument("--states", nargs="+", metavar="COL", help="state columns of a tidy table")
    p.add_argument(
        "--config-col", default="configuration", help="column naming the configuration (default configuration)"
    )
    p.add_argument(
        "--split-col", default="split", help="column with Train/Test (default split; absent: chronological split)"
    )
    p.add_argument("--time-col", default="time", help="column with time in seconds (default time)")
    p.add_argument(
        "--drop-constant",
        action="store_true",
        help="drop source measurement columns that are constant but for a jitter below a millionth of their "
        "magnitude (default: refuse them: scaled by that jitter, the target's values would be blown up)",
    )
    p.add_argument(
        "--max-abs",
        type=_positive_float,
        metavar="X",
        help="refuse any measurement or state value beyond +-X (besides the automatic check: a value 1e6 "
        "times a column's robust scale from its median)",
    )
    add_trust_option(p)


def _positive_float(text: str) -> float:
    import math

    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not (math.isfinite(v) and v > 0):
        raise argparse.ArgumentTypeError(f"must be a finite number > 0, got {text}")
    return v


def add_trust_option(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--trust-pickle",
        action="store_true",
        help="open a pickle given as data (.pkl, or a folder's new_soro_all.pkl): a pickle runs the code it "
        "holds, so only for files you trust (also: environment DSVB_TRUST_PICKLE=1)",
    )


def add_scenario_options(p: argparse.ArgumentParser, default: str | None = "1") -> None:
    p.add_argument(
        "--scenario",
        default=default,
        help="paper scenario: 1-4 or tip_to_surface, surface_to_tip, osc_to_rand, rand_to_osc"
        + (f" (default {default})" if default else ""),
    )
    p.add_argument("--source", nargs="+", metavar="CFG", help="source (labelled) configurations of a custom scenario")
    p.add_argument("--target", nargs="+", metavar="CFG", help="target (unlabelled) configurations of a custom scenario")


def length_arg(text: str) -> str:
    """An argparse type: a length in samples (a whole number >= 1) or in seconds (a positive number with an s
    suffix); a usage error (exit 2) otherwise. The text is kept: seconds become samples once the data are read."""
    from ..data.timing import parse_length

    try:
        parse_length(text)
    except DataError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("length ")) from None
    return text


def add_window_options(p: argparse.ArgumentParser) -> None:
    lengths = "in samples (100) or seconds (8s)"
    p.add_argument(
        "--window",
        type=length_arg,
        metavar="N|Ns",
        help=f"training and test window length, {lengths} (default: the preset's)",
    )
    p.add_argument(
        "--stride",
        type=length_arg,
        metavar="N|Ns",
        help=f"stride of the training windows, {lengths} (default: the preset's)",
    )
    p.add_argument(
        "--eval-stride",
        type=length_arg,
        metavar="N|Ns",
        help=f"stride of the stitched test windows, {lengths} (default: the preset's)",
    )


def load_data(args, data_config, progress: bool = True):
    """(data set, the path it came from): the table given with --data, or the simulated PSF data of `data_config`."""
    from ..data.io import load_dataset
    from ..data.simulator import default_data_dir, ensure_simulated

    if args.data is None:
        if args.columns or args.measurements or args.states:
            raise DataError("--columns/--measurements/--states describe a table given with --data")
        d = data_config
        out = default_data_dir(d.train_len, d.test_len)
        return ensure_simulated(
            out, seed=d.sim_seed, train_len=d.train_len, test_len=d.test_len, progress=progress
        ), out
    mapping = None
    if args.columns is not None:
        from ..data.columns import ColumnMapping

        if not args.columns.exists():
            raise DataError(f"column mapping file not found: {args.columns}")
        if not args.columns.is_file():
            raise DataError(f"--columns {args.columns}: is a folder, not a TOML column mapping file")
        mapping = ColumnMapping.from_toml(args.columns)
    elif args.measurements or args.states:
        from ..data.columns import ColumnMapping

        if not (args.measurements and args.states):
            raise DataError("a tidy table needs both --measurements and --states (or a --columns TOML file)")
        mapping = ColumnMapping(
            measurements=tuple(args.measurements),
            states=tuple(args.states),
            configuration=args.config_col,
            split=args.split_col,
            time=args.time_col,
        )
    trust = True if getattr(args, "trust_pickle", False) else None
    data_file(args.data, trust)
    return load_dataset(args.data, mapping, trust_pickle=trust), args.data


def add_threads_option(p: argparse.ArgumentParser, per: str = "the run") -> None:
    p.add_argument(
        "--threads",
        type=_positive_int,
        metavar="N",
        help=f"torch threads of {per} (default: the machine's cores, divided among the workers)",
    )


def _positive_int(text: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if v < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {v}")
    return v


def thread_plan(threads: int | None, workers: int = 1) -> tuple[int, str | None]:
    """(torch threads per worker, a warning or None): `threads`, else the cores divided among `workers`; the
    warning where OMP_NUM_THREADS (or `threads`) times the workers asks for more threads than there are cores."""
    import os

    cores = os.cpu_count() or 1
    n = threads or max(1, cores // max(workers, 1))
    env = os.environ.get("OMP_NUM_THREADS", "").strip()
    asked = int(env) if env.isdigit() and not threads else n
    if asked * workers > cores:
        source = f"OMP_NUM_THREADS={env}" if env.isdigit() and not threads else f"--threads {n}"
        return n, (
            f"{source} with {workers} worker{'s' if workers > 1 else ''} asks for {asked * workers} threads on "
            f"{cores} cores: the runs will slow each other down many times over; give --threads "
            f"{max(1, cores // max(workers, 1))}"
        )
    return (asked if env.isdigit() and not threads else n), None


def load_data_file(path: Path, columns: Path | None, trust_pickle=None):
    """The data set at `path` (any format fit reads), with the column mapping of the TOML `columns` if given."""
    from ..data.columns import ColumnMapping
    from ..data.io import load_dataset

    mapping = None
    if columns is not None:
        if not Path(columns).is_file():
            raise DataError(f"column mapping file not found: {columns}")
        mapping = ColumnMapping.from_toml(columns)
    data_file(path, trust_pickle)
    return load_dataset(path, mapping, trust_pickle=trust_pickle)


def scenario_from(args):
    """The scenario of --source/--target, else of --scenario; None when neither is given."""
    from ..data.scenarios import custom_scenario, get_scenario

    if args.source or args.target:
        if not (args.source and args.target):
            raise DataError("a custom scenario needs both --source and --target")
        return custom_scenario(args.source, args.target)
    return get_scenario(args.scenario) if args.scenario is not None else None


def window_overrides(args, dataset, configurations=None) -> dict:
    """TrainConfig overrides (seq_len, stride, eval_stride) in samples from --window/--stride/--eval-stride.

    Seconds are converted with the median sampling interval of the Train recordings of
    `configurations` (all if None).
    """
    from ..data.timing import dataset_interval, parse_length, to_samples

    flags = {"seq_len": "--window", "stride": "--stride", "eval_stride": "--eval-stride"}
    given = {
        k: v for k, v in (("seq_len", args.window), ("stride", args.stride), ("eval_stride", args.eval_stride)) if v
    }
    seconds = any(parse_length(v, flags[k])[1] == "s" for k, v in given.items())
    interval = dataset_interval(dataset, configurations) if seconds else None
    return {k: to_samples(v, interval, flags[k]) for k, v in given.items()}


def sampling_warnings(dataset, configurations) -> list[str]:
    """Warnings about the time axis of `configurations`: irregular sampling, or rates that differ between them."""
    from ..data.timing import IRREGULAR_TOLERANCE, sampling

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
