"""An output never written over an input of the same command, whatever --overwrite says."""

from __future__ import annotations

import os

from ..data.schema import DataError


def refuse_inputs_as_outputs(outputs, inputs: dict) -> None:
    """DataError where one of `outputs` is one of `inputs` ({path: what it is, e.g. "the --data file"})."""
    # realpath, not Path.resolve: a symbolic-link loop among the inputs is the readers' to report
    read = {os.path.realpath(p): what for p, what in inputs.items() if p is not None}
    for out in outputs:
        what = read.get(os.path.realpath(out))
        if what is not None:
            raise DataError(f"--out {out} is {what}: writing it would destroy its input; choose another name")
