"""``dsvb <command> ...`` (and ``python -m dsvb_pyro <command> ...``): one entry point for every command.

Each command is also ``python -m dsvb_pyro.<command>`` and a console script ``dsvb-<command>``.
"""

from __future__ import annotations

import importlib
import sys

#: command -> what it does, in the order of a researcher's day.
COMMANDS = {
    "convert": "robot logs (ROS 1/2 bags, MCAP, HDF5, MATLAB) to the tidy table fit reads",
    "describe": "what a data set holds: rates, labels, ranges, and how far the target lies from the source",
    "simulate": "simulate the soft finger's six configurations (the default data), as tables or ROS 2 bags",
    "fit": "train DSVB and the baselines on a scenario, evaluate, save",
    "predict": "a saved model's predicted states of a recording, with their intervals, to Parquet or CSV",
    "adapt": "continue a saved model on a new configuration's recordings (a few labelled seconds optional)",
    "export": "a saved model as a one-step estimator in TorchScript or ONNX, scalers inside",
    "stream": "measurements in, one line of state means and stds out per row, flushed",
    "ppc": "posterior predictive checks, calibration and an ArviZ export of a saved DSVB",
    "experiment": "the grid of scenarios x methods x seeds, resumable, into a CSV",
    "report": "docs/results.md from the committed CSVs",
}


def usage() -> str:
    width = max(map(len, COMMANDS))
    lines = ["usage: dsvb <command> [options]   (python -m dsvb_pyro <command> [options])", "", "commands:"]
    lines += [f"  {name:<{width}}  {what}" for name, what in COMMANDS.items()]
    lines += ["", "dsvb <command> --help shows a command's options and a real example."]
    return "\n".join(lines)


def main(argv=None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(usage())
        return 0
    if argv[0] == "--version":
        from .. import __version__

        print(f"dsvb_pyro {__version__}")
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        import difflib

        close = difflib.get_close_matches(name, COMMANDS, n=1)
        hint = f" (did you mean {close[0]!r}?)" if close else ""
        print(
            f"dsvb: error: unknown command {name!r}{hint}; choose from {', '.join(COMMANDS)} (see dsvb --help)",
            file=sys.stderr,
        )
        return 2
    return importlib.import_module(f"dsvb_pyro.{name}").main(rest)
