"""Command-line options shared by `fit`, `describe` and `experiment`: which data, which scenario, which windows;
and by `stream` and `export`: how long a label's correction is carried.

One place defines ``--data/--columns/--measurements/--states``, ``--source/--target/--scenario``
and ``--window/--stride/--eval-stride`` and their types, so that every command names a table the same
way; cli/requests.py turns them into the typed requests of data/requests.py.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from ..data.schema import DataError
from ..training.device import device_arg  # noqa: F401  (the commands' --device type)
from .exits import float_range


def add_data_options(p: argparse.ArgumentParser) -> None:
    p.add_argument(
        "--data", type=Path, help="data: PSF pickle, Parquet or CSV table, or a folder (default: simulated PSF data)"
    )
    p.add_argument("--columns", type=Path, help="TOML column mapping of a tidy table (see docs/examples/columns.toml)")
    p.add_argument(
        "--measurements",
        nargs="+",
        metavar="COL",
        help="measurement columns of a tidy table whose other columns are configuration, time and (optional) "
        "split; other names: a --columns file",
    )
    p.add_argument("--states", nargs="+", metavar="COL", help="state columns of a tidy table (with --measurements)")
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
    add_custom_scenario_options(p)


def add_custom_scenario_options(p: argparse.ArgumentParser) -> None:
    """--source and --target: the configurations of a custom scenario (a table's own)."""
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


def setting_arg(text: str) -> str:
    """An argparse type: ``NAME=VALUE`` naming a training or model setting, its value of the setting's type (a
    usage error, exit 2, otherwise); ranges are checked when the settings are put together."""
    from ..config import ConfigError, parse_settings

    try:
        parse_settings([text])
    except ConfigError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix("--set ")) from None
    return text


def add_carry_option(p: argparse.ArgumentParser, default: float) -> None:
    """``--carry-half-life``, as `stream` and `export` (the exported step) carry a label's correction."""
    p.add_argument(
        "--carry-half-life",
        type=float_range(0, None, lo_open=True),
        default=default,
        metavar="ROWS",
        help="rows over which a label's correction of the estimates after it halves, at the shortest: longer "
        "where the labels show the error to last (default %(default)g; 10 for a robot whose errors pass within "
        "a second, docs/ppc.md)",
    )
