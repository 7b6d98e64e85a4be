"""Simulate the PSF benchmark data set and write it to disk.

    python -m dsvb_pyro.simulate --out DIR [--seed N] [--train-len N] [--test-len N] [--set NAME=VALUE ...]

writes ``DIR/new_soro_all.pkl`` (the original pickle layout), ``DIR/psf.parquet``
(tidy table) and ``DIR/simulation.json`` (parameters, seed, lengths, simulator
version, wall time). ``--set`` changes a physical parameter of ``PSFParams``
(e.g. ``--set channel_orifice_kpa=10``), for simulator variants; the parameters
used are recorded in ``simulation.json``. See ``docs/data.md`` for the model.
"""

from __future__ import annotations

import argparse
import sys
import time


def _int_at_least(minimum: int, what: str):
    """An argparse type: an integer >= `minimum`, with one clear error line otherwise."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected {what}, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"expected {what}, got {value}")
        return value

    return parse


_positive_int = _int_at_least(1, "a positive integer")
_seed = _int_at_least(0, "a non-negative integer seed")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="python -m dsvb_pyro.simulate",
        description="Simulate the six PSF configurations (Train and Test recordings each) and write them to DIR.",
    )
    p.add_argument("--out", required=True, metavar="DIR", help="output directory (created if missing)")
    p.add_argument("--seed", type=_seed, default=0, help="random seed (default 0)")
    p.add_argument("--train-len", type=_positive_int, default=15000, metavar="N", help="training samples per configuration (default 15000)")
    p.add_argument("--test-len", type=_positive_int, default=3000, metavar="N", help="test samples per configuration (default 3000)")
    p.add_argument(
        "--set", action="append", default=[], metavar="NAME=VALUE", dest="overrides",
        help="change a PSFParams field (repeatable), e.g. --set channel_orifice_kpa=10; docs/data.md lists them",
    )
    return p


def parse_params(overrides):
    """PSFParams with ``NAME=VALUE`` overrides; ValueError with one clear line on a bad one."""
    import dataclasses

    from .config import parse_assignments
    from .data.simulator import PSFParams

    defaults = dataclasses.asdict(PSFParams())
    changes = parse_assignments(overrides, defaults, "a PSFParams parameter", list_choices=False)
    return dataclasses.replace(PSFParams(), **changes)  # validate() names a value outside its range


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from .data.simulator import SIMULATOR_VERSION, simulate_psf, write_simulation

    try:
        params = parse_params(args.overrides)
    except ValueError as exc:
        parser.error(str(exc))
    t0 = time.perf_counter()
    dataset = simulate_psf(seed=args.seed, train_len=args.train_len, test_len=args.test_len, params=params)
    sim_s = time.perf_counter() - t0
    try:
        paths = write_simulation(dataset, args.out, wall_time_s=sim_s)
    except OSError as exc:
        parser.exit(1, f"{parser.prog}: error: cannot write to {args.out}: {exc}\n")
    total_s = time.perf_counter() - t0
    n = len(dataset.recordings)
    print(
        f"simulated {len(dataset.configurations)} configurations ({n} recordings, "
        f"{args.train_len} train + {args.test_len} test samples each; seed {args.seed}; simulator {SIMULATOR_VERSION})"
        + (f"; changed: {', '.join(args.overrides)}" if args.overrides else "")
    )
    for path in paths:
        print(f"wrote {path}")
    print(f"wall time: {sim_s:.1f} s simulation, {total_s:.1f} s in all")
    return 0


if __name__ == "__main__":
    sys.exit(main())
