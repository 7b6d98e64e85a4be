"""Parsed command lines to the typed requests the workflows take.

A workflow's request is a dataclass (``workflows.fit.FitRequest``, ...); its fields are named as the
command's options are (``--target-labels`` is ``target_labels``), and a field that is itself a request
(``data: DataRequest``) is filled the same way from the same options. So the argparse namespace stops
here: nothing below the command line sees it, and Python callers build the same requests by hand.
"""

from __future__ import annotations

import argparse
import dataclasses
import typing


def request_from(args: argparse.Namespace, cls, **given):
    """The request `cls` of the parsed `args`: each field from the option of its name, or from `given`.

    Parameters
    ----------
    args : argparse.Namespace
        The parsed command line.
    cls : type
        A dataclass: a workflow's request.
    **given
        Fields set otherwise than from `args` (they take precedence).

    Returns
    -------
    cls
        The request; a field whose option the command does not define keeps its default, and a
        nested request is filled from `args` too.
    """
    hints = typing.get_type_hints(cls)
    values = {}
    for f in dataclasses.fields(cls):
        if f.name in given:
            values[f.name] = given[f.name]
        elif dataclasses.is_dataclass(hints.get(f.name)):
            values[f.name] = request_from(args, hints[f.name])
        elif hasattr(args, f.name):
            value = getattr(args, f.name)
            values[f.name] = tuple(value) if isinstance(value, list) else value
    return cls(**values)
